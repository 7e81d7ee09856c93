"""Brute-force search over Algorithm 1 designs (paper, Section II.B).

Designs are evaluated in chunks on a coarser grid than the single-design
analysis (body and leg angles in 5 deg steps by default) so 6000 designs
take seconds; the support-table formulation makes the cost per design a
few hundred thousand array operations, all vectorised across the chunk.
"""
from __future__ import annotations

import csv
import io
import math
import os
import tempfile

import numpy as np

from . import algorithm1, moment, spline

COLUMNS = ("id", "y_L_mm", "z_L_mm", "y_G_mm", "z_G_mm",
           "xA", "yA", "xC", "yC", "xD", "yD", "xE", "yE", "xF", "yF",
           "r_max_mm", "length_mm", "J1_mm_rad", "mean_arm_mm", "J2_rad")


def outlines(legs, n_profile=96):
    """(N, P, 2) leg outlines relative to the joint, sampled along phi."""
    phi = np.radians(legs.phi_deg)
    M = spline.fit(phi, legs.r_mm, tip_flat=True)
    t = np.linspace(0.0, 1.0, n_profile)
    xs = phi[:, :1] + (phi[:, -1:] - phi[:, :1]) * t[None]
    s, _, _ = spline.evaluate(phi, legs.r_mm, M, xs)
    return np.stack([s * np.cos(xs), s * np.sin(xs)], -1), s


def evaluate(legs, w=60.0, h=60.0, leg_range=(-10.0, 45.0), step_deg=5.0, chunk=400, tol_mm=0.05):
    """J1, J2, r_max and overall length of every design."""
    grid = moment.Grid.make(step_deg, leg_range, leg_range, step_deg)
    n_alpha = int(round(360.0 / step_deg))
    N = len(legs)
    J1 = np.empty(N)
    J2 = np.empty(N)
    rmax = np.empty(N)
    length = np.empty(N)
    for s in range(0, N, chunk):
        sl = slice(s, min(N, s + chunk))
        q, r = outlines(_take(legs, sl))
        B = q.shape[0]
        robot = moment.Robot(np.full(B, w), np.full(B, h), legs.y_G[sl], legs.z_G[sl],
                             legs.y_L[sl], legs.z_L[sl], q)
        # angles all sit on the table's lattice, so no sub-sample refinement
        # is needed for consistency between neighbouring grid points
        R = moment.r_gp(robot, grid, n_alpha=n_alpha, refine=False)
        J1[sl] = moment.j1(R, grid.dtheta)
        J2[sl] = moment.j2(R, grid, tol=tol_mm)
        rmax[sl] = r.max(axis=1)
        # overall length with legs closed: front-most point of the front leg, doubled
        length[sl] = 2.0 * (legs.y_L[sl] + q[..., 0].max(axis=1))
    return {"J1_mm_rad": J1, "J2_rad": J2, "r_max_mm": rmax, "length_mm": length,
            "mean_arm_mm": J1 / (2 * math.pi)}


def _take(legs, sl):
    return algorithm1.Legs(legs.y_L[sl], legs.z_L[sl], legs.y_G[sl], legs.z_G[sl],
                           legs.keypoints[sl], legs.phi_deg[sl], legs.r_mm[sl])


def pareto_front(J1, J2):
    """Indices of the lower-bound front (no other design has both J1 and J2 lower), by J2."""
    # J2 comes from sums of grid steps: equal paths may differ in the last bits
    order = np.lexsort((J1, np.round(J2, 6)))
    front, best = [], np.inf
    for i in order:
        if J1[i] < best - 1e-9:
            front.append(int(i))
            best = J1[i]
    return np.array(front, dtype=int)


def run(n=6000, seed=1, w=60.0, h=60.0, reach=45.0, leg_range=(-10.0, 45.0), step_deg=5.0):
    legs = algorithm1.generate(n, seed=seed, w=w, h=h, reach=reach)
    metrics = evaluate(legs, w, h, leg_range, step_deg)
    table = {"id": np.arange(n), "y_L_mm": legs.y_L, "z_L_mm": legs.z_L, "y_G_mm": legs.y_G, "z_G_mm": legs.z_G}
    for k, name in enumerate("ACDEF"):
        table["x" + name] = legs.keypoints[:, k, 0]
        table["y" + name] = legs.keypoints[:, k, 1]
    table.update(metrics)
    return legs, table


def csv_text(table):
    out = io.StringIO()
    wr = csv.writer(out, lineterminator="\n")
    wr.writerow(COLUMNS)
    for i in range(len(table["id"])):
        wr.writerow([int(table["id"][i])] + [f"{float(table[c][i]):.4f}" for c in COLUMNS[1:]])
    return out.getvalue()


def write_atomic(path, text):
    """Write via a temporary file and rename, so a failure leaves no partial file."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".w2r-design-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise

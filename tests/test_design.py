"""w2r-design: closed forms, discretisation, Algorithm 1, default prototype, CLI."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from w2r.codegen.design import algorithm1, check, moment, profile, regions, search
from w2r.codegen.design.analysis import analyse
from w2r.codegen.design.cli import main
from w2r.codegen.design.spec import load
from w2r.codegen.geometry import Geometry

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(ROOT, "gait.yaml")


def circle(R=50.0, y_G=0.0, z_G=0.0, y_L=0.0, z_L=0.0):
    """A leg that is a full circle of radius R about its joint."""
    phi = tuple(np.linspace(-180.0, 180.0, 13))
    return Geometry(60.0, 60.0, y_G, z_G, y_L, z_L, phi, (R,) * len(phi), "flat", 15.0)


GRID = moment.Grid.make(2.0, (-10.0, 45.0), (-10.0, 45.0), 5.0)


def rgp(geometry, grid=GRID):
    return moment.r_gp(moment.Robot.single(geometry), grid)[0]


# ---------------------------------------------------------------- closed forms

def test_circle_centred_on_com_has_no_moment_arm():
    R = rgp(circle(50.0))
    assert np.abs(R).max() < 1e-6


@pytest.mark.parametrize("y_G,z_G", [(7.0, -4.0), (-3.0, 9.0), (0.0, 12.0)])
def test_offset_circle_matches_d_sin_theta_plus_offset(y_G, z_G):
    R = rgp(circle(50.0, y_G, z_G))
    d = np.hypot(y_G, z_G)
    offset = np.arctan2(-y_G, z_G)          # d cos(offset) = z_G, d sin(offset) = -y_G
    exact = d * np.sin(GRID.theta + offset)
    assert np.abs(R - exact[:, None, None]).max() < 1e-6


def test_circle_off_the_joint_still_closed_form_with_rotation_independence():
    # joints off-centre but each leg a circle about its own joint: leg angle
    # cannot matter, so every column equals the first
    R = rgp(circle(55.0, 3.0, 2.0, y_L=0.0, z_L=6.0))
    assert np.abs(R - R[:, :1, :1]).max() < 1e-9


def test_trajectory_that_never_moves_has_zero_J2():
    R = rgp(circle(50.0, 5.0, 3.0))[None]
    assert moment.j2(R, GRID)[0] == pytest.approx(0.0, abs=1e-12)
    cost, front, rear = moment.trajectory(R, GRID)
    assert cost == 0.0 and np.ptp(front) == 0 and np.ptp(rear) == 0


def test_J2_counts_total_variation():
    # a feasible set that forces the front leg 0 -> 45 -> 0 deg once
    T, A = len(GRID.theta), len(GRID.front)
    R = np.ones((1, T, A, len(GRID.rear)))
    a45 = int(np.argmin(np.abs(GRID.front - np.radians(45))))
    a0 = int(np.argmin(np.abs(GRID.front)))
    R[0, :, a0, :] = 0.0
    R[0, T // 3:2 * T // 3] = 1.0
    R[0, T // 3:2 * T // 3, a45, :] = 0.0
    assert moment.j2(R, GRID, tol=1e-9)[0] == pytest.approx(2 * np.radians(45), rel=1e-9)


def test_J1_changes_sign_under_mirroring():
    g = Geometry(**{**_default().__dict__, "tip": "free"})
    robot = moment.Robot.single(g)
    grid = moment.Grid.make(2.0, (-10.0, 45.0), (-10.0, 45.0), 5.0)
    R = moment.r_gp(robot, grid)[0]
    Rm = moment.r_gp(robot.mirrored(), grid)[0]
    # mirrored robot at theta with legs (a, b) = original at -theta with (b, a), arm negated
    n = len(grid.theta)
    neg = (-np.arange(n)) % n                      # index of -theta on the periodic grid
    assert np.allclose(Rm, -np.transpose(R[neg], (0, 2, 1)), atol=0.05)
    # so J1 of the mirror image is minus the best *backward* rolling integral
    J1m = moment.j1(Rm[None], grid.dtheta)[0]
    J1_back = R.max(axis=(1, 2)).sum() * grid.dtheta
    assert J1m == pytest.approx(-J1_back, abs=0.5)
    # and with the legs held still (a rigid body) J1 is exactly antisymmetric
    rigid = moment.Grid.make(2.0, (0.0, 0.0), (0.0, 0.0), 5.0)
    Rr = moment.r_gp(robot, rigid)
    Rrm = moment.r_gp(robot.mirrored(), rigid)
    assert np.allclose(Rrm[0, :, 0, 0], -Rr[0, neg, 0, 0], atol=0.05)


# ---------------------------------------------------------------- discretisation

def _default():
    return load(SPEC).geometry


@pytest.fixture(scope="module")
def default_analysis():
    spec = load(SPEC)
    return spec, analyse(spec.geometry, spec.front_range, spec.rear_range)


@pytest.mark.parametrize("resolution,n_states", [(15.0, 3), (25.0, 3), (10.0, 4), (15.0, 2)])
def test_no_region_narrower_than_resolution(default_analysis, resolution, n_states):
    _, a = default_analysis
    regs = regions.discretise(a.R, a.grid, resolution, n_states)
    assert len(regs) == n_states
    assert all(r.width_deg >= 2 * resolution - 1e-9 for r in regs)
    assert sum(r.width_deg for r in regs) == pytest.approx(360.0)
    # regions follow each other around the cycle
    for r, nxt in zip(regs, regs[1:] + regs[:1]):
        assert r.end_deg == nxt.start_deg


def test_proposed_targets_within_mechanical_range(default_analysis):
    spec, a = default_analysis
    for r in a.regions:
        assert spec.front_range[0] <= r.front_deg <= spec.front_range[1]
        assert spec.rear_range[0] <= r.rear_deg <= spec.rear_range[1]


def test_default_prototype_sequence_closed_partly_open_open_closed(default_analysis):
    spec, a = default_analysis
    s1, s2, s3 = a.regions
    closed = lambda v: v <= 10.0            # at or within 10 deg of nominal  # noqa: E731
    # S1 holds upright with both legs closed
    assert s1.start_deg >= 0.0 >= s1.end_deg or s1.start_deg == 0.0
    assert closed(s1.front_deg) and closed(s1.rear_deg)
    # S2: only the front leg opens (the paper's "front partly open")
    assert not closed(s2.front_deg) and closed(s2.rear_deg)
    # S3: both open; then back to S1 (closed)
    assert s3.front_deg >= 35.0 and s3.rear_deg >= 35.0
    rf, rr = a.range_of_motion()
    assert rf <= 55.0 + 1e-9 and rr <= 55.0 + 1e-9


def test_default_prototype_matches_the_papers_leg_facts():
    g = _default()
    phi, r, dr, ddr = profile.sample_profile(g, 721)
    q = profile.outline(phi, r)
    assert r.min() >= 32.0                                        # >= 32 mm from the shaft
    assert profile.min_distance(q + [g.y_L, g.z_L], [g.y_G, g.z_G]) >= 45.0   # ~50 mm to the CoM
    opened = profile.rotate(q, np.radians(45.0)) + [g.y_L, g.z_L]
    upper = phi >= 68.0
    dist = np.hypot(opened[upper, 0], opened[upper, 1] - g.z_L)
    assert np.abs(dist - 35.0).max() < 1.0                        # 70 mm circle between the shafts
    assert profile.turning_ok(r, dr, ddr)


# ---------------------------------------------------------------- spec check

def test_guard_bounds_parsing():
    assert check.guard_set("theta_G < -30 and theta_G > -120") == [(-120.0, -30.0)]
    assert check.guard_set("theta_G < -90") == [(-np.inf, -90.0)]
    assert check.guard_set("(theta_G < -150 or theta_G > 170)") == [(-np.inf, -150.0), (170.0, np.inf)]
    assert check.guard_set("-20 > theta_G") == [(-np.inf, -20.0)]
    assert check.guard_set("omega_G > rollback_dps and theta_G < 0") is None
    assert check.guard_set("t_state > 1.0") is None


def test_spec_rolling_cycle_and_barrier_warnings(default_analysis):
    spec, a = default_analysis
    cycle = check.rolling_cycle(spec.doc)
    assert [s.name for s in cycle] == ["S1", "S2", "S3"]
    assert [(s.start_deg, s.end_deg) for s in cycle] == [(-155.0, -30.0), (-30.0, -75.0), (-75.0, -155.0)]
    warns = check.barriers(a, cycle)
    assert all("barrier" in m and "theta_G from" in m for _, m in warns)
    # the proposed states themselves, fed back, must do no worse on the J1 integrand
    from w2r.codegen.design.check import StateRange
    mine = [StateRange(r.name, r.start_deg, r.end_deg, r.front_deg, r.rear_deg, (1, 1)) for r in a.regions]
    def integral(states):
        th = np.degrees(a.grid.theta)
        total = 0.0
        for s in states:
            sel = ((s.start_deg - th) % 360.0) < ((s.start_deg - s.end_deg) % 360.0)
            ia = np.argmin(np.abs(np.degrees(a.grid.front) - s.front))
            ib = np.argmin(np.abs(np.degrees(a.grid.rear) - s.rear))
            total += a.R[sel, ia, ib].sum()
        return total
    assert integral(mine) <= integral(cycle) + 1e-6


# ---------------------------------------------------------------- Algorithm 1

def test_algorithm1_constraints_hold_for_every_leg():
    legs = algorithm1.generate(400, seed=7)
    w = h = 60.0
    L = np.stack([legs.y_L, legs.z_L + h / 2], -1)
    A, C, D, E, F = (legs.keypoints[:, i] for i in range(5))
    assert np.all(A[:, 0] == 0) and np.all((A[:, 1] > h) & (A[:, 1] < 2 * h))
    assert np.all(C[:, 0] > w / 2) and np.all((C[:, 1] > h) & (C[:, 1] < A[:, 1]))
    assert np.all(D[:, 0] > C[:, 0]) and np.all((D[:, 1] > w / 2) & (D[:, 1] < h))
    assert np.all((E[:, 0] > w / 2) & (E[:, 0] < D[:, 0])) and np.all(E[:, 1] < 0)
    assert np.all((F[:, 0] > 0) & (F[:, 0] < w / 2)) and np.all(F[:, 1] < E[:, 1])
    slope = lambda p, q: (q[:, 1] - p[:, 1]) / (q[:, 0] - p[:, 0])  # noqa: E731
    LA = A - L
    m_AB = -LA[:, 0] / LA[:, 1]                 # tip tangent perpendicular to AL
    assert np.all(slope(A, C) < m_AB)
    assert np.all(slope(C, D) < slope(A, C))
    assert np.all(slope(E, F) < slope(E, D))
    assert np.all(algorithm1.keypoint_constraints(L, legs.keypoints, w, h))
    # smooth spline: positive, monotonic tangent (convex), flat at the tip, outside the body
    q, r = search.outlines(legs, 200)
    geo = [Geometry(w, h, 0, 0, float(legs.y_L[i]), float(legs.z_L[i]), tuple(legs.phi_deg[i]),
                    tuple(legs.r_mm[i]), "flat", 15.0) for i in range(0, 400, 40)]
    for g in geo:
        phi, rr, dr, ddr = profile.sample_profile(g, 400)
        assert rr.min() > 0 and profile.turning_ok(rr, dr, ddr)
        assert abs(dr[-1]) < 1e-6
    pts = q + np.stack([legs.y_L, legs.z_L], -1)[:, None, :]
    inside = (np.abs(pts[..., 0]) < w / 2 - 1e-6) & (np.abs(pts[..., 1]) < h / 2 - 1e-6)
    assert not inside.any()


def test_same_seed_same_designs():
    a, b = algorithm1.generate(300, seed=3), algorithm1.generate(300, seed=3)
    assert np.array_equal(a.keypoints, b.keypoints) and np.array_equal(a.y_G, b.y_G)
    c = algorithm1.generate(300, seed=4)
    assert not np.array_equal(a.keypoints, c.keypoints)


def test_search_metrics_and_front():
    legs, table = search.run(200, seed=2)
    assert np.isfinite(table["J1_mm_rad"]).all() and (table["J2_rad"] >= 0).all()
    front = search.pareto_front(table["J1_mm_rad"], table["J2_rad"])
    J1, J2 = table["J1_mm_rad"], table["J2_rad"]
    for i in front:   # nobody beats a front member on both objectives
        assert not np.any((J1 < J1[i] - 1e-9) & (J2 < J2[i] - 1e-6))


# ---------------------------------------------------------------- CLI

def test_cli_metrics_json(capsys):
    assert main(["metrics", SPEC, "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["J1_mm_rad"] < 0 and data["J2_rad"] > 0
    assert data["range_of_motion_deg"]["front"] <= 55
    assert [s["name"] for s in data["states"]] == ["S1", "S2", "S3"]


def test_cli_suggest_writes_snippet(tmp_path, capsys):
    out = tmp_path / "roll.yaml"
    assert main(["suggest", SPEC, "--write-snippet", str(out)]) == 0
    text = capsys.readouterr().out
    assert "S1->S2 at theta_G" in text
    import yaml
    snip = yaml.safe_load(out.read_text())
    assert set(snip["states"]) == {"S1", "S2", "S3"}
    for st in snip["states"].values():
        assert check.guard_set(st["transitions"][0]["when"])


@pytest.mark.slow
def test_cli_contour_and_search(tmp_path):
    png = tmp_path / "c.png"
    assert main(["contour", SPEC, "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    csv_path, pareto = tmp_path / "d.csv", tmp_path / "p.png"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    run = subprocess.run([sys.executable, "-m", "w2r.codegen.design.cli", "search", "-n", "150", "--seed", "1",
                          "-o", str(csv_path), "--plot", str(pareto)], capture_output=True, text=True, env=env)
    assert run.returncode == 0, run.stderr
    lines = csv_path.read_text().splitlines()
    assert lines[0].startswith("id,") and len(lines) == 151
    assert pareto.exists()


def test_cli_user_errors_exit_2_without_output(tmp_path, capsys):
    png = tmp_path / "c.png"
    assert main(["contour", str(tmp_path / "missing.yaml"), "-o", str(png)]) == 2
    assert "missing.yaml" in capsys.readouterr().err and not png.exists()
    bad = tmp_path / "bad.yaml"
    text = open(SPEC).read().replace("- [-95.0, 70.0]", "- [-95.0, -70.0]")
    bad.write_text(text)
    assert main(["contour", str(bad), "-o", str(png)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml:" in err and "keypoints" in err and not png.exists()
    nogeo = tmp_path / "nogeo.yaml"
    nogeo.write_text(text.split("\ngeometry:")[0] + "\n")
    assert main(["suggest", str(nogeo), "--write-snippet", str(tmp_path / "s.yaml")]) == 2
    assert "geometry" in capsys.readouterr().err and not (tmp_path / "s.yaml").exists()
    assert main(["search", "-n", "0", "-o", str(tmp_path / "d.csv")]) == 2
    assert not (tmp_path / "d.csv").exists()
    assert main(["contour", SPEC, "-o", str(tmp_path / "nope" / "c.png")]) == 2

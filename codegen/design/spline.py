"""Batched cubic splines r(phi) through leg keypoints (numpy only).

The leg is an open curve from phi_min to phi_max, so the spline is not
periodic. End conditions follow Algorithm 1 of the paper: at the leg tip
(phi_max, point A) the slope dr/dphi may be clamped to 0, which makes the
tip tangent perpendicular to the joint-to-tip line (step 4: "rotate AB
around joint L such that AL is vertical"); the other end (point F) is
natural (r'' = 0), i.e. it adds no bending the keypoints did not ask for.

Everything works on a batch axis so a search evaluates thousands of legs
with one linear solve.
"""
from __future__ import annotations

import numpy as np


def fit(x, y, tip_flat=True):
    """Second derivatives M of the cubic spline through (x, y).

    x, y: arrays (..., n), x strictly increasing along the last axis.
    tip_flat: clamp dy/dx = 0 at x[..., -1]; else natural there too.
    Returns M with the shape of y.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    x = np.broadcast_to(x, y.shape)
    n = y.shape[-1]
    h = np.diff(x, axis=-1)                                  # (..., n-1)
    A = np.zeros(y.shape[:-1] + (n, n))
    b = np.zeros(y.shape)
    A[..., 0, 0] = 1.0                                       # natural at phi_min
    slope = np.diff(y, axis=-1) / h
    for i in range(1, n - 1):
        A[..., i, i - 1] = h[..., i - 1]
        A[..., i, i] = 2.0 * (h[..., i - 1] + h[..., i])
        A[..., i, i + 1] = h[..., i]
        b[..., i] = 6.0 * (slope[..., i] - slope[..., i - 1])
    if tip_flat:
        # S'(x_n-1) = slope + h (2 M_n-1 + M_n-2) / 6 = 0
        A[..., n - 1, n - 2] = h[..., -1]
        A[..., n - 1, n - 1] = 2.0 * h[..., -1]
        b[..., n - 1] = -6.0 * slope[..., -1]
    else:
        A[..., n - 1, n - 1] = 1.0
    return np.linalg.solve(A, b[..., None])[..., 0]


def evaluate(x, y, M, xs):
    """Spline value, first and second derivative at xs.

    x, y, M: (..., n) as for fit; xs: (..., m) inside [x0, x_n-1].
    Returns (s, ds, dds), each (..., m).
    """
    x = np.broadcast_to(np.asarray(x, dtype=float), np.shape(y))
    xs = np.asarray(xs, dtype=float)
    n = x.shape[-1]
    # interval index: number of interior knots at or below xs
    idx = (xs[..., :, None] >= x[..., None, 1:n - 1]).sum(axis=-1)
    take = lambda a, k: np.take_along_axis(a, k, axis=-1)  # noqa: E731
    x0, x1 = take(x, idx), take(x, idx + 1)
    y0, y1 = take(y, idx), take(y, idx + 1)
    m0, m1 = take(M, idx), take(M, idx + 1)
    hh = x1 - x0
    a = x1 - xs
    c = xs - x0
    s = (m0 * a**3 + m1 * c**3) / (6 * hh) + (y0 / hh - m0 * hh / 6) * a + (y1 / hh - m1 * hh / 6) * c
    ds = (-m0 * a**2 + m1 * c**2) / (2 * hh) + (y1 - y0) / hh - (m1 - m0) * hh / 6
    dds = (m0 * a + m1 * c) / hh
    return s, ds, dds

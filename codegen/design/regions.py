"""From the idealized trajectory to event-driven states (paper, Section III.B).

The controller cannot follow the continuous argmin trajectory: the body
angle is only known to +-resolution (the paper: +-15 deg from the
accelerometer), so the trajectory is cut into regions of body angle no
narrower than 2 x resolution (pi/6 for the prototype), each with one
constant leg target. Regions follow the rolling order (theta_G decreasing
from upright, through -pi = +pi, back to upright), and the first region,
S1, is the one that holds the upright pose, as `gaits.roll.upright` says.

Boundaries and targets are chosen together to make the integral of r_GP
along the rolling cycle as negative as possible ("selected to maximize the
range of body angles over which the gravitational moment remains
negative"). Among targets that are equally good (the leg that is off the
ground may take any angle) the ones needing the least leg motion around the
cycle are kept, which is what eq. (3) rewards.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Region:
    name: str
    start_deg: float      # body angle where the region begins (rolling order: theta decreasing)
    end_deg: float        # ... and where it ends
    front_deg: float
    rear_deg: float
    mean_r_mm: float      # mean r_GP over the region with these targets

    @property
    def width_deg(self) -> float:
        return (self.start_deg - self.end_deg) % 360.0 or 360.0


def wrap_deg(a):
    """Angle in (-180, 180]."""
    a = (np.asarray(a, dtype=float) + 180.0) % 360.0 - 180.0
    return np.where(a == -180.0, 180.0, a) if np.ndim(a) else (180.0 if a == -180.0 else float(a))


def _rolling_order(n):
    """Grid indices (theta = -180 + k*360/n) visited when rolling forward from theta = 0."""
    zero = n // 2                       # theta = 0 sits in the middle of -pi..pi
    return (zero - np.arange(n)) % n


def discretise(R, grid, resolution_deg=15.0, n_states=3, block_deg=5.0, target_step_deg=5.0, tol_mm=0.05):
    """Split the rolling cycle into n_states regions; returns [Region] from S1.

    R: (T, A, Bn) r_GP of one design on `grid` (theta step must divide block_deg).
    Region boundaries sit on a block_deg lattice of body angle; targets on a
    target_step_deg lattice of leg angle inside the mechanical range.
    """
    T = R.shape[0]
    step = 360.0 / T
    per_block = int(round(block_deg / step))
    if per_block < 1 or abs(per_block * step - block_deg) > 1e-9 or T % per_block:
        raise ValueError(f"body-angle grid step {step:g} deg does not divide the {block_deg:g} deg block")
    front_deg = np.degrees(grid.front)
    rear_deg = np.degrees(grid.rear)
    fa = _lattice(front_deg, target_step_deg)
    rb = _lattice(rear_deg, target_step_deg)
    Rt = R[:, fa][:, :, rb].reshape(T, -1)                 # (T, targets)
    targets = [(front_deg[i], rear_deg[j]) for i in fa for j in rb]
    order = _rolling_order(T)
    # rolling forward from theta = 0 the first samples are 0, -step, ...; a
    # block covers the body angles swept while rolling through it
    blocks = Rt[order].reshape(T // per_block, per_block, -1).sum(axis=1) * np.radians(step)
    nb = blocks.shape[0]
    min_len = int(np.ceil(2.0 * resolution_deg / block_deg - 1e-9))
    if n_states * min_len > nb:
        raise ValueError(f"{n_states} regions of at least {2 * resolution_deg:g} deg do not fit in one turn")
    # prefix sums over two turns so a region may wrap past the cut
    C = np.concatenate([np.zeros((1, blocks.shape[1])), np.cumsum(np.concatenate([blocks, blocks]), axis=0)])
    # W[q, p]: cost of the best constant target over blocks [q, p)
    W = (C[None, :, :] - C[:, None, :]).min(axis=-1)
    best = (np.inf, None)
    # S1 holds upright: it starts s0 blocks into the first turn (1 <= s0 <= nb)
    # and runs past block nb, the first block after upright in the second turn
    for s0 in range(1, nb + 1):
        found = _best_cuts(W, s0, nb, n_states, min_len)
        if found is not None and found[0] < best[0] - 1e-12:
            best = found
    if best[1] is None:
        raise ValueError("no split of the rolling cycle satisfies the width limits")
    _, bounds = best
    # among near-optimal targets per region pick the least total leg motion
    choices = []
    for s, e in zip(bounds[:-1], bounds[1:]):
        seg = C[e] - C[s]
        width = (e - s) * np.radians(block_deg)
        choices.append(np.flatnonzero(seg <= seg.min() + tol_mm * width))
    picks = _least_motion(choices, targets)
    regions = []
    for k, (s, e) in enumerate(zip(bounds[:-1], bounds[1:])):
        i = picks[k]
        seg = (C[e] - C[s])[i]
        width = (e - s) * np.radians(block_deg)
        # block b starts at body angle -b * block_deg (rolling: theta decreasing)
        regions.append(Region(f"S{k + 1}", float(wrap_deg(-s * block_deg)), float(wrap_deg(-e * block_deg)),
                              float(targets[i][0]), float(targets[i][1]), float(seg / width)))
    return regions


def _best_cuts(W, s0, nb, k, min_len):
    """Best split of blocks [s0, s0 + nb) into k regions of >= min_len blocks.

    The first region must reach past block nb (upright). Returns
    (cost, [s0, c1, ..., s0 + nb]) or None.
    """
    end = s0 + nb
    INF = np.inf
    dp = np.full((k + 1, end + 1), INF)
    back = np.zeros((k + 1, end + 1), dtype=int)
    dp[0, s0] = 0.0
    for j in range(1, k + 1):
        for p in range(s0 + j * min_len, end + 1):
            if j == 1 and p <= nb:
                continue
            q = np.arange(s0 + (j - 1) * min_len, p - min_len + 1)
            if not len(q):
                continue
            vals = dp[j - 1, q] + W[q, p]
            m = int(np.argmin(vals))
            dp[j, p], back[j, p] = vals[m], q[m]
    if not np.isfinite(dp[k, end]):
        return None
    cuts = [end]
    for j in range(k, 0, -1):
        cuts.append(int(back[j, cuts[-1]]))
    return float(dp[k, end]), cuts[::-1]


def _lattice(values_deg, step):
    """Indices of grid values that sit on multiples of `step` (plus the ends)."""
    idx = [i for i, v in enumerate(values_deg) if abs(v / step - round(v / step)) < 1e-6]
    for end in (0, len(values_deg) - 1):
        if end not in idx:
            idx.append(end)
    return sorted(set(idx))


def _least_motion(choices, targets):
    """Pick one target per region minimising the leg motion around the closed cycle."""
    T = np.asarray(targets, dtype=float)
    first = T[choices[0]]                                          # (F, 2)
    cost = np.zeros(len(choices[0]))[:, None]                      # (F, 1) at region 1
    prev = first[:, None, :]                                       # (F, 1, 2) candidate positions
    backs = []
    prev_idx = np.asarray(choices[0])[:, None]
    for cand in choices[1:]:
        pts = T[cand]                                              # (n, 2)
        # (F, m_prev, n): move from each previous candidate to each new one
        step = np.abs(prev[:, :, None, :] - pts[None, None, :, :]).sum(-1)
        total = cost[:, :, None] + step
        arg = total.argmin(axis=1)                                 # (F, n)
        cost = np.take_along_axis(total, arg[:, None, :], axis=1)[:, 0]
        backs.append(arg)
        prev = np.broadcast_to(pts[None], (len(choices[0]),) + pts.shape)
    close = cost + np.abs(prev - first[:, None, :]).sum(-1)        # back to region 1
    f, last = np.unravel_index(np.argmin(close), close.shape)
    path = [int(last)]
    for arg in reversed(backs):
        path.append(int(arg[f, path[-1]]))
    path[-1] = int(f)  # region 1's index into choices[0]
    idx = [int(choices[0][f])] + [int(c[p]) for c, p in zip(choices[1:], reversed(path[:-1]))]
    return idx

"""Which drawn estimates move an ensemble's figures (`w2r-hil run --physics
--ensemble N --attribute`).

The sensitivity study moves one estimate at a time from the nominal robot;
an ensemble moves all of them at once, and its bands can sit far from the
nominal run when the spec's values lie near one end of their intervals. This
fits each figure of the successful members as a linear function of their
draws (least squares; the CoTs and the time per revolution in logarithms,
as they scale), and reports per figure how well that explains the members
(R^2), the estimates that move it most (the change from an interval's low
end to its high end, the rest fixed) and what the fit gives at the spec's
own values: if that is the nominal run's figure while the median is not,
the gap is where the nominal values lie in their intervals, not noise.

Only the successful members are fitted: a robot that stopped or recovered
is another regime, not a point on the same line.
"""
from __future__ import annotations

import math

# (key in a member's result, label, fitted in logarithms, decimals)
FIGURES = (
    ("speed_m_s", "speed (m/s)", False, 3),
    ("s_per_cycle", "time per revolution / walk cycle (s)", True, 2),
    ("cot", "CoT, eq. (4)-(5)", True, 2),
    ("cot_power", "CoT from modelled power", True, 2),
)
TOP = 5               # estimates named per figure
MEMBERS_PER_TERM = 2  # a fit wants this many successful members per fitted coefficient


def needed(n_keys: int) -> int:
    """Successful members the fit needs for n_keys drawn estimates."""
    return MEMBERS_PER_TERM * (n_keys + 1)


def fit(runs, members, keys, intervals, nominal):
    """{figure key: (r2, [(key, effect)], at nominal, median)} over the
    successful members; effect is a factor for a logarithmic figure and a
    difference otherwise. None where too few members have the figure."""
    import numpy as np
    ok = [(m, r) for m, r in zip(members, runs) if r["ok"]]
    out = {}
    for key, _label, log, _dec in FIGURES:
        pts = [(m, float(r[key])) for m, r in ok if r.get(key) is not None and math.isfinite(float(r[key]))
               and (not log or float(r[key]) > 0)]
        if len(pts) < needed(len(keys)):
            out[key] = None
            continue
        x = np.array([[m["values"][k] for k in keys] for m, _ in pts])
        y = np.array([v for _, v in pts])
        y = np.log(y) if log else y
        lo, hi = np.array([intervals[k][0] for k in keys]), np.array([intervals[k][1] for k in keys])
        # Each estimate as 0..1 across its interval: the coefficient is then
        # the effect of the whole interval, whatever the unit.
        a = np.column_stack([np.ones(len(pts)), (x - lo) / (hi - lo)])
        coef = np.linalg.lstsq(a, y, rcond=None)[0]
        resid = y - a @ coef
        ss = float(((y - y.mean()) ** 2).sum())
        r2 = 1.0 - float((resid ** 2).sum()) / ss if ss > 0 else 1.0
        at = coef[0] + float(coef[1:] @ ((np.array([nominal[k] for k in keys]) - lo) / (hi - lo)))
        effects = [(k, math.exp(c) if log else float(c)) for k, c in zip(keys, coef[1:])]
        effects.sort(key=lambda e: -abs(math.log(e[1]) if log else e[1]))
        out[key] = (r2, effects, math.exp(at) if log else at, float(np.median(np.exp(y) if log else y)))
    return out


def text(runs, members, keys, intervals, nominal) -> str:
    """The report's section (deterministic: it reads only the members)."""
    n_ok = sum(1 for r in runs if r["ok"])
    head = (f"what moves the figures over the {n_ok} successful members (least squares of each figure on the "
            f"{len(keys)} draws; effect: from an estimate's low end to its high end, the rest fixed)")
    if n_ok < needed(len(keys)):
        return (head + f"\n  too few to fit: {n_ok} successful members; {len(keys)} estimates need at least "
                f"{needed(len(keys))} (--ensemble more members)\n")
    lines = [head]
    fits = fit(runs, members, keys, intervals, nominal)
    for key, label, log, dec in FIGURES:
        f = fits[key]
        if f is None:
            lines.append(f"  {label}: too few members have it")
            continue
        r2, effects, at, med = f
        moves = "; ".join(f"{k} x{e:.2f}" if log else f"{k} {e:+.{dec}f}" for k, e in effects[:TOP])
        lines.append(f"  {label}: R^2 {r2:.2f}; {moves}")
        lines.append(f"    at the spec's values the fit gives {at:.{dec}f} (the members' median {med:.{dec}f})")
    return "\n".join(lines) + "\n"

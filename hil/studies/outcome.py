"""What one twin run says: `w2r-host analyze`'s figures of its log and the
outcome (the first fault, recoveries after the start). Tuning scores
scenarios and ensembles score members with it, so both judge a run alike."""
from __future__ import annotations

import os
import tempfile


def run_figures(result, model) -> dict:
    """The analyze figures of a session.replay result, with
    fault (the first one the firmware reported, or None), recoveries (from
    the first roll on), start_kicks (S1's rest timer and R1's kick before
    it) and final_x_m (the twin's last x, None without ground truth)."""
    from w2r.host import analyze, logfile
    fd, tmp = tempfile.mkstemp(suffix=".csv", prefix="w2r-run-")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            # analyze measures from the first row in the gait's mode: the
            # firmware takes the request once homing has finished.
            fh.write(",".join(result.columns) + "\n" + "".join(line + "\n" for line in result.lines))
        r = analyze.analyze_run(logfile.load(tmp), model)
    finally:
        os.unlink(tmp)
    cols = result.columns
    rows = [line.split(",") for line in result.lines]
    fi = cols.index("fault")
    fault = next((row[fi] for row in rows if row[fi] != "none"), None)
    rec = start_kick = 0
    if rows and "recoveries" in cols:
        ci = cols.index("recoveries")
        rec = int(rows[-1][ci])
        if "rolls" in cols:
            # Started from rest in S1 the gait's only way off is its R1 kick
            # (S1's rest timer): that is the start, not a recovery. Count the
            # recoveries from the first roll (S3 entry) on.
            ri = cols.index("rolls")
            first = next((row for row in rows if int(row[ri]) >= 1), rows[-1])
            start_kick = int(first[ci])
            rec -= start_kick
    xi = cols.index("world_x_m") if "world_x_m" in cols else None
    final_x = float(rows[-1][xi]) if rows and xi is not None and rows[-1][xi] else None
    return {"speed_m_s": r.get("speed_m_s", 0.0), "distance_m": r.get("distance_m", 0.0),
            "revolutions": r.get("revolutions", 0.0), "walk_cycles": r.get("walk_cycles", 0),
            "s_per_revolution": r.get("s_per_revolution"), "s_per_walk_cycle": r.get("s_per_walk_cycle"),
            "cot": r.get("cost_of_transport"), "cot_power": r.get("cost_of_transport_from_power"),
            "energy_j": r.get("energy_total_j", 0.0), "recoveries": rec, "start_kicks": start_kick,
            "fault": fault, "final_x_m": final_x}


# What a tune can minimise or maximise, and the run figure it reads:
# eq. (4)-(5)'s cost of transport (the paper's, from duty and leg rate), the
# cost of transport from the twin's modelled electrical power (issue 25's
# acceptance figure; None without a power_w column), or the speed.
# objective: (the run figure it reads, whether lower is better)
OBJECTIVES = {"cot": ("cot", True), "cot_power": ("cot_power", True), "speed": ("speed_m_s", False)}


def objective_key(objective: str) -> str:
    """The run_figures key an objective reads."""
    return OBJECTIVES[objective][0]


def minimises(objective: str) -> bool:
    """True for the costs of transport (lower is better), False for speed."""
    return OBJECTIVES[objective][1]

"""The monitor log a fit compares the twin with (`w2r-design fit`): the
segment to fit, its rows as the log shows them (a dropped row is not
compared), its events (homing's end, each state change) and the mode
requests the twin replays at the times the log shows them."""
from __future__ import annotations

import hashlib

from .runner import StudyError

DEFAULT_WINDOW_S = 3.0     # robot time compared: homing and two revolutions; further on, a twin a few per cent off drifts out of phase (chaotic: docs/twin.md, Fit)
MAX_START_S = 1.0          # a segment must begin this soon after power-up (the twin starts there)
MIN_ROWS = 50
MIN_GAIT_S = 1.0           # robot time in roll or walk the log must hold
GAP_FACTOR = 1.5           # a step in t_s over this many median steps is a gap
MODES = ("stop", "roll", "walk")
MODE_AT_S = 0.1            # a request that waited for homing is sent this early (as the tuner sends it)
WAITED_S = 0.15           # taken this soon after the last row of the homing push: it waited (homing then closes the legs, 0.03-0.11 s in the twin)


class FitError(StudyError):
    """A user error: one sentence, exit 2, nothing written."""


def reference(path, model, layout, segment=None, window_s=DEFAULT_WINDOW_S):
    """What the twin must reproduce: {"t", "front", "rear", "body" (lists
    over the segment's rows up to window_s), "schedule" [(t, mode)],
    "end_s", "notes" [text], "rows", "sha256"}."""
    from w2r.host import logfile
    from w2r.host.errors import HostError
    try:
        log = logfile.load(path)
    except HostError as e:
        raise FitError(str(e)) from None
    want = log.meta.get("spec_hash", "")
    have = f"0x{int(layout['spec_hash']):08x}"
    if want and want != have:
        raise FitError(f"{path} was recorded from firmware built with spec hash {want} and {model.path} hashes "
                       f"{have}: fit drives the twin with the robot's own firmware, so give the spec it ran")
    segs = log.segments()
    t_all = log.cols["t_s"]
    if segment is None:
        pick = max(range(len(segs)), key=lambda k: (t_all[segs[k][1] - 1] - t_all[segs[k][0]], -k))
    elif 1 <= segment <= len(segs):
        pick = segment - 1
    else:
        raise FitError(f"{path}: there is no segment {segment}: the log has {len(segs)} "
                       f"(each device restart starts a new one)")
    a, b = segs[pick]
    first_line = log.lines[a]
    t = t_all[a:b]
    if t[0] > MAX_START_S:
        raise FitError(f"{path}:{first_line}: segment {pick + 1} begins {t[0]:.2f} s after the device's power-up: "
                       f"fit replays the robot from power-up, so it needs a log started with the robot "
                       f"(the monitor running before the power-up or reset)")
    req = log.cols.get("req_mode") or log.cols["mode"]
    req_col = "req_mode" if "req_mode" in log.cols else "mode"
    homed_k = _homing_end(log, a, b, model)
    schedule, last, waited = [], "stop", False
    for k in range(a, b):
        m = req[k]
        if m not in MODES:
            raise FitError(f"{path}:{log.lines[k]}: column {req_col}: {m!r} is not a mode ({', '.join(MODES)})")
        if m != last:
            at = t_all[k]
            if not schedule and m != "stop" and homed_k is not None and (k == homed_k + 1 or t_all[k] - t_all[homed_k] <= WAITED_S):
                # taken the moment homing ended: the request waited for it
                # (the firmware refuses walk / roll until homed, and
                # `w2r-host send` waits), so the twin gets it early and
                # takes it at its own homing's end, as the robot did
                at, waited = MODE_AT_S, True
            elif k > a:
                # received somewhere in the row step before the row that shows it
                at = 0.5 * (t_all[k - 1] + t_all[k])
            schedule.append((round(at, 6), m))
            last = m
    end = min(t[-1], window_s)
    gait_s = 0.0
    mode = log.cols["mode"]
    for k in range(a + 1, b):
        if mode[k] in ("roll", "walk") and t_all[k] <= end:
            gait_s += t_all[k] - t_all[k - 1]
    if not any(m in ("roll", "walk") for _, m in schedule) or gait_s < MIN_GAIT_S:
        raise FitError(f"{path}:{first_line}: segment {pick + 1} holds {gait_s:.1f} s in roll or walk mode within "
                       f"the first {end:g} s: fit needs at least {MIN_GAIT_S:g} s of the robot moving")
    keep = [k for k in range(a, b) if t_all[k] <= end]
    if len(keep) < MIN_ROWS:
        raise FitError(f"{path}:{first_line}: segment {pick + 1} has {len(keep)} rows within its first {end:g} s: "
                       f"fit needs at least {MIN_ROWS}")
    ts = [t_all[k] for k in keep]
    steps = sorted(y - x for x, y in zip(ts, ts[1:]))
    med = steps[len(steps) // 2]
    holes = [(x, y) for x, y in zip(ts, ts[1:]) if y - x > GAP_FACTOR * med]
    gaps = [y - x for x, y in holes]
    notes = [f"segment {pick + 1} of {len(segs)} (lines {first_line}-{log.lines[b - 1]}), "
             f"{len(keep)} rows over {ts[0]:.2f}-{ts[-1]:.2f} s compared"
             + (f" (the rest of the segment, to {t[-1]:.2f} s, is past --window {window_s:g} s)"
                if t[-1] > end else "")]
    if gaps:
        notes.append(f"{len(gaps)} gaps in t_s (rows dropped or a reconnect; over {GAP_FACTOR:g}x the "
                     f"{med * 1000:.0f} ms row step), the longest {max(gaps):.2f} s: those times are not compared")
    notes.append(f"mode requests (from its {req_col} column): "
                 + " ".join(f"{m}@{tm:g}" for tm, m in schedule)
                 + (f" (the first was taken as homing ended, at {t_all[homed_k]:.2f} s in the log: the twin "
                    f"gets it at its own homing's end plus the log's wait after the robot's, and waits for the "
                    f"twin's homing)" if waited else ""))
    if log.dropped:
        notes.append(log.dropped_note().lstrip("; "))
    with open(path, "rb") as fh:
        digest = hashlib.sha256(fh.read()).hexdigest()
    mode = log.cols["mode"]
    gait_row = next((j for j, k in enumerate(keep) if mode[k] in ("roll", "walk")), len(keep))
    state = log.cols.get("state")
    duty = float((getattr(model, "homing", None) or {}).get("duty", 0) or 0)
    events = log_events(ts, [mode[k] for k in keep], None if state is None else [state[k] for k in keep],
                     floats([log.cols["t_state_s"][k] for k in keep]) if "t_state_s" in log.cols else None,
                     [log.cols["front_duty"][k] for k in keep], [log.cols["rear_duty"][k] for k in keep], duty)
    # the log's first state change in the gait, at its event's time (a row
    # after a gap may show it long after it happened): until then the legs
    # follow timers and the PIDs only (no guard on theta_G has fired)
    first_change = None
    if state is not None and gait_row < len(keep):
        first_change = next((te for kind, te in events if kind.startswith("state ") and te > ts[gait_row]), None)
    # a request that waited for homing: the twin takes it its own homing's
    # end plus the log's wait after the robot's (trial_task), not at a fixed
    # time, nor at the replay's next link poll (100 ms steps)
    home_s = next((te for kind, te in events if kind == "home"), None)
    taken_s = next((te for kind, te in events if kind.startswith("state ") and te >= (home_s or 0.0)), None)
    wait = None
    if waited and home_s is not None and taken_s is not None and taken_s > home_s:
        wait = {"home_s": home_s, "after_s": taken_s - home_s, "mode": schedule[0][1]}
    return {"gait_row": gait_row, "first_change_s": first_change, "events": events, "homing_duty": duty,
            "wait": wait, "holes": holes, "step_s": med, "t": ts, "front": [log.cols["front_deg"][k] for k in keep], "rear": [log.cols["rear_deg"][k] for k in keep],
            "body": [log.cols["body_deg"][k] for k in keep], "schedule": schedule, "end_s": ts[-1],
            "notes": notes, "rows": len(keep), "sha256": digest, "segment": pick + 1}


def _homing_end(log, a, b, model):
    """Index of the last row of the segment's start-up homing (a leg driven
    at the homing duty in stop mode), or None (no homing seen)."""
    duty = float((getattr(model, "homing", None) or {}).get("duty", 0) or 0)
    if duty <= 0:
        return None
    # the duty as telemetry shows it: 8-bit PWM steps (0.3 -> 0.298)
    tol = 1.5 / 255.0
    fd, rd, mode = log.cols["front_duty"], log.cols["rear_duty"], log.cols["mode"]
    last = None
    for k in range(a, b):
        if mode[k] != "stop":
            break
        if abs(abs(fd[k]) - duty) < tol or abs(abs(rd[k]) - duty) < tol:
            last = k
    return last


def floats(cells):
    """A text column as floats, or None where a cell is not a number (the
    events then fall back to row times)."""
    try:
        return [float(c) for c in cells]
    except (TypeError, ValueError):
        return None


def as_logged(ts, holes, step_s):
    """Indices of the twin's rows the log could have shown: those inside a
    gap of the log (dropped rows, a reconnect) are left out, so the twin's
    events are read by the same rule from the same rows as the log's. Read
    from every row instead, a state the log's gap hides (robot 2's S2,
    wholly inside the 0.3 s reconnect, docs/twin.md) is one event the log
    lacks, and every event after it is matched with the wrong one; and a
    dropped row at homing's end moves the log's "home" by half a row step
    and not the twin's, so the waited request went 5 ms early."""
    if not holes:
        return range(len(ts))
    keep, j, m = [], 0, 0.5 * step_s
    for i, t in enumerate(ts):
        while j < len(holes) and holes[j][1] - m <= t:
            j += 1
        if j < len(holes) and holes[j][0] + m < t:
            continue
        keep.append(i)
    return keep


def log_events(t, mode, state, t_state, fd, rd, duty):
    """The discrete events of a run, [(kind, time)] in order: the end of
    the start-up homing ("home": the first row whose duties leave the
    homing duty, at the middle of the row step before it: a dropped row
    there moves it by half a step) and each change
    of firmware state ("state NAME", at the row's t_s less its t_state_s,
    to the firmware's millisecond; the row step's middle where the log has
    no t_state_s). The same rule reads the log's rows and the twin's, so a
    twin that reproduces the robot finds the same events at the same
    times. The residual compares each stretch between events from its own
    start: those events are thresholds the firmware crosses (an encoder
    still for still_s against the stop, a guard on theta_G), so a value a
    hair away moves one by a whole loop or frame and, compared at fixed
    times, everything after it by that much (docs/twin.md, Fit)."""
    out = []
    tol = 1.5 / 255.0
    homing = duty > 0
    for k in range(1, len(t)):
        if homing and mode[k] == "stop" and mode[k - 1] == "stop":
            was = abs(abs(fd[k - 1]) - duty) < tol or abs(abs(rd[k - 1]) - duty) < tol
            now = abs(abs(fd[k]) - duty) < tol or abs(abs(rd[k]) - duty) < tol
            if was and not now:
                out.append(("home", 0.5 * (t[k - 1] + t[k])))
                homing = False
        elif homing and mode[k] != "stop":
            homing = False
        if state is not None and state[k] != state[k - 1]:
            at = t[k] - t_state[k] if t_state is not None and 0.0 <= t_state[k] <= t[k] - t[k - 1] + 0.02 \
                else 0.5 * (t[k - 1] + t[k])
            out.append(("state " + str(state[k]), at))
    return out

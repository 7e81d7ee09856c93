"""`w2r-design fit LOG --gait gait.yaml -o fitted.yaml`: the twin's
estimated parameters fitted to a user's robot from its monitor log.

    w2r-design fit run.csv --gait gait.yaml -o fitted.yaml [--fit KEY ...] [--trials N] [--seed S]

The twin is driven as the robot was: from power-up, with the log's mode
requests at the times the log shows them (its req_mode column, else the
mode column; one that waited for homing at the twin's own homing end plus
the log's wait), the firmware's native build in the loop. A trial's
residual is the RMS difference, over the log's rows, between the log's leg
angles and body angle (the firmware's own estimate, in both) and the
twin's, each stretch between the log's events (homing's end, each state
change) from the twin's matching event on (interpolated between the
twin's rows; the body angle's
difference wrapped to +-180 deg, so a log's wrapped angle needs no
unwrapping across its gaps). Rows that are missing (dropped frames, a
monitor's reconnect) are simply not compared; a device restart starts a
new segment (t_s begins again) and the longest is fitted unless
--segment says which.

The search is Optuna's seeded TPE (multivariate: the motor constants act
together) over the estimates' intervals in the spec's `parameters:`
section, trial 0 the spec's own values, on the studies runner
(w2r.hil.studies.runner: this process, local cores or a Dask scheduler;
the same seed gives the same fit for any worker count). The residual is
not smooth in the parameters (the firmware's guards switch on thresholds)
and has noise (the twin's IMU noise is not the robot's), so a gradient
fit would not do.

The uncertainty, with all fitted values free (they trade off: stall
torque against no-load speed and friction): the best values are run again
with --seeds other IMU noise seeds, and the spread of the mean square
residual they give is the rise the noise alone makes. A finite-difference
Jacobian of the residual series (each value moved alone, both ways, at
the best's phase shift) gives the Gauss-Newton curvature A = J^T J / M;
its step is the half-width the round before gave, so the curvature is
measured at the interval's own scale (the residual is rough at small
ones). Each interval is the widest of: where that quadratic, the other
values re-optimised, rises by the noise's spread (half-width
sqrt(delta (A^-1)_ii)); where the same quadratic scaled to the search
trials nearest the best rises by twice their scatter about it (the
roughness: a guard firing a loop earlier moves the residual more than
the noise does); and every trial within the noise's spread. A direction
the log does not pin down keeps its estimate; that is the answer, not a
failure. The motor constants trade off along a long valley (the legs'
log holds two duty levels), the CoM and the floor friction with them,
which a curvature at the best does not see the length of: each value of
the legs' stage is also profiled (held at values an eighth of its
estimate apart, the others re-fitted by scipy's least_squares at each,
then a held value left over the threshold re-fitted from the best run any
profile made near it), and its interval is the wider of that and the
above. The pairs whose correlation in A^-1 is 0.5 or more are reported.
fitted.yaml holds the best values where the spec
writes them and, in `parameters:`, each fitted estimate's interval
replaced by its fitted one and a `fitted:` text naming the log (its file
name, SHA-256 and rows), the residual and the interval it had before.
"""
from __future__ import annotations

import math
import os

from .fit_log import DEFAULT_WINDOW_S, MIN_ROWS, FitError, as_logged, floats, log_events, reference  # noqa: F401
from .fit_spec import verify, write_fitted, yaml_num

# The estimates a log of legs and body angle speaks to (issue 25: motor
# constants, gearbox friction and armature, CoM position, contact friction).
DEFAULT_KEYS = ("plant.stall_torque_nm", "plant.no_load_rpm", "plant.friction_nm", "plant.rotor_inertia_kgm2",
                "geometry.com_mm.y", "geometry.com_mm.z", "twin.floor_friction")
DEFAULT_TRIALS = 480       # the budget that reached the truth with all seven default keys free (docs/twin.md, Fit; 240 did not)
DEFAULT_SEEDS = 4          # extra IMU noise seeds for the noise floor
MAX_TRIALS = 5000
LOG_SCALE_RATIO = 4.0      # an interval spanning more than this ratio is searched on a log scale


# the log (fit_log.py) and fitted.yaml (fit_spec.py) are modules of their own


# ------------------------------------------------------------ one trial


def _interp(ts, vs, t):
    """Linear interpolation of vs(ts) at the sorted times t (held at the ends)."""
    out, j, n = [], 0, len(ts)
    for x in t:
        while j + 1 < n and ts[j + 1] < x:
            j += 1
        if j + 1 >= n or x <= ts[j]:
            out.append(vs[min(j, n - 1)] if x > ts[0] else vs[0])
            continue
        f = (x - ts[j]) / (ts[j + 1] - ts[j])
        out.append(vs[j] + f * (vs[j + 1] - vs[j]))
    return out


CHANNELS = ("front", "rear", "body")
RUN_PAST_S = 0.1           # the twin runs this far past the log's last row: an event of its own up to this much later still lines up


def _aligned(t, ref_events, sim_events):
    """Each log time moved to the twin's: rows from the log's k-th event on
    are compared with the twin's motion from its own k-th event (the events
    matched in order while their kinds agree; after the last match, its
    offset holds). Returns (times, offsets [(log time, twin - log)])."""
    offs = []
    for (ka, ta), (kb, tb) in zip(ref_events, sim_events):
        if ka != kb:
            break
        offs.append((ta, tb - ta))
    out, j, d = [], 0, 0.0
    for x in t:
        while j < len(offs) and offs[j][0] <= x + 1e-9:
            d = offs[j][1]
            j += 1
        out.append(x + d)
    return out, offs


def residual(result, ref):
    """{"total", "front", "rear", "body", "shift_s", "series"}: RMS
    differences in deg of the twin's run against the log's rows, each
    stretch between the log's events (events: homing's end, each state
    change) compared from the twin's matching event on. Compared at fixed
    times instead, a value that moves the end of homing by one encoder
    tick's wait, or a state change by one loop, moves the whole motion
    after it, and the residual jumps (4.3 deg at 50.5 rpm between 0.17 at
    50 and 0.56 at 51, hidden-value log, docs/twin.md): that, not the
    physics, made the second basin. What an event's time says of the
    values stays in the residual: a stretch that ends early in the twin
    compares the log's rest of it with the twin's next one. shift_s is the
    twin's offset at the log's first gait row's event (reported only)."""
    cols = result.columns
    rows = [line.split(",") for line in result.lines]
    idx = {c: cols.index(c) for c in ("t_s", "front_deg", "rear_deg", "unwrapped_deg", "mode", "state",
                                      "t_state_s", "front_duty", "rear_duty")}
    ts = [float(r[idx["t_s"]]) for r in rows]
    sims = {key: [float(r[idx[c]]) for r in rows]
            for key, c in (("front", "front_deg"), ("rear", "rear_deg"), ("body", "unwrapped_deg"))}
    seen = [rows[i] for i in as_logged(ts, ref.get("holes"), ref.get("step_s", 0.0))]
    sim_events = log_events([float(r[idx["t_s"]]) for r in seen], [r[idx["mode"]] for r in seen],
                         [r[idx["state"]] for r in seen], floats([r[idx["t_state_s"]] for r in seen]),
                         [float(r[idx["front_duty"]]) for r in seen], [float(r[idx["rear_duty"]]) for r in seen],
                         ref.get("homing_duty", 0.0))
    t, offs = _aligned(ref["t"], ref.get("events", []), sim_events)
    channels = ref.get("channels", CHANNELS)
    out, sq_all, series = {"front": 0.0, "rear": 0.0, "body": 0.0}, 0.0, []
    for key in channels:
        sim = _interp(ts, sims[key], t)
        if key == "body":
            d = [(a - b + 180.0) % 360.0 - 180.0 for a, b in zip(sim, ref[key])]
        else:
            d = [a - b for a, b in zip(sim, ref[key])]
        sq = sum(x * x for x in d)
        sq_all += sq
        series += d
        out[key] = math.sqrt(sq / len(d))
    out["total"] = math.sqrt(sq_all / (len(channels) * len(t)))
    k0 = ref["gait_row"]
    t_gait = ref["t"][k0] if k0 < len(ref["t"]) else None
    out["shift_s"] = next((dt for te, dt in reversed(offs) if t_gait is not None and te <= t_gait + 1e-9), 0.0)
    out["series"] = series
    out["matched"] = len(offs)
    return out


HOME_PAST_S = 0.3          # the homing-only run goes this far past the log's homing end
TAKE_S = 0.002             # a request sent at t is taken (the firmware's state change) at t + 2 ms: its frame at
                           # the link's baud rate and the next loop pass (measured on the twin: sent 0.893 s, S1 0.895 s)


def _schedule(spec, member, ref, timestep_s, offset_s=0.0):
    """The mode requests for this trial's twin. A first request that
    waited for homing is sent at the twin's own homing end (a run of the
    homing alone, which no request changes: the firmware refuses walk and
    roll until homed) plus the log's wait after the robot's. Sent early
    instead, the replay hands it over at its next link poll after homing
    (100 ms steps), and a value that ends homing one encoder tick sooner
    starts the gait 100 ms sooner: the residual's jumps and the second
    basin (docs/twin.md, Fit)."""
    from . import ensemble
    wait = ref.get("wait")
    if not wait:
        return ref["schedule"]
    pre, _ = ensemble.run_twin(spec, member, [], wait["home_s"] + HOME_PAST_S, timestep_s, {})
    cols = pre.columns
    rows = [line.split(",") for line in pre.lines]
    at = {c: cols.index(c) for c in ("t_s", "mode", "front_duty", "rear_duty")}
    rows = [rows[i] for i in as_logged([float(r[at["t_s"]]) for r in rows], ref.get("holes"), ref.get("step_s", 0.0))]
    ts = [float(r[at["t_s"]]) for r in rows]
    ev = log_events(ts, [r[at["mode"]] for r in rows], None, None, [float(r[at["front_duty"]]) for r in rows],
                 [float(r[at["rear_duty"]]) for r in rows], ref.get("homing_duty", 0.0))
    home = next((te for kind, te in ev if kind == "home"), None)
    if home is None:       # not homed by then: sent at the log's time, it waits for the twin's homing
        home = wait["home_s"]
    return [(round(home + wait["after_s"] - TAKE_S + offset_s, 6), wait["mode"])] + list(ref["schedule"][1:])


def trial_task(spec, values, plan):
    """One fit trial where this is called (this process or a Dask worker):
    the twin with these values and plan's noise seed, driven by the log's
    mode requests, against the log's rows. Pure in its arguments."""
    from . import ensemble
    member = {"i": 0, "values": {**plan.get("fixed", {}), **values}, "noise_seed": plan["noise_seed"],
              "noise_scale": plan.get("noise_scale", 1.0), "init_pitch_deg": 0.0, "step": None}
    ref = plan["ref"]
    with ensemble._LOCK:
        schedule = _schedule(spec, member, ref, plan["timestep_s"], plan.get("take_offset_s", 0.0))
        result, _ = ensemble.run_twin(spec, member, schedule, ref["end_s"] + RUN_PAST_S,
                                      plan["timestep_s"], {})
        r = residual(result, ref)
    if not plan.get("series"):
        del r["series"]     # only the Jacobian's runs need it; a search trial's result stays small
    faults = [line.split(",")[result.columns.index("fault")] for line in result.lines]
    r["fault"] = next((f for f in faults if f != "none"), None)
    return {"values": values, "residual": r}


# ------------------------------------------------------------ the search


def keys_to_fit(model, given):
    """The spec keys to fit: --fit's, else DEFAULT_KEYS that the spec marks
    estimate; each must be an estimate the spec writes."""
    est = {k: e["estimate"] for k, e in model.parameters if "estimate" in e}
    from .ensemble import REPLAY_ONLY
    keys = list(given) if given else [k for k in DEFAULT_KEYS if k in est]
    if not keys:
        raise FitError(f"{model.path}: none of {', '.join(DEFAULT_KEYS)} is marked estimate in its parameters: "
                       "section, so there is nothing to fit (name keys with --fit)")
    for k in keys:
        if k in REPLAY_ONLY:
            raise FitError(f"--fit {k}: the twin does not use it (replay plant only), so a log cannot fit it")
        if k not in est:
            raise FitError(f"--fit {k}: {model.path}'s parameters: section does not mark it estimate with an "
                           "interval, and fit searches an estimate's interval (`w2r-hil params` lists them)")
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise FitError(f"--fit {dup}: named twice")
    return [(k, est[k]) for k in keys]


def _log_scale(lo, hi):
    return lo > 0 and hi / lo > LOG_SCALE_RATIO


TPE_SHARE = 0.3            # of the trials: the global search (TPE)
POLISH_SHARE = 0.35        # ... the least-squares polish of the best (scipy); CMA-ES refines from TPE's best with the rest
CMA_SIGMA = 0.1            # CMA-ES's first step, in estimate widths
POLISH_STEP = 0.02         # the polish's finite-difference step, in estimate widths (unit or log scale): above
                           # the residual's roughness (a guard firing a loop earlier), under the basin's width
POLISH_STARTS = 2          # the best this many distinct trials are polished (the basins the search found)
POLISH_APART = 0.1         # ... distinct: at least this far apart in unit coordinates (max norm)
LOCAL_SIGMA = 0.04         # the local CMA-ES after the polish: its first step, in estimate widths


def cma_rounds(cma, until, by, dims, done, spec, plan, runner, on_trial):
    """Trials from CMA-ES generations until done holds `until`; a last,
    partial generation is run but not told (cmaes takes whole ones)."""
    while len(done) < until:
        n = min(cma.population_size, until - len(done))
        xs = [cma.ask() for _ in range(cma.population_size)]
        vals = [{k: _from_unit(k, x[j], lo, hi) for j, (k, (lo, hi)) in enumerate(dims)} for x in xs[:n]]
        results = runner.map([(spec, v, plan) for v in vals])
        for r in results:
            done.append({"number": len(done), "by": by, **r})
            if on_trial:
                on_trial(done)
        if n == cma.population_size:
            cma.tell([(x, r["residual"]["total"]) for x, r in zip(xs, results)])


def box_jacobian(run, x):
    """least_squares' Jacobian of run at x in the unit box: forward
    differences (backward at an upper bound), every point in one call of
    run, so a runner takes them in parallel."""
    import numpy as np
    steps = [POLISH_STEP if x[j] + POLISH_STEP <= 1.0 else -POLISH_STEP for j in range(len(x))]
    pts = [x.copy() for _ in steps]
    for j, h in enumerate(steps):
        pts[j][j] += h
    f0, *fs = run([x] + pts)
    return np.stack([(f - f0) / h for f, h in zip(fs, steps)], axis=1)


def _to_unit(k, v, lo, hi):
    if _log_scale(lo, hi):
        return (math.log(v) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return (v - lo) / (hi - lo)


def _from_unit(k, u, lo, hi):
    u = min(max(float(u), 0.0), 1.0)
    if _log_scale(lo, hi):
        return math.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
    return lo + u * (hi - lo)


def search(spec, model, ref, dims, trials, seed, runner, timestep_s, on_trial=None, fixed=None,
           polish_share=POLISH_SHARE, starts=POLISH_STARTS):
    """Optuna TPE over dims [(key, (lo, hi))] for TPE_SHARE of the trials
    (trial 0 the spec's own values), then CMA-ES (the cmaes package) from
    the best of them for the rest, each generation one batch on the runner.
    Returns [{"number", "values", "residual", "by"}] in order."""
    import warnings

    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    from ..params import resolve
    n_tpe = max(2, min(trials, int(round(trials * TPE_SHARE))))
    n_polish = int(round(trials * polish_share)) if trials >= 4 * (len(dims) + 1) else 0
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(20, max(5, n_tpe // 3)),
                                         multivariate=True)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    nominal = {k: float(resolve(model, k)) for k, _ in dims}
    study.enqueue_trial({k: min(max(nominal[k], lo), hi) for k, (lo, hi) in dims})
    plan = {"ref": ref, "noise_seed": seed, "timestep_s": timestep_s, "fixed": fixed or {}}
    done = []
    while len(done) < n_tpe:
        n = min(runner.workers, n_tpe - len(done))
        asked = [study.ask() for _ in range(n)]
        calls = []
        for t in asked:
            vals = {k: t.suggest_float(k, lo, hi, log=_log_scale(lo, hi)) for k, (lo, hi) in dims}
            calls.append((spec, vals, plan))
        for t, r in zip(asked, runner.map(calls)):
            study.tell(t, r["residual"]["total"])
            done.append({"number": len(done), "by": "TPE", **r})
            if on_trial:
                on_trial(done)
    if len(done) >= trials:
        return done
    import numpy as np
    from cmaes import CMA
    start = min(done, key=lambda d: (d["residual"]["total"], d["number"]))
    mean = np.array([_to_unit(k, start["values"][k], lo, hi) for k, (lo, hi) in dims])
    cma = CMA(mean=mean, sigma=CMA_SIGMA, bounds=np.array([[0.0, 1.0]] * len(dims)), seed=seed)
    cma_rounds(cma, trials - n_polish, "CMA-ES", dims, done, spec, plan, runner, on_trial)
    if n_polish:
        polish(spec, ref, dims, done, trials, seed, runner, timestep_s, on_trial, fixed, starts)
    return done


def polish(spec, ref, dims, done, trials, seed, runner, timestep_s, on_trial=None, fixed=None,
           n_starts=POLISH_STARTS):
    """scipy's least_squares (trust region reflective, the estimates'
    bounds) on the residual series from the best POLISH_STARTS distinct
    trials, in unit coordinates (each estimate's width 1, log scale where
    it spans a ratio: the per-parameter scaling). TPE and CMA-ES find the
    basin, but their best lies on the residual's rough floor; the series'
    Jacobian (forward differences of POLISH_STEP, the points run together
    on the runner) points down the basin's smooth part, which a scalar
    search samples too sparsely in seven dimensions. The phase shift is
    held at each start's own (the series stay comparable). Appends its runs
    to done until the budget (trials) is spent."""
    import numpy as np
    from scipy.optimize import least_squares

    class Spent(Exception):
        pass

    ranked = sorted(done, key=lambda d: (d["residual"]["total"], d["number"]))
    units = lambda d: np.array([_to_unit(k, d["values"][k], lo, hi) for k, (lo, hi) in dims])  # noqa: E731
    starts = []
    for d in ranked:
        if d["residual"].get("fault"):
            continue
        if all(np.max(np.abs(units(d) - units(s))) >= POLISH_APART for s in starts):
            starts.append(d)
        if len(starts) == n_starts:
            break
    for k0, start in enumerate(starts):
        budget = trials - len(done)
        if budget < len(dims) + 2:
            break
        if k0 + 1 < len(starts):
            budget //= len(starts) - k0     # the starts share what is left
        stop_at = len(done) + budget
        plan = {"ref": ref, "noise_seed": seed, "timestep_s": timestep_s, "fixed": fixed or {},
                "series": True}
        cache = {}

        def values_at(x):
            return {k: _from_unit(k, x[j], lo, hi) for j, (k, (lo, hi)) in enumerate(dims)}

        def run(xs):
            todo = [tuple(np.round(x, 12)) for x in xs]
            new = [x for x in dict.fromkeys(todo) if x not in cache]
            if len(done) + len(new) > stop_at:
                raise Spent
            for x, r in zip(new, runner.map([(spec, values_at(x), plan) for x in new])):
                series = np.array(r["residual"].pop("series"))
                cache[x] = series
                done.append({"number": len(done), "by": "least squares", **r})
                if on_trial:
                    on_trial(done)
            return [cache[x] for x in todo]

        def fun(x):
            return run([x])[0]

        def jac(x):
            return box_jacobian(run, x)

        x0 = np.clip(units(start), 0.0, 1.0)
        try:
            least_squares(fun, x0, jac=jac, bounds=(0.0, 1.0), method="trf", x_scale=1.0,
                          max_nfev=max(1, budget // (len(dims) + 1)))
        except Spent:
            pass
    # least_squares stops where the rough floor defeats its trust region;
    # what is left of the budget goes to a local CMA-ES about the best
    left = trials - len(done)
    if left >= 2:
        from cmaes import CMA
        best = min(done, key=lambda d: (d["residual"]["total"], d["number"]))
        plan = {"ref": ref, "noise_seed": seed, "timestep_s": timestep_s, "fixed": fixed or {}}
        cma = CMA(mean=np.clip(units(best), 0.0, 1.0), sigma=LOCAL_SIGMA,
                  bounds=np.array([[0.0, 1.0]] * len(dims)), seed=seed + 1)
        cma_rounds(cma, trials, "local CMA-ES", dims, done, spec, plan, runner, on_trial)


def noise_floor(spec, ref, values, seed, n_seeds, runner, timestep_s, fixed=None):
    """The best values' residuals over n_seeds other IMU noise seeds, and,
    where the first request waited for homing, with it taken a row step
    earlier and later: the host sends it on a telemetry frame, so when in
    that step it arrives is not the robot's to say (on the legs'
    deterministic stage this is the only spread there is)."""
    calls = [(spec, values, {"ref": ref, "noise_seed": seed + 1000 + k, "timestep_s": timestep_s,
                                             "fixed": fixed or {}})
             for k in range(n_seeds)]
    if ref.get("wait"):
        calls += [(spec, values, {"ref": ref, "noise_seed": seed, "timestep_s": timestep_s,
                                                  "fixed": fixed or {}, "take_offset_s": dt})
                  for dt in (-ref["step_s"], ref["step_s"])]
    return [r["residual"] for r in runner.map(calls)]


JAC_STEP = 1 / 16          # the Jacobian's first step, of the estimate's width (unit or log scale)
JAC_STEPS = (1 / 32, 1 / 4)  # its later steps' range: each the half-width the round before gave
JAC_ROUNDS = 3             # rounds of Jacobian: the curvature measured at the scale of the interval it gives
# Why rounds: the residual is rough at small scales (a guard fires a loop
# earlier or later) and far from quadratic over the estimate, so the
# curvature an interval needs is the secant over that interval's own width;
# a fixed small step measures the roughness and gives too narrow a one.


def jacobian_points(best_values, dims, steps):
    """The Jacobian's points: each parameter moved alone from the best by
    its step (unit coordinates) either way (one side only where the other
    would leave the estimate), the others at their fitted values.
    [(key, du, values)]."""
    out = []
    for k, (lo, hi) in dims:
        u = _to_unit(k, best_values[k], lo, hi)
        for side in (-1, 1):
            du = side * steps[k]
            if 0.0 <= u + du <= 1.0:
                out.append((k, du, {**best_values, k: _from_unit(k, u + du, lo, hi)}))
    return out


def series_calls(spec, ref, points, best, seed, timestep_s, fixed=None):
    """The best and the Jacobian's points, each returning its residual
    series at the best's phase shift (so the series are comparable)."""
    plan = {"ref": ref, "noise_seed": seed, "timestep_s": timestep_s, "series": True, "fixed": fixed or {}}
    return [(spec, vals, plan) for vals in [best["values"]] + [v for _, _, v in points]]


def curvature(dims, points, series):
    """The Gauss-Newton curvature of the mean square residual around the
    best, all parameters free: A = J^T J / M with J the residual series'
    finite-difference Jacobian in unit coordinates (central where both
    sides fit in the estimate) and M its length. Returns A^-1 as a list of
    rows, None where a direction is flat (the log does not pin it down:
    infinite)."""
    import numpy as np
    r0 = np.array(series[0])
    by = {}
    for (k, du, _), s in zip(points, series[1:]):
        by.setdefault(k, []).append((du, np.array(s)))
    cols = []
    for k, _ in dims:
        got = sorted(by.get(k, []), key=lambda x: x[0])
        if len(got) == 2:
            cols.append((got[1][1] - got[0][1]) / (got[1][0] - got[0][0]))
        elif len(got) == 1:
            cols.append((got[0][1] - r0) / got[0][0])
        else:
            cols.append(np.zeros_like(r0))
    J = np.stack(cols, axis=1)
    A = J.T @ J / len(r0)
    w, V = np.linalg.eigh(A)
    # a direction whose curvature is under 1e-9 of the largest is flat: its
    # inverse is infinite, and every parameter along it keeps its estimate
    flat = w <= 1e-9 * max(float(w[-1]), 1e-300)
    inv = np.zeros_like(A)
    for j in range(len(w)):
        if not flat[j]:
            inv += np.outer(V[:, j], V[:, j]) / w[j]
    loose = [bool(np.any(np.abs(V[i, flat]) > 1e-6)) for i in range(len(dims))]
    return inv, loose, J


SURFACE_RATIO = 1.5        # trials up to this times the best's RMS residual calibrate the curvature
SURFACE_MIN = 12           # ... or at least this many of the nearest


def calibrate(done, dims, best, J):
    """The Gauss-Newton quadratic's scale over the search trials near the
    best: their mean square residuals fitted by least squares as
    c + lam * du^T A du (A = J^T J / M, du a trial's offset from the best in
    unit coordinates). The residual is rough between neighbouring values
    (a guard fires a loop earlier or later: +-1.5 deg between 51 and 52
    rpm), so the curvature over the trials' spread, not at the best alone,
    is what an interval needs (lam < 1: flatter than the point says), and
    the scatter about the fit is that roughness. Returns (lam, scatter in
    deg^2, trials used) or None (too few trials)."""
    import numpy as np
    A = J.T @ J / J.shape[0]
    near = sorted(done, key=lambda d: (d["residual"]["total"], d["number"]))
    b = best["residual"]["total"]
    pick = [d for d in near if d["residual"]["total"] <= SURFACE_RATIO * b]
    if len(pick) < SURFACE_MIN:
        pick = near[:SURFACE_MIN]
    if len(pick) < 3:
        return None
    u0 = np.array([_to_unit(k, best["values"][k], lo, hi) for k, (lo, hi) in dims])
    X, y = [], []
    for d in pick:
        du = np.array([_to_unit(k, d["values"][k], lo, hi) for k, (lo, hi) in dims]) - u0
        X.append([1.0, float(du @ A @ du)])
        y.append(d["residual"]["total"] ** 2)
    X, y = np.array(X), np.array(y)
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    scatter = float(np.sqrt(np.mean((X @ coef - y) ** 2)))
    return float(coef[1]), scatter, len(pick)


def half_widths(dims, inv, loose, delta):
    """Each key's half-width in unit coordinates (None: not pinned down)."""
    return {k: None if loose[i] else math.sqrt(max(delta, 0.0) * max(float(inv[i][i]), 0.0))
            for i, (k, _) in enumerate(dims)}


SD_K = 2.0                 # the calibrated quadratic may rise by this many times the trials' scatter about it (~2 sd)


def _bounds(k, best_v, h, plo, phi):
    u = _to_unit(k, best_v, plo, phi)
    return _from_unit(k, u - h, plo, phi), _from_unit(k, u + h, plo, phi)


def intervals(done, dims, best, inv, loose, delta, floor_u, surf, deterministic=False):
    """Each key's interval, the widest of: (a) where the Gauss-Newton
    quadratic at the best, the other values re-optimised, rises by at most
    delta (the noise seeds' spread of the mean square residual):
    half-width sqrt(delta * inv_ii) in unit coordinates, at least the last
    Jacobian step (finer is not resolved by it); (b) the same quadratic
    scaled by lam (calibrate: its scale over the trials near the best) with
    SD_K times their scatter about it as the rise (the residual's
    roughness: a rise under it is not evidence against a value); (c) every
    search trial within delta of the best. A direction the curvature finds
    flat, or a calibration that finds no rise (lam <= 0), keeps the
    estimate. Returns ({key: (lo, hi)}, trials within delta,
    [(key_a, key_b, r)] of the pairs with |r| >= 0.5, from inv)."""
    b2 = best["residual"]["total"] ** 2
    lam, scatter, _ = surf if surf is not None else (None, 0.0, 0)
    # a trial within the noise's spread of the best is as consistent with
    # the log as the best; where there is no noise (the legs' deterministic
    # stage), so is one within the residual's own roughness
    good = [d for d in done if d["residual"]["total"] ** 2 - b2 <= (max(delta, SD_K * scatter) if deterministic
                                                                   else delta)]
    out, n = {}, len(dims)
    for i, (k, (plo, phi)) in enumerate(dims):
        if loose[i] or (lam is not None and lam <= 0):
            lo, hi = plo, phi
        else:
            h = max(math.sqrt(max(delta, 0.0) * max(float(inv[i][i]), 0.0)), floor_u[k])
            if lam is not None:
                h = max(h, math.sqrt(SD_K * scatter * max(float(inv[i][i]), 0.0) / lam))
            lo, hi = _bounds(k, best["values"][k], h, plo, phi)
        vals = [d["values"][k] for d in good]
        out[k] = (min([lo] + vals), max([hi] + vals))
    cov, flat = inv, loose
    pairs = []
    for i in range(n):
        for j in range(i + 1, n):
            if flat[i] or flat[j] or cov[i][i] <= 0 or cov[j][j] <= 0:
                continue
            c = float(cov[i][j]) / math.sqrt(float(cov[i][i]) * float(cov[j][j]))
            if abs(c) >= 0.5:
                pairs.append((dims[i][0], dims[j][0], c))
    pairs.sort(key=lambda p: (-abs(p[2]), p[0], p[1]))
    return out, len(good), pairs


PROFILE_STEP = 1 / 8        # the profile's step along the held value, of the estimate's width (unit or log scale)
PROFILE_NFEV = 3            # least_squares evaluations (each a Jacobian of the others) per held value
# Why this coarse: 1/16 with 8 evaluations made the whole fit 3x as long (60 -> 180 s CPU) and moved the
# second hidden robot's friction interval by 0.002 N m only (docs/twin.md, Fit): the valley's floor, not the
# profile's resolution, sets where it ends.
PROFILE_PAST = 2            # held values over the threshold walked past the first (three in a row end a side)


def profile(spec, ref, dims, best, keys, threshold, seed, runner, timestep_s, fixed=None, done=(),
            inv=None):
    """Profile likelihood of each key in keys: the key held at values
    PROFILE_STEP apart from the best outward, either way to the estimate's
    ends, the other values re-fitted at each by scipy's least_squares
    (trust region reflective, in the estimate's bounds) warm-started from
    the held value before (a continuation along the valley the motor
    constants trade off in; each start the best of that, the curvature's
    profile trace and the best run so far at the held value, the search's
    or any profile's), and the profile the least RMS residual any of its
    runs reached. A side stops once PROFILE_PAST + 1 held values in a row
    lie over threshold (the fit's noise floor: a rough floor may dip back
    under it). Once every key has walked, a held value over threshold is
    re-fitted again from the best run any profile made near it, where that
    is better than its own (the valley is narrower than the re-fit's
    steps, so a continuation can lose it that another key's walk
    crossed). The interval is
    where the profile stays within threshold, its ends interpolated
    linearly in the residual between the last held value inside and the
    first outside (the estimate's end where it never leaves). Why: the
    curvature at the best measures the valley's walls there, not how far
    the valley floor runs at the same residual; the profile walks it.
    Returns {key: {"interval", "points": [(value, residual)], "runs"}}."""
    import numpy as np
    from scipy.optimize import least_squares
    plan = {"ref": ref, "noise_seed": seed, "timestep_s": timestep_s, "fixed": fixed or {}, "series": True}
    u_best = {k: _to_unit(k, best["values"][k], lo, hi) for k, (lo, hi) in dims}
    # every run, the profiles' own re-fits included: after the walks, a
    # second start for a held value left over threshold (one key's walk can
    # cross the valley floor another's continuation lost: the second hidden
    # robot's no-load speed profile 0.21 deg at 44.8 rpm from its own
    # continuation, 0.16 re-fitted from a run of another walk, docs/twin.md).
    # The walks themselves start from the search's trials only, so that
    # each point can only improve on the continuation's (taking a pool
    # start in the walk moved a later walk off its path: 0.14 -> 0.19 deg)
    pool = [{"values": d["values"], "total": d["residual"]["total"]} for d in done]
    runs = {}

    def refit(k, u_k, x0):
        plo, phi = dict(dims)[k]
        others = [(j, (lo, hi)) for j, (lo, hi) in dims if j != k]
        cache = {}

        def values_at(x):
            v = {j: _from_unit(j, x[i], lo, hi) for i, (j, (lo, hi)) in enumerate(others)}
            v[k] = _from_unit(k, u_k, plo, phi)
            return v

        def run(xs):
            todo = [tuple(np.round(x, 12)) for x in xs]
            new = [x for x in dict.fromkeys(todo) if x not in cache]
            for x, r in zip(new, runner.map([(spec, values_at(x), plan) for x in new])):
                cache[x] = np.array(r["residual"]["series"])
                pool.append({"values": values_at(x), "total": math.sqrt(float(np.mean(cache[x] ** 2)))})
            runs[k] = runs.get(k, 0) + len(new)
            return [cache[x] for x in todo]

        def jac(x):
            return box_jacobian(run, x)

        # the start: the best of the given ones (the held value before's
        # re-fit: the continuation; the curvature's profile trace: the
        # others' Gauss-Newton optimum with this one held; the best run so
        # far at this held value: the valley need not be straight)
        starts = [np.clip(x, 0.0, 1.0) for x in x0]
        f0 = run(starts)
        x0 = starts[min(range(len(starts)), key=lambda i: (float(np.mean(f0[i] ** 2)), i))]
        if others:
            least_squares(lambda x: run([x])[0], x0, jac=jac, bounds=(0.0, 1.0),
                          method="trf", x_scale=1.0, max_nfev=PROFILE_NFEV)
        x, f = min(cache.items(), key=lambda kv: (float(np.mean(kv[1] ** 2)), kv[0]))
        return np.array(x), math.sqrt(float(np.mean(f ** 2)))

    def others_u(k, values):
        return np.array([_to_unit(j, values[j], lo, hi) for j, (lo, hi) in dims if j != k])

    searched = len(pool)

    def nearest(k, u_k, below=math.inf, among=None):
        """The best run (of the first `among` in the pool: default all) with
        k within half a profile step of u_k, if under `below`: [its other
        values in unit coordinates] or []."""
        plo, phi = dict(dims)[k]
        near = [d for d in pool[:among] if d["total"] < below
                and abs(_to_unit(k, d["values"][k], plo, phi) - u_k) <= PROFILE_STEP / 2]
        if not near:
            return []
        return [others_u(k, min(near, key=lambda d: d["total"])["values"])]

    walked = {}
    for k, (plo, phi) in dims:
        if k not in keys:
            continue
        i_k = [j for j, _ in dims].index(k)
        io = [i for i, (j, _) in enumerate(dims) if j != k]
        x_best = others_u(k, best["values"])

        def trace(u_k):
            if inv is None or inv[i_k][i_k] <= 0:
                return []
            return [x_best + np.array([inv[i][i_k] for i in io]) / inv[i_k][i_k] * (u_k - u_best[k])]

        for side in (-1, 1):
            w, x0, u, out_run = [(u_best[k], best["residual"]["total"])], x_best, u_best[k], 0
            while out_run <= PROFILE_PAST and (u < 1.0 if side > 0 else u > 0.0):
                u = min(max(u + side * PROFILE_STEP, 0.0), 1.0)
                x0, r = refit(k, u, [x0] + trace(u) + nearest(k, u, among=searched))
                w.append((u, r))
                out_run = out_run + 1 if r > threshold else 0
            walked[(k, side)] = w
    # second pass, once every profile has walked: a held value left over
    # threshold is re-fitted from the best run any profile made near it,
    # where that run is better than the point's own re-fit
    for (k, side), w in walked.items():
        for i in range(1, len(w)):
            u, r = w[i]
            if r <= threshold:
                continue
            start = nearest(k, u, below=r)
            if start:
                _, r2 = refit(k, u, start)
                if r2 < r:
                    w[i] = (u, r2)
    out = {}
    for k, (plo, phi) in dims:
        if k not in keys:
            continue
        ends, points = {}, [(u_best[k], best["residual"]["total"])]
        for side in (-1, 1):
            w = walked[(k, side)]
            inside = max(i for i, (_, r) in enumerate(w) if r <= threshold or i == 0)
            if inside + 1 < len(w):
                # the edge: where the profile crosses threshold between the held values
                (u0, r0), (u1, r1) = w[inside], w[inside + 1]
                ends[side] = u0 + (u1 - u0) * (threshold - r0) / (r1 - r0) if r1 > r0 and threshold > r0 else u0
            else:
                ends[side] = w[-1][0]
            points += w[1:]
        points.sort()
        out[k] = {"interval": (_from_unit(k, ends[-1], plo, phi), _from_unit(k, ends[1], plo, phi)),
                  "points": [(_from_unit(k, u, plo, phi), r) for u, r in points], "runs": runs.get(k, 0)}
    return out



# ------------------------------------------------------------ the command


def add_arguments(f):
    f.add_argument("log", metavar="LOG", help="monitor log of the robot (w2r-host monitor --csv or --mcap)")
    f.add_argument("--gait", required=True, metavar="SPEC.yaml",
                   help="the spec the robot's firmware was built from (its hash must match the log's)")
    f.add_argument("-o", "--output", required=True, metavar="FITTED.yaml",
                   help="the spec with the fitted values and intervals to write")
    f.add_argument("--fit", action="append", default=None, metavar="KEY",
                   help="a parameter to fit, a key of the spec's parameters: section marked estimate "
                        "(repeatable; default: " + ", ".join(DEFAULT_KEYS) + " where marked estimate)")
    f.add_argument("--trials", type=int, default=DEFAULT_TRIALS, metavar="N",
                   help="number of twin runs in the search, 2..%d (default %%(default)s)" % MAX_TRIALS)
    f.add_argument("--seed", type=int, default=1,
                   help="seed of the search and of the twin's IMU noise (unitless; default %(default)s)")
    f.add_argument("--seeds", type=int, default=DEFAULT_SEEDS, metavar="K",
                   help="number of other IMU noise seeds the best values run with, for the noise floor, 1..64 "
                        "(default %(default)s)")
    f.add_argument("--window", type=float, default=DEFAULT_WINDOW_S, metavar="S",
                   help="robot time from power-up to compare, in s, 1..600 (default %(default)g)")
    f.add_argument("--segment", type=int, default=None, metavar="N",
                   help="of a log spanning device restarts, the segment to fit (a count from 1; default: the longest)")
    f.add_argument("--timestep-ms", type=float, default=1.0, metavar="MS",
                   help="the physics time step in ms, 0.1..2.5 (default %(default)g)")
    f.add_argument("--workers", type=int, default=None, metavar="K",
                   help="number of local worker processes (default: 1; more start a Dask LocalCluster)")
    f.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run the trials on this Dask scheduler's workers (default: local processes, --workers)")


STAGE1_SHARE = 0.6         # of the trials: every value on the legs' deterministic part (short, cheap runs)
DET_POLISH_SHARE = 0.5     # there the residual has no noise: half the stage's trials to least-squares descents
DET_STARTS = 3             # ... from the best distinct trials (the basins TPE and CMA-ES found)


def _upto(ref, t_end, channels=CHANNELS):
    keep = [i for i, t in enumerate(ref["t"]) if t <= t_end]
    out = dict(ref)
    for k in ("t", "front", "rear", "body"):
        out[k] = [ref[k][i] for i in keep]
    out["end_s"] = out["t"][-1]
    out["gait_row"] = min(ref["gait_row"], len(keep))
    out["channels"] = channels
    return out


def plan_stages(spec, model, ref, dims, trials, seed, runner, timestep_s):
    """The fit's stages. The log's legs, until the IMU's noise first
    reaches them (homing at a fixed duty, the PIDs closing the legs, the
    rest before the first roll: no guard on theta_G has fired yet), are a
    deterministic response of the motors alone: no noise floor, a smooth
    residual, so every value is fitted there first, on the leg channels
    (the CoM and the floor set the legs' load at rest too), and the motor
    constants (plant.*) are taken from that stage. The rest (CoM, floor
    friction) are fitted again over the whole window, every channel, with
    the motor constants held. Where the noise reaches the legs at once,
    or one group is empty, one stage fits everything over the window.
    The window's end: the log's first state change after its first gait
    row (the S1 rest ending in R1's kick, A's dwell ending in B), the
    first event a guard on theta_G may move by a sample."""
    motor = [d for d in dims if d[0].startswith("plant.")]
    rest = [d for d in dims if not d[0].startswith("plant.")]
    whole = [{"ref": ref, "dims": dims, "keys": [k for k, _ in dims], "trials": trials, "profile": [k for k, _ in motor],
              "what": f"all {len(dims)} values over the first {ref['end_s']:.2f} s, every channel"}]
    if not motor or not rest or trials < 16:
        return whole
    t_det = ref.get("first_change_s")
    if t_det is None:
        return whole
    early = _upto(ref, t_det, ("front", "rear"))
    moving = max(early["front"] + early["rear"], default=0) - min(early["front"] + early["rear"], default=0)
    if len(early["t"]) < MIN_ROWS or moving < 10.0:
        return whole
    n1 = max(8, int(round(trials * STAGE1_SHARE)))
    return [{"ref": early, "dims": dims, "keys": [k for k, _ in motor], "trials": n1, "polish": (DET_POLISH_SHARE, DET_STARTS),
             # every value profiled, not the motor constants only: the CoM and the floor friction lie along
             # the same valley (the second hidden robot: floor friction ~ CoM y +0.58, ~ stall torque +0.57),
             # whose length a curvature at the best does not see (its floor friction's [0.405, 0.502]
             # missed the truth's 0.4, docs/twin.md)
             "profile": [k for k, _ in dims],
             "what": f"stage 1: all {len(dims)} values on the legs over {early['t'][0]:.2f}-"
                     f"{early['end_s']:.2f} s, before the IMU noise reaches them; the {len(motor)} motor "
                     "constants taken from here (and any other value it pins down more narrowly than stage 2)"},
            {"ref": ref, "dims": rest, "keys": [k for k, _ in rest], "trials": max(2, trials - n1),
             "what": f"stage 2: the other {len(rest)} over the first {ref['end_s']:.2f} s, every channel, the "
                     "motor constants held at stage 1's"}]


def fit_stage(spec, model, ref, dims, trials, seed, n_seeds, runner, timestep, fixed, polish,
              profile_keys=()):
    """One stage: the search, the noise floor, the curvature and the intervals."""
    done = search(spec, model, ref, dims, trials, seed, runner, timestep,
                  on_trial=_progress(trials), fixed=fixed, polish_share=polish[0], starts=polish[1])
    best = min(done, key=lambda d: (d["residual"]["total"], d["number"]))
    floor = noise_floor(spec, ref, best["values"], seed, n_seeds, runner, timestep, fixed)
    sq = [r["total"] ** 2 for r in floor]
    # the noise's own spread of the mean square residual: the same values
    # over other IMU noise seeds (and the best's own) differ by this much,
    # so a rise under it is not evidence against a value
    delta = max(sq) - min(sq + [best["residual"]["total"] ** 2])
    steps = {k: JAC_STEP for k, _ in dims}
    for _ in range(JAC_ROUNDS):
        points = jacobian_points(best["values"], dims, steps)
        series = [r["residual"]["series"]
                  for r in runner.map(series_calls(spec, ref, points, best, seed, timestep, fixed))]
        inv, loose, J = curvature(dims, points, series)
        h = half_widths(dims, inv.tolist(), loose, delta)
        last, steps = steps, {k: min(max(JAC_STEPS[1] if h[k] is None else h[k], JAC_STEPS[0]), JAC_STEPS[1])
                              for k, _ in dims}
    threshold = math.sqrt(best["residual"]["total"] ** 2 + delta)
    surf = calibrate(done, dims, best, J)
    fitted_iv, n_good, pairs = intervals(done, dims, best, inv.tolist(), loose, delta, last, surf,
                                         deterministic=ref.get("channels") == ("front", "rear"))
    # the deterministic stage's trials count within the residual's roughness too (intervals): so does the profile
    p_thr = math.sqrt(best["residual"]["total"] ** 2 + max(delta, SD_K * surf[1])) \
        if surf is not None and ref.get("channels") == ("front", "rear") else threshold
    prof = profile(spec, ref, dims, best, profile_keys, p_thr, seed, runner, timestep, fixed, done,
                   inv.tolist())
    for k, p in prof.items():
        fitted_iv[k] = (min(fitted_iv[k][0], p["interval"][0]), max(fitted_iv[k][1], p["interval"][1]))
    return {"profile": prof, "profile_threshold": p_thr, "done": done, "best": best, "floor": floor, "threshold": threshold, "fitted_iv": fitted_iv,
            "n_good": n_good, "pairs": pairs, "loose": loose, "steps": last, "surf": surf, "dims": dims,
            "ref": ref}


def run_cli(args, out=None) -> int:
    import sys

    from w2r.codegen.cli_common import write_atomic

    from .. import build as hilbuild
    from . import runner as runner_mod
    out = out or sys.stdout
    if not 2 <= args.trials <= MAX_TRIALS:
        raise FitError(f"--trials {args.trials}: give 2 to {MAX_TRIALS} twin runs")
    if not 1 <= args.seeds <= 64:
        raise FitError(f"--seeds {args.seeds}: give 1 to 64 noise seeds")
    if not (1.0 <= args.window <= 600.0):
        raise FitError(f"--window {args.window:g}: give 1 to 600 s of robot time")
    if not (0.1 <= args.timestep_ms <= 2.5):
        raise FitError(f"--timestep-ms {args.timestep_ms:g}: give 0.1 to 2.5 ms")
    from w2r.codegen.outpath import OutputError, check
    try:
        check(args.output)      # the output-path rule, before the fit's minutes of work
    except OutputError as exc:
        raise FitError(f"-o {args.output}: {exc.strerror}") from None
    if os.path.abspath(args.output) == os.path.abspath(args.gait):
        raise FitError(f"-o {args.output}: that is the input spec; write the fitted spec to another file")
    if not os.path.isfile(args.gait):
        raise FitError(f"--gait {args.gait}: no such spec file")
    from w2r.host import spec as hostspec
    from w2r.host.errors import HostError
    try:
        layout, model = hostspec.load(args.gait)
    except HostError as e:
        raise FitError(str(e)) from None
    if len(model.sources) > 1:
        # fitted.yaml is the spec with the values rewritten where they are
        # written, and they may be written in the base: one file holds all
        raise FitError(f"--gait {args.gait} extends {model.sources[1]}: w2r-design fit rewrites the fitted values "
                       "where they are written, so it needs a whole spec (one without extends:); fit the base spec")
    with open(args.gait, encoding="utf-8") as fh:
        spec_text = fh.read()
    from . import ensemble
    spec = ensemble.spec_bundle(args.gait)
    dims = keys_to_fit(model, args.fit)
    ref = reference(args.log, model, layout, args.segment, args.window)
    timestep = args.timestep_ms / 1000.0
    hilbuild.build("normal", spec=args.gait, model=model)   # one build, before any worker starts
    runner = runner_mod.make(trial_task, args.workers or 1, args.scheduler)
    try:
        stages = plan_stages(spec, model, ref, dims, args.trials, args.seed, runner, timestep)
        fixed, results = {}, []
        for st in stages:
            res = fit_stage(spec, model, st["ref"], st["dims"], st["trials"], args.seed, args.seeds,
                            runner, timestep, fixed, st.get("polish", (POLISH_SHARE, POLISH_STARTS)),
                            st.get("profile", ()))
            fixed = {**fixed, **res["best"]["values"]}
            results.append((st, res))
    finally:
        runner.close()
    name = os.path.basename(args.log)
    # each value from the stage that pins it down most narrowly (each
    # stage's interval is one from its own rows; the motor constants are
    # stage 1's, where the legs carry no noise)
    where = {}
    for k, (plo, phi) in dims:
        cands = [(st, res) for st, res in results if k in st["keys"]] or \
                [(st, res) for st, res in results if k in res["fitted_iv"]]
        cands += [(st, res) for st, res in results if k in res["fitted_iv"] and (st, res) not in cands
                  and not k.startswith("plant.")]
        width = lambda c: _to_unit(k, c[1]["fitted_iv"][k][1], plo, phi) - _to_unit(k, c[1]["fitted_iv"][k][0], plo, phi)  # noqa: E731
        where[k] = min(cands, key=width)
    for st, res in results:
        st["shown"] = [k for k, _ in dims if where[k][0] is st]
    fitted_iv = {k: where[k][1]["fitted_iv"][k] for k, _ in dims}
    best_values = {k: where[k][1]["best"]["values"][k] for k, _ in dims}

    def note(key):
        lo, hi = fitted_iv[key]
        plo, phi = dict(dims)[key]
        st, res = where[key]
        best, base = res["best"], res["done"][0]
        return (f"w2r-design fit of {name} (sha256 {ref['sha256'][:12]}, segment {ref['segment']}, {ref['rows']} rows "
                f"to {ref['end_s']:.2f} s; {st['what']}): {yaml_num(best['values'][key])}, interval [{yaml_num(lo)}, {yaml_num(hi)}] "
                f"({res['n_good']} of {len(res['done'])} trials within {res['threshold']:.2f} deg, the noise's spread; "
                f"the interval from the residual's curvature with all values fitted in that stage free"
                + (", or its profile likelihood's where that is wider" if key in res.get("profile", {}) else "") + "); residual "
                f"{best['residual']['total']:.2f} deg RMS against the spec's values' {base['residual']['total']:.2f}; "
                f"estimate before the fit [{yaml_num(plo)}, {yaml_num(phi)}]")
    text = write_fitted(spec_text, args.gait, best_values, fitted_iv, dims, note)
    verify(text, args.gait, best_values, fitted_iv)
    report = "".join(report_text(args, model, st, res, i == 0) for i, (st, res) in enumerate(results))
    report += (f"{args.output}: {len(dims)} values and their intervals written, each with a fitted: text naming "
               f"{os.path.basename(args.log)}\n")
    write_atomic(args.output, text)
    out.write(report)
    return 0


def _progress(total):
    import sys
    if not sys.stderr.isatty():
        return None

    def on(done):
        best = min(d["residual"]["total"] for d in done)
        sys.stderr.write(f"\rtrials {len(done)}/{total}, best residual {best:.2f} deg")
        if len(done) == total:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return on


def report_text(args, model, st, res, first):
    """One stage's part of the fit's report (deterministic: no times, no worker count)."""
    from ..params import resolve
    from w2r.codegen.parameters import PHYSICAL
    ref, dims, done, best, floor = res["ref"], res["dims"], res["done"], res["best"], res["floor"]
    threshold, fitted_iv, n_good, pairs = res["threshold"], res["fitted_iv"], res["n_good"], res["pairs"]
    loose, steps, surf = res["loose"], res["steps"], res["surf"]

    def parts(r):
        chans = ", ".join(f"{c} {r[c]:.2f}" for c in ref.get("channels", CHANNELS))
        return f"{r['total']:.2f} deg ({chans})" + (f", fault {r['fault']}" if r.get("fault") else "")
    base = done[0]
    lines = []
    if first:
        lines.append(f"fit of {args.log} to {args.gait}: " + ref["notes"][0])
        lines += ["  " + n for n in ref["notes"][1:]]
    lines.append(f"{st['what']}:")
    n_tpe = sum(1 for d in done if d["by"] == "TPE")
    n_lsq = sum(1 for d in done if d["by"] == "least squares")
    n_loc = sum(1 for d in done if d["by"] == "local CMA-ES")
    lines.append(f"searched {len(dims)} estimates with Optuna TPE ({n_tpe} trials), then CMA-ES from its best "
                 f"({len(done) - n_tpe - n_lsq - n_loc}), then scipy least_squares on the residual series from the best "
                 f"{st.get('polish', (0, POLISH_STARTS))[1]} distinct ({n_lsq}) and a local CMA-ES about the best "
                 f"({n_loc}), seed {args.seed}: {len(done)} twin runs of "
                 f"{ref['end_s']:.2f} s at {args.timestep_ms:g} ms, IMU noise seed {args.seed}")
    lines.append(f"residual, RMS over the rows: spec's values {parts(base['residual'])}")
    lines.append(f"                             fitted (trial {best['number']}) {parts(best['residual'])}")
    fl = [r["total"] for r in floor]
    n_take = 2 if ref.get("wait") else 0
    lines.append(f"noise floor: the fitted values over {len(fl) - n_take} other IMU noise seeds"
                 + (" and with the waited request a row step either way" if n_take else "")
                 + f" give {min(fl):.2f}-{max(fl):.2f} "
                 f"deg; a mean square residual within their spread of the best's (residual {threshold:.2f} deg) is as "
                 f"consistent with the log as the best: {n_good} of {len(done)} trials are")
    lines.append(f"intervals, each the widest of: the Gauss-Newton curvature at the best (finite-difference Jacobian "
                 f"of the residual series; {JAC_ROUNDS} rounds of up to {2 * len(dims)} runs, each step the half-width the "
                 f"round before gave, {yaml_num(min(steps.values()))}-{yaml_num(max(steps.values()))} of the estimates in the "
                 f"last) where that rise is reached with the other values re-optimised; those trials; and")
    if surf is not None:
        lines.append(f"  that curvature scaled to the {surf[2]} search trials nearest the best (x {surf[0]:.3g}), where "
                     f"it rises by {SD_K:g} x their scatter about it ({surf[1]:.2f} deg^2 of mean square residual: the "
                     f"residual's roughness) with the other values re-optimised")
    flat = [a or (surf is not None and surf[0] <= 0) for a in loose]
    if any(flat):
        lines.append("  not pinned down by this log (a flat direction: the estimate kept): "
                     + ", ".join(k for (k, _), f in zip(dims, flat) if f))
    for k, p in res.get("profile", {}).items():
        lines.append(f"  and the profile likelihood of {k} (held at each value, the other {len(dims) - 1} re-fitted by "
                     f"least_squares, {p['runs']} runs): where it stays within {res['profile_threshold']:.2f} deg, "
                     f"[{yaml_num(p['interval'][0])}, {yaml_num(p['interval'][1])}]; "
                     + ", ".join(f"{yaml_num(v)} {r:.2f}" for v, r in p["points"]))
    lines.append("correlated pairs (|r| >= 0.5, from the curvature): "
                 + ("; ".join(f"{a} ~ {b} {c:+.2f}" for a, b, c in pairs) if pairs else "none"))
    lines.append(f"{'parameter':28s} {'unit':>7s} {'spec':>9s} {'fitted':>9s} {'interval':>21s} {'estimate before':>21s}")
    for k, (plo, phi) in dims:
        if k not in st["shown"]:
            continue
        lo, hi = fitted_iv[k]
        lines.append(f"{k:28s} {PHYSICAL[k][0]:>7s} {yaml_num(float(resolve(model, k))):>9s} {yaml_num(best['values'][k]):>9s} "
                     f"{'[' + yaml_num(lo) + ', ' + yaml_num(hi) + ']':>21s} {'[' + yaml_num(plo) + ', ' + yaml_num(phi) + ']':>21s}")
    return "\n".join(lines) + "\n"

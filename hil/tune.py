"""Gait tuning in the physics twin (`w2r-design tune`).

A trial is one set of values for the spec's tunables (`tunables:`), run in
the closed-loop twin over a set of scenarios (flat ground and variations of
friction, slope, a step, the IMU noise seed). The values go to the firmware
through the same set_param frames `w2r-host set` sends, so every trial runs
the one native build of the input spec: nothing is regenerated or rebuilt
per trial.

A scenario fails when the firmware faults, the gait enters a recovery (the
spec's `recoveries` counter moves after the first roll: from rest, S1's
rest timer and R1's kick are how the rolling gait starts), or the robot makes no progress (speed
below --min-speed or less than one revolution when rolling). A trial fails
when any scenario fails; otherwise its objective is the worst case over the
scenarios (highest eq. (4)-(5) cost of transport, or lowest speed), and the
mean is reported beside it.

With --robust N the scenarios give way to one fixed ensemble of N members
(w2r.hil.studies.ensemble: the spec's estimated parameters drawn from their
intervals, noise seeds, start pitches), and a trial's score is the
--quantile of its members' objective, a failed member counting as the
worst (ensemble.robust_trial_task).

The search is Optuna's TPE sampler, seeded. Trials are asked in batches of
as many as there are workers, run in parallel and told back in the order
they were asked, so the same seed and worker count give the same trials
(and one worker is plain sequential search). Trials run in this process with
one worker, otherwise on a Dask distributed cluster: a LocalCluster on
loopback by default, or an existing scheduler (--scheduler); a trial lost
with a worker is rerun by Dask (w2r.hil.studies.runner, shared with the
ensembles and `search --simulate-top`).
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
import tempfile
import threading
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Optional

# Flat ground, a slippery floor, the paper's kind of obstacle (a low step)
# and another IMU noise draw: what a gait tuned in the twin must survive.
DEFAULT_SCENARIOS = ("flat", "friction=0.6", "step=3@0.5", "noise=2")
DEFAULT_DURATION_S = 8.0
DEFAULT_MIN_SPEED = 0.05   # m/s: slower is "no progress" (about half a body length per 10 s)
# The mode request goes out this long after power-up, when the parameters
# (about 11 bytes each at the spec's baud) are long read back: the trial is
# then the same run as the tuned spec's own firmware with `--mode roll@0.1`
# (the firmware takes it once homing has finished; analyze measures
# from there, host/analyze.py).
MODE_AT_S = 0.1



from .studies import outcome, runner as runner_mod


# one class for the tuner's and the runner's user errors (--scheduler ...)
TuneError = runner_mod.StudyError


# ------------------------------------------------------------ scenarios


@dataclass(frozen=True)
class Scenario:
    name: str
    friction: Optional[float] = None     # None: the twin's documented default
    slope_deg: float = 0.0
    step: Optional[tuple] = None         # (height mm, x m)
    imu_noise: float = 1.0               # multiple of the datasheet noise
    seed: int = 1                        # the IMU noise seed

    @property
    def flat(self) -> bool:
        return self.slope_deg == 0 and self.step is None and self.friction is None


def parse_scenario(text: str, where: str = "--scenario") -> Scenario:
    """'flat' or comma-separated friction=MU, slope=DEG, step=H@X, noise=SEED,
    noise-scale=X (e.g. 'friction=0.6,slope=2'): the grammar of the spec's
    scenarios: list and of --scenario (w2r.codegen.tunables.scenario_fields)."""
    from w2r.codegen.tunables import scenario_fields
    try:
        kw = scenario_fields(text)
    except ValueError as e:
        raise TuneError(f"{where} {text.strip()!r}: {e}") from None
    return Scenario(text.strip(), **kw)


def resolve_scenarios(given, model, default) -> tuple:
    """The scenario set and where it came from. The command line wins: any
    --scenario replaces the spec's scenarios: list as a whole (nothing is
    merged); without either, the verb's default set."""
    if given:
        scs, source = [parse_scenario(x) for x in given], "--scenario"
    elif model.scenarios:
        # validated with the spec (file:line:col errors there)
        scs = [parse_scenario(text, f"{model.path}:{pos[0]}:{pos[1]}: scenario") for text, pos in model.scenarios]
        source = f"the spec's scenarios: list, line {model.scenarios[0][1][0]}"
    else:
        scs, source = [parse_scenario(x) for x in default], "default"
    names = [sc.name for sc in scs]
    if len(set(names)) != len(names):
        raise TuneError("--scenario: the same scenario is given twice")
    return scs, source


def _world_kw(sc: Scenario) -> dict:
    kw: dict = {"slope_deg": sc.slope_deg}
    if sc.friction is not None:
        kw["friction"] = sc.friction
    if sc.step is not None:
        kw["step_mm"], kw["step_x_m"] = sc.step
    return kw


# ------------------------------------------------------------ the space


@dataclass(frozen=True)
class Dim:
    """One tunable searched: its range, grid and the spec's own value."""
    name: str
    lo: float
    hi: float
    default: float
    unit: str
    step: float

    def snap(self, v: float) -> float:
        """The grid value the trial runs with and tuned.yaml writes."""
        k = round((v - self.lo) / self.step)
        v = min(self.hi, max(self.lo, self.lo + k * self.step))
        return round(v, self.decimals)

    @property
    def decimals(self) -> int:
        return max(0, -int(math.floor(math.log10(self.step) + 1e-9)))

    def text(self, v: float) -> str:
        s = f"{v:.{self.decimals}f}"
        return "0" if float(s) == 0 else s


def grid_step(lo: float, hi: float) -> float:
    """About a hundred steps per range, on a power of ten (0.1 deg over tens of
    degrees, 0.001 over a gain range of 0.3): finer than the firmware resolves
    most of them, coarse enough to write back as a short number."""
    return 10.0 ** math.floor(math.log10((hi - lo) / 100.0))


def space(model, gait: str, selection=()) -> list:
    """The dimensions for a gait: its tunable constants (used by a guard of
    one of its states), its states' tunable leg targets, and the tunable
    fixed parameters (PID gains, ...), which act in every gait.
    selection: (name, lo, hi or None) narrowing the spec's own ranges."""
    states = {s.name for s in model.states if s.mode == gait}
    used = set()
    for s in model.states:
        if s.name in states:
            for t in s.transitions:
                used |= {name for name, _, _ in t.compiled.const_uses}
    dims = []
    for t in model.tunables:
        if t.kind == "const" and t.name not in used:
            continue
        if t.kind == "target" and t.name.split(".")[3] not in states:
            continue
        dims.append(Dim(t.name, t.lo, t.hi, t.default, t.unit, grid_step(t.lo, t.hi)))
    if selection:
        by = {d.name: d for d in dims}
        every = {t.name: t for t in model.tunables}
        out = []
        for name, lo, hi in selection:
            if name not in by:
                from w2r.codegen.schema import near
                why = (f"it is not used by gaits.{gait}" if name in every else
                       f"the spec declares no such tunable{near(name, list(every))}")
                raise TuneError(f"--tune {name}: {why}")
            d = by[name]
            if lo is not None:
                if not lo < hi:
                    raise TuneError(f"--tune {name}={lo:g}:{hi:g}: min must be below max")
                if lo < d.lo or hi > d.hi:
                    raise TuneError(f"--tune {name}={lo:g}:{hi:g} goes beyond the spec's range "
                                    f"[{d.lo:g}, {d.hi:g}] (tunables.{name})")
                if not lo <= d.default <= hi:
                    raise TuneError(f"--tune {name}={lo:g}:{hi:g} excludes the spec's value {d.default:g}")
                d = dataclasses.replace(d, lo=lo, hi=hi, step=grid_step(lo, hi))
            out.append(d)
        dims = out
    if not dims:
        raise TuneError(f"the spec declares no tunable that acts in gaits.{gait} (add a tunables: section)")
    return dims


# ------------------------------------------------------------ one trial


_LOCK = threading.Lock()   # the firmware is one set of globals per process
# The spec as a file and its model in this process (a Dask worker may be on
# another machine): one per process, shared with the ensembles.
from .studies.ensemble import _lib_here, _spec_here, spec_bundle  # noqa: E402


def run_scenario(spec_path, model, values: dict, sc: Scenario, gait: str, duration_s: float) -> dict:
    """One twin run of the firmware with values set over the link."""
    from . import session
    from .studies.outcome import run_figures
    args = SimpleNamespace(friction=sc.friction, slope_deg=sc.slope_deg, step=sc.step,
                           imu_noise=sc.imu_noise, seed=sc.seed)
    physics = session.twin_physics(model, args, True)
    emu = session.Emulator(None, model, spec_path, physics=physics, lib=_lib_here(spec_path, model))
    settings = session.param_ids(emu.layout, sorted(values.items()))
    result = session.replay(emu, [(MODE_AT_S, gait)], duration_s, params=settings)
    try:
        session.check_params(result, settings)
    except session.EmulationError as e:
        # The values go out at power-up, one at a time, as `w2r-hil run
        # --set` sends them: a value refused or never read back is the spec's
        # or the device's problem, not this trial's.
        raise TuneError(f"{e} ({len(settings)} tunables set at power-up)") from None
    f = run_figures(result, model)
    keys = ("speed_m_s", "distance_m", "cot", "cot_power", "revolutions", "walk_cycles", "recoveries",
            "start_kicks", "fault", "energy_j")
    return {"scenario": sc.name, **{k: f[k] for k in keys}}


def judge(run: dict, gait: str, min_speed: float) -> Optional[str]:
    """Why a scenario run failed, or None."""
    if run["fault"]:
        return f"fault {run['fault']}"
    if run["recoveries"] > 0:
        return f"{run['recoveries']} recoveries"
    if run["speed_m_s"] < min_speed:
        return f"no progress ({run['speed_m_s']:.3f} m/s)"
    if gait == "roll" and run["revolutions"] < 1:
        return f"no progress ({run['revolutions']:.2f} revolutions)"
    if run["cot"] is None:
        return "no distance"
    return None


def trial_task(spec, values, scenarios, gait, duration_s, objective, min_speed):
    """Run one trial (all its scenarios) where this is called: in this
    process or on a Dask worker. Pure in its arguments."""
    with _LOCK:
        path, model = _spec_here(spec)
        runs = [run_scenario(path, model, values, sc, gait, duration_s) for sc in scenarios]
    key = outcome.objective_key(objective)
    reasons = [f"{r['scenario']}: {why}" for r in runs
               for why in [judge(r, gait, min_speed) or (None if r[key] is not None else f"no {key}")] if why]
    per = [r[key] for r in runs]
    out = {"values": values, "runs": runs, "failed": "; ".join(reasons) or None}
    if not reasons:
        out["worst"] = max(per) if outcome.minimises(objective) else min(per)
        out["mean"] = sum(per) / len(per)
    return out


# ------------------------------------------------------------ the search


@dataclass
class Trial:
    number: int
    values: dict
    result: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.result.get("failed")

    def flat(self) -> dict:
        runs = self.result.get("runs") or []
        return next((r for r in runs if r["scenario"] == "flat"), runs[0] if runs else {})


class LocalRunner(runner_mod.LocalRunner):
    """Trials one after the other in this process (one worker)."""

    def __init__(self):
        super().__init__(trial_task)


class DaskRunner(runner_mod.DaskRunner):
    """Trials on a Dask cluster (w2r.hil.studies.runner.DaskRunner)."""

    def __init__(self, workers=None, address=None):
        super().__init__(trial_task, workers, address)


check_scheduler = runner_mod.check_scheduler


def search(spec_path, dims, scenarios, gait, objective, trials, seed, runner, duration_s=DEFAULT_DURATION_S,
           min_speed=DEFAULT_MIN_SPEED, on_trial=None):
    """Run the study; returns the list of Trial in order. Trial 0 is the
    spec's own values (the baseline the tuned gait is compared with)."""
    import optuna
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with open(spec_path, encoding="utf-8") as fh:
        spec_text = fh.read()
    from w2r.codegen import load_spec
    model = load_spec(spec_path)
    spec = spec_bundle(spec_path)
    import warnings
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    # multivariate: thresholds and targets act together (when a leg opens
    # matters with how far); the plain TPE models each alone.
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=min(20, max(5, trials // 10)),
                                         multivariate=True)
    study = optuna.create_study(direction="minimize" if outcome.minimises(objective) else "maximize", sampler=sampler)
    study.enqueue_trial({d.name: d.default for d in dims})
    done: list = []
    while len(done) < trials:
        n = min(runner.workers, trials - len(done))
        asked = [study.ask() for _ in range(n)]
        batch, calls, invalid = [], [], {}
        for t in asked:
            vals = {d.name: d.snap(t.suggest_float(d.name, d.lo, d.hi)) for d in dims}
            batch.append(Trial(t.number, vals))
            # values that make an invalid spec (an output_limit below its
            # integral_limit, ...) could not be written back: not run
            why = spec_error(spec_text, model, {d.name: d.text(vals[d.name]) for d in dims})
            if why:
                invalid[t.number] = {"values": vals, "runs": [], "failed": "invalid spec: " + why}
            else:
                calls.append((spec, vals, scenarios, gait, duration_s, objective, min_speed))
        ran = iter(runner.map(calls) if calls else [])
        results = [invalid[b.number] if b.number in invalid else next(ran) for b in batch]
        for t, b, r in zip(asked, batch, results):
            b.result = r
            study.tell(t, r["worst"] if b.ok else _penalty(r, objective))
            done.append(b)
            if on_trial:
                on_trial(b, done)
    return done


def _penalty(result, objective) -> float:
    """What a failed trial tells the sampler: worse than any success (TPE
    ranks trials, so only the order matters), and the more scenarios failed
    and the fewer revolutions or metres made, the worse; so the sampler
    learns where the gait fails instead of ignoring those trials."""
    runs = result["runs"]
    if runs and "success" in result:
        # --robust: one reason names the members' verdict as a whole, so
        # count the failed members; otherwise a trial with 1 of 16 members
        # rolling on and one with 15 told the sampler the same
        n_bad = round((1.0 - result["success"]) * len(runs))
    else:
        n_bad = len(result["failed"].split("; ")) if runs else 10
    progress = sum(max(0.0, min(r["distance_m"], 10.0)) for r in runs) / len(runs) if runs else 0.0
    if outcome.minimises(objective):
        return 1000.0 * (1 + n_bad) - 10.0 * progress
    return -(1.0 + n_bad) + 0.01 * progress


def best_of(done, objective):
    ok = [t for t in done if t.ok]
    if not ok:
        return None
    return (min if outcome.minimises(objective) else max)(ok, key=lambda t: t.result["worst"])


# ------------------------------------------------------------ tuned.yaml


def write_values(text: str, model, values: dict) -> tuple:
    """The spec text with each value replaced where the spec writes it
    (line:col of the tunable's value); comments and layout untouched.
    Returns (new text, [(name, old text, new text)])."""
    lines = text.split("\n")
    changes = []
    number = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
    edits = []
    for name, new in values.items():
        t = model.tunable(name)
        line, col = t.value_pos
        m = number.match(lines[line - 1], col - 1)
        if not m:
            raise TuneError(f"{model.path}:{line}:{col}: no number where {name} is written")
        edits.append((line, col, m.end(), name, m.group(0), new))
    for line, col, end, name, old, new in sorted(edits, key=lambda e: (e[0], -e[1])):
        src = lines[line - 1]
        lines[line - 1] = src[:col - 1] + new + src[end:]
        if float(old) != float(new):
            changes.append((name, old, new))
    changes.sort(key=lambda c: [t.name for t in model.tunables].index(c[0]))
    return "\n".join(lines), changes


# ------------------------------------------------------------ command line


def add_arguments(t):
    """The `w2r-design tune` arguments (on an argparse subparser)."""
    t.add_argument("spec", help="gait.yaml with a tunables: section")
    t.add_argument("--gait", default="roll", choices=("roll", "walk"), help="gait to tune (default roll)")
    t.add_argument("--objective", default="cot", choices=tuple(outcome.OBJECTIVES),
                   help="cot: lowest worst-case eq. (4)-(5) cost of transport; cot_power: lowest worst-case "
                        "cost of transport from the twin's modelled electrical power; speed: highest worst-case "
                        "speed (default %(default)s)")
    t.add_argument("--trials", type=int, default=200, help="number of trials (default %(default)s; trial 0 is the spec)")
    t.add_argument("--seed", type=int, default=1, help="sampler seed (unitless; default %(default)s)")
    t.add_argument("-o", "--output", required=True, metavar="TUNED.yaml", help="the tuned spec to write")
    g = t.add_mutually_exclusive_group()
    g.add_argument("--workers", type=int, default=None,
                   help="number of parallel trials on local cores (default: all cores; 1 runs in this process)")
    g.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run the trials on this Dask scheduler's workers (default: local cores)")
    t.add_argument("--scenario", action="append", default=None, metavar="SCENARIO",
                   help="flat | friction=MU,slope=DEG,step=H_MM@X_M,noise=SEED,noise-scale=X (repeatable; "
                        "replaces the spec's scenarios: list; default: that list, else " + " ".join(DEFAULT_SCENARIOS) + ")")
    t.add_argument("--robust", type=int, default=None, metavar="N",
                   help="score each trial on an ensemble of N members (the spec's estimated parameters drawn "
                        "from their intervals, noise seeds, start pitches; w2r-hil run --ensemble) instead of "
                        "the scenarios (a count; default: the scenarios)")
    t.add_argument("--quantile", type=float, default=1.0, metavar="Q",
                   help="--robust: the trial's score is this quantile of its members' objective, a failed "
                        "member counting as the worst (unitless, 0.5..1; default 1: the worst case)")
    t.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, metavar="S",
                   help="twin time per scenario, in s (default %(default)g s)")
    t.add_argument("--min-speed", type=float, default=DEFAULT_MIN_SPEED, metavar="M/S",
                   help="in m/s: slower is no progress and the scenario fails (default %(default)g m/s)")
    t.add_argument("--tune", action="append", default=[], metavar="NAME[=LO:HI]",
                   help="search only these tunables, optionally in a narrower range LO:HI in the tunable's "
                        "unit (repeatable; default: all of the gait's)")
    t.add_argument("--plot", metavar="PNG", help="objective per trial and speed vs CoT (default: beside -o, .png)")
    t.add_argument("--top", type=int, default=8,
                   help="number of rows in the table of best trials (default %(default)s)")
    t.add_argument("--wide", action="store_true",
                   help="one table of the best trials with every tunable as a column, printed at its own width "
                        "(for a file or a wide pager; default: the scores, then the tunables with a column "
                        "per trial, as many as the terminal holds)")


def _selection(items):
    out = []
    for text in items:
        m = re.match(r"^([A-Za-z_][\w.]*)(?:=([-+0-9.eE]+):([-+0-9.eE]+))?$", text)
        if not m:
            raise TuneError(f"--tune {text!r}: use NAME or NAME=LO:HI")
        try:
            lo = float(m.group(2)) if m.group(2) else None
            hi = float(m.group(3)) if m.group(3) else None
        except ValueError:
            raise TuneError(f"--tune {text!r}: LO and HI must be numbers") from None
        out.append((m.group(1), lo, hi))
    return out


def _load(path, verb="w2r-design tune"):
    from w2r.codegen import check_spec
    if not os.path.isfile(path):
        raise TuneError(f"{path}: no such spec file")
    model, diag = check_spec(path)
    if model is not None and len(model.sources) > 1:
        # tuned.yaml is the input with the values rewritten in place, and
        # the values tuned may be written in the base: one file must hold all
        raise TuneError(f"{path} extends {model.sources[1]}: {verb} rewrites a spec's values where they "
                        "are written, so it needs a whole spec (one without extends:); give it the base spec")
    if model is None:
        d = sorted(diag.errors, key=lambda e: e.pos)[0]
        more = len(diag.errors) - 1
        raise TuneError(f"{diag.where(d)}: {d.message}" +
                        (f" (and {more} more; run w2r-codegen {path})" if more else ""))
    return model


def _check_output(path, what):
    """The output-path rule (codegen/outpath.py), before any trial runs."""
    from w2r.codegen.outpath import OutputError, check
    try:
        check(path)
    except OutputError as exc:
        raise TuneError(f"{what} {path}: {exc.strerror}") from None
    folder = os.path.dirname(os.path.abspath(path))
    if not os.access(folder, os.W_OK):
        raise TuneError(f"{what} {path}: the folder {folder} is not writable")


def run_cli(args, out=None) -> int:
    import sys
    import time

    from rich.console import Console
    out = out or sys.stdout
    console = Console(file=out, highlight=False, width=None if out.isatty() else 200, soft_wrap=not out.isatty())
    model = _load(args.spec)
    if args.trials < 1:
        raise TuneError(f"--trials {args.trials}: run at least one trial")
    if args.duration <= 0 or not math.isfinite(args.duration):
        raise TuneError(f"--duration {args.duration:g}: give a positive number of seconds")
    if args.workers is not None and args.workers < 1:
        raise TuneError(f"--workers {args.workers}: at least one worker")
    dims = space(model, args.gait, _selection(args.tune))
    if args.robust is not None:
        from .studies import ensemble
        if args.scenario:
            raise TuneError("--robust N scores the trials on an ensemble, --scenario on scenarios: give one")
        if not 0.5 <= args.quantile <= 1.0 or not math.isfinite(args.quantile):
            raise TuneError(f"--quantile {args.quantile:g}: give a quantile in [0.5, 1] (1: the worst case)")
        members = ensemble.draw(model, args.robust, args.seed)
        scenarios = {"members": members, "quantile": args.quantile, "timestep_s": 0.001}
        source = f"an ensemble of {args.robust} members (seed {args.seed}, quantile {args.quantile:g})"
        names = [f"member {m['i']}" for m in members]
    else:
        scenarios, source = resolve_scenarios(args.scenario, model, DEFAULT_SCENARIOS)
        names = [sc.name for sc in scenarios]
    plot = args.plot or os.path.splitext(args.output)[0] + ".png"
    _check_output(args.output, "-o")
    _check_output(plot, "--plot")
    with open(args.spec, encoding="utf-8") as fh:
        spec_text = fh.read()

    if args.scheduler:
        check_scheduler(args.scheduler)   # before the build: an unreachable address is said at once
    # One native build serves every trial: make it now, not in N workers at once.
    from . import build as hilbuild
    hilbuild.build("normal", spec=args.spec)
    workers = args.workers or (None if args.scheduler else (os.cpu_count() or 1))
    if args.robust is not None:
        from .studies.ensemble import robust_trial_task
        runner = runner_mod.make(robust_trial_task, workers, args.scheduler)
    else:
        runner = LocalRunner() if (workers == 1 and not args.scheduler) else DaskRunner(workers, args.scheduler)
    sense = "lower" if outcome.minimises(args.objective) else "higher"
    if args.robust is not None:
        over = f"quantile {args.quantile:g} over {source}"
    else:
        over = f"worst case over {len(scenarios)} scenarios from {source}: {', '.join(names)}"
    console.print(f"tune {args.spec}: gaits.{args.gait}, objective {args.objective} ({sense} is better, "
                  f"{over}), {args.trials} trials, seed {args.seed}, "
                  f"{runner.workers} worker(s){' at ' + args.scheduler if args.scheduler else ''}")
    console.print("tunables: " + ", ".join(f"{d.name} [{d.lo:g}, {d.hi:g}]" for d in dims))
    t0 = time.monotonic()
    try:
        done = _run_with_progress(console, args, dims, scenarios, runner)
    finally:
        runner.close()
    wall = time.monotonic() - t0
    return _report(console, args, model, spec_text, dims, scenarios, done, plot, wall)


def _fmt(v):
    return "-" if v is None else f"{v:.3f}"


def _run_with_progress(console, args, dims, scenarios, runner):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
    state = {"best": None}
    better = (lambda a, b: a < b) if outcome.minimises(args.objective) else (lambda a, b: a > b)
    progress = Progress(TextColumn("trials"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                        TextColumn("{task.description}"), console=console, transient=False,
                        disable=not console.is_terminal)
    with progress:
        task = progress.add_task("best -", total=args.trials)

        def on_trial(t, done):
            r = t.result
            if t.ok and (state["best"] is None or better(r["worst"], state["best"][1])):
                state["best"] = (t.number, r["worst"])
            best = "best -" if state["best"] is None else f"best {state['best'][1]:.3f} (trial {state['best'][0]})"
            progress.update(task, advance=1, description=best)
            if not console.is_terminal:
                what = f"failed: {r['failed']}" if not t.ok else f"worst {r['worst']:.3f}, mean {r['mean']:.3f}"
                console.print(f"trial {t.number} ({len(done)}/{args.trials}): {what}; {best}")

        return search(args.spec, dims, scenarios, args.gait, args.objective, args.trials, args.seed, runner,
                      args.duration, args.min_speed, on_trial)


def _short(name: str) -> str:
    """A tunable's column name: gaits.roll.states.S1.targets.front -> roll.S1.front."""
    return name.replace("gaits.", "").replace(".states.", ".").replace(".targets.", ".")


_SCORES = ("trial", "worst", "mean", "flat m/s", "flat CoT", "revs")


def _score_cells(t):
    f = t.flat()
    return [str(t.number), _fmt(t.result["worst"]), _fmt(t.result["mean"]), _fmt(f.get("speed_m_s")),
            _fmt(f.get("cot")), f"{f.get('revolutions', 0):.1f}"]


def _natural_width(console, table) -> int:
    from rich.measure import Measurement
    return Measurement.get(console, console.options.update(width=10_000), table).maximum


def _print_tables(console, args, dims, base, rank):
    """The best trials, whole at any width. A row of 6 scores and 20-odd
    tunables is 29 columns: no 80- or 100-column terminal holds that, and
    rich would cut every cell to "...". So by default the scores are one
    table and the tunables a second one turned on its side (a row per
    tunable, a column per trial, as many trials as the width holds);
    --wide prints the one table of every column at its own width, for a
    file or a wide pager."""
    from rich.table import Table
    over = (f"quantile {args.quantile:g} over the members" if getattr(args, "robust", None) is not None
            else "worst case over the scenarios")
    title = f"best trials ({args.objective}, {over})"
    if getattr(args, "wide", False):
        table = Table(title=title)
        for col in _SCORES:
            table.add_column(col, justify="right", no_wrap=True)
        for d in dims:
            table.add_column(_short(d.name), justify="right", no_wrap=True)
        for t in rank:
            table.add_row(*_score_cells(t), *[d.text(t.values[d.name]) for d in dims])
        from rich.console import Console
        wide = Console(file=console.file, highlight=False, width=_natural_width(console, table),
                       force_terminal=console.is_terminal, color_system=console.color_system and "auto")
        wide.print(table)
        return
    table = Table(title=title)
    for col in _SCORES:
        table.add_column(col, justify="right", no_wrap=True)
    for t in rank:
        table.add_row(*_score_cells(t))
    console.print(table)
    if not dims:
        return

    def side(k):
        tab = Table(title=f"their tunables (spec = trial 0{'; the rest: --wide' if k < len(cols) else ''})")
        tab.add_column("tunable", no_wrap=True)
        tab.add_column("unit", no_wrap=True)
        tab.add_column("spec", justify="right", no_wrap=True)
        for t in cols[:k]:
            tab.add_column(f"#{t.number}", justify="right", no_wrap=True)
        for d in dims:
            tab.add_row(_short(d.name), d.unit, d.text(base.values[d.name]),
                        *[d.text(t.values[d.name]) for t in cols[:k]])
        return tab

    cols = [t for t in rank if t.number != 0]     # trial 0 is the spec column
    k = len(cols)
    while k > 1 and _natural_width(console, side(k)) > console.width:
        k -= 1
    console.print(side(k))


def _failure_kind(reason: str) -> str:
    """One failure reason without its figures: 'flat: no progress (0.002 m/s)' -> 'flat: no progress'."""
    kind = re.sub(r"\s*\([^)]*\)", "", reason).strip()
    kind = re.sub(r"^(.*?: )?\d+ recoveries$", lambda m: (m.group(1) or "") + "recoveries", kind)
    return re.sub(r"^(invalid spec):.*", r"\1", kind)


def failure_summary(done) -> list:
    """Why trials failed, one line per kind of failure, most frequent first:
    on a terminal the per-trial lines are replaced by the progress bar, so
    this is where the reasons are read."""
    kinds = {}
    for t in done:
        if t.ok:
            continue
        for reason in dict.fromkeys(_failure_kind(r) for r in t.result["failed"].split("; ")):
            kinds.setdefault(reason, []).append(t.number)
    lines = []
    for kind, trials in sorted(kinds.items(), key=lambda kv: (-len(kv[1]), kv[0])):
        shown = ", ".join(map(str, trials[:6])) + (f" and {len(trials) - 6} more" if len(trials) > 6 else "")
        lines.append(f"  {kind}: {len(trials)} trial{'s' if len(trials) != 1 else ''} ({shown})")
    return lines


def _report(console, args, model, spec_text, dims, scenarios, done, plot, wall):
    base, best = done[0], best_of(done, args.objective)
    ok = [t for t in done if t.ok]
    console.print(f"{len(done)} trials in {wall:.1f} s wall ({wall / len(done):.2f} s per trial), "
                  f"{len(ok)} succeeded, {len(done) - len(ok)} failed" + (":" if len(ok) < len(done) else ""))
    for line in failure_summary(done):
        console.print(line)
    key = "worst"
    rank = sorted(ok, key=lambda t: t.result[key], reverse=not outcome.minimises(args.objective))[:max(1, args.top)]
    if rank:
        _print_tables(console, args, dims, base, rank)
    bf = base.flat()
    console.print("spec's values (trial 0): " + (f"worst {base.result['worst']:.3f}, mean {base.result['mean']:.3f}"
                                                 if base.ok else f"failed: {base.result['failed']}") +
                  f"; flat: {_fmt(bf.get('speed_m_s'))} m/s, CoT {_fmt(bf.get('cot'))}, "
                  f"{bf.get('recoveries', 0)} recoveries")
    if best is None:
        raise TuneError(f"no trial succeeded in every scenario ({len(done)} trials); nothing written: "
                        "widen the tunables' ranges, add trials or relax --min-speed")
    values = {d.name: d.text(best.values[d.name]) for d in dims}
    text, changes = write_values(spec_text, model, values)
    _verify(text, args.spec, model, best, dims)
    from w2r.codegen.cli_common import write_atomic
    _save_plot(plot, done, args.objective, base, best)
    write_atomic(args.output, text)
    f = best.flat()
    console.print(f"best: trial {best.number}: worst {best.result['worst']:.3f}, mean {best.result['mean']:.3f}; "
                  f"flat: {f['speed_m_s']:.3f} m/s, CoT {_fmt(f['cot'])} (eq. 4-5), {f['revolutions']:.1f} revolutions, "
                  f"{f['recoveries']} recoveries, fault {f['fault'] or 'none'}")
    if "success" in best.result:
        # --robust: the ensemble's verdict, not one line per member
        def band(t, k):
            vals = [r[k] for r in t.result.get("runs") or [] if r.get("ok") and r.get(k) is not None]
            if not vals:
                return "-"
            from .studies.ensemble import percentile
            return f"{percentile(vals, 50):.3f} ({percentile(vals, 5):.3f}-{percentile(vals, 95):.3f})"
        for label, t in (("spec", base), ("tuned", best)):
            console.print(f"  {label}: {t.result['success'] * 100:.0f} % of the members succeed; over them "
                          f"speed {band(t, 'speed_m_s')} m/s, CoT eq. (4) {band(t, 'cot')}, "
                          f"CoT from power {band(t, 'cot_power')}")
    else:
        for r in best.result["runs"]:
            console.print(f"  {r['scenario']:<16} {r['speed_m_s']:.3f} m/s  CoT {_fmt(r['cot'])}  "
                          f"{r['revolutions']:.1f} rev  {r['recoveries']} recoveries  fault {r['fault'] or 'none'}")
    key = outcome.objective_key(args.objective)
    per = [r[key] for r in base.result.get("runs") or [] if r[key] is not None]
    if "success" in best.result:
        # --robust: the spec's own score is the same quantile over the same
        # members (its worst member's figure is not: that compared a failed
        # member's CoT of 72 with a quantile's 6.7 and called it a 91 % gain)
        what = f"score (quantile {args.quantile:g} over the members): spec "
        if base.ok:
            gain = (best.result["worst"] - base.result["worst"]) / abs(base.result["worst"]) * 100
            console.print(f"{what}{base.result['worst']:.3f} -> tuned {best.result['worst']:.3f} ({gain:+.1f} %)")
        else:
            console.print(f"{what}none ({base.result['failed']}) -> tuned {best.result['worst']:.3f}")
    elif per:
        # the spec's own worst case, even where it failed a scenario
        bw = max(per) if outcome.minimises(args.objective) else min(per)
        gain = (best.result["worst"] - bw) / abs(bw) * 100
        console.print(f"worst case over the scenarios: spec {bw:.3f} -> tuned {best.result['worst']:.3f} ({gain:+.1f} %)"
                      + ("" if base.ok else " (the spec's values fail: " + base.result["failed"] + ")"))
    console.print(f"{args.output}: {len(changes)} value(s) changed" + (":" if changes else ""))
    for name, old, new in changes:
        t = model.tunable(name)
        console.print(f"  {name}: {old} -> {new} {t.unit}  (line {t.value_pos[0]})")
    console.print(f"plot: {plot}")
    return 0


def spec_error(spec_text, model, values: dict) -> Optional[str]:
    """The first validation error of the spec with these values written in, or None."""
    from w2r.codegen import check_spec
    text, _ = write_values(spec_text, model, values)
    with tempfile.TemporaryDirectory(prefix="w2r-tune-check-") as d:
        path = os.path.join(d, "gait.yaml")
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        tuned, diag = check_spec(path)
    if tuned is not None:
        return None
    e = sorted(diag.errors, key=lambda e: e.pos)[0]
    return f"line {e.pos[0]}: {e.message}"


def _verify(text, spec_path, model, best, dims):
    """tuned.yaml must validate and hold exactly the values the trial ran."""
    from w2r.codegen import check_spec_text
    tuned, diag = check_spec_text(text, spec_path, prefix=".w2r-tuned-")
    if tuned is None:
        raise RuntimeError("the tuned spec does not validate: " + diag.render())
    for d in dims:
        got = tuned.tunable(d.name).default
        if abs(got - best.values[d.name]) > 1e-9:
            raise RuntimeError(f"tuned spec holds {d.name} = {got}, the trial ran {best.values[d.name]}")


def _plain_log_formatter():
    """A log axis's labels as plain numbers: the CoTs of one study span less
    than a decade, where matplotlib labels the minor ticks "4x10^0"; this
    labels the same ticks "4"."""
    from matplotlib.ticker import LogFormatterSciNotation

    class PlainLog(LogFormatterSciNotation):
        def __call__(self, x, pos=None):
            return f"{x:g}" if super().__call__(x, pos) else ""
    return PlainLog


def _save_plot(path, done, objective, base, best):
    import matplotlib.pyplot as plt
    from w2r.codegen.outpath import write_with
    fig = tune_figure(done, objective, base, best)
    try:
        # the output-path rule (codegen/outpath.py): the umask's mode, a
        # device or folder there refused, a symlink followed
        write_with(path, lambda tmp: fig.savefig(tmp, dpi=110))
    finally:
        plt.close(fig)


def tune_figure(done, objective, base, best):
    """The tune plot: objective per trial, and speed against CoT (log)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    ok = [t for t in done if t.ok]
    bad = [t for t in done if not t.ok]
    label = {"cot": "worst-case CoT (eq. 4-5)", "cot_power": "worst-case CoT from power",
             "speed": "worst-case speed, m/s"}[objective]
    a.plot([t.number for t in ok], [t.result["worst"] for t in ok], "o", ms=3, label="trial")
    run_best, xs, ys = None, [], []
    for t in done:
        if t.ok and (run_best is None or (t.result["worst"] < run_best if outcome.minimises(objective) else t.result["worst"] > run_best)):
            run_best = t.result["worst"]
        if run_best is not None:
            xs.append(t.number)
            ys.append(run_best)
    a.step(xs, ys, where="post", color="k", lw=1, label="best so far")
    if bad:
        lo, hi = (min(t.result["worst"] for t in ok), max(t.result["worst"] for t in ok)) if ok else (0, 1)
        a.plot([t.number for t in bad], [hi + 0.05 * (hi - lo + 1e-9)] * len(bad), "x", color="tab:red", ms=3,
               label=f"failed ({len(bad)})")
    a.set_xlabel("trial")
    a.set_ylabel(label)
    a.legend(fontsize=8)
    a.set_title("objective per trial")
    ck = "cot_power" if objective == "cot_power" else "cot"
    sp = [t.flat().get("speed_m_s") for t in ok]
    ct = [t.flat().get(ck) for t in ok]
    b.plot(sp, ct, "o", ms=3, label="successful trials (flat)")
    for t, mark, name in ((base, "s", "spec (trial 0)" + ("" if base.ok else ", failed")),
                          (best, "*", f"best (trial {best.number})")):
        f = t.flat()
        if f.get(ck) is not None:
            b.plot([f["speed_m_s"]], [f[ck]], mark, ms=10, label=name)
    b.set_xlabel("speed on flat ground, m/s")
    b.set_ylabel("CoT from power on flat ground" if ck == "cot_power" else "CoT on flat ground (eq. 4-5)")
    b.set_yscale("log")
    plain = _plain_log_formatter()
    b.yaxis.set_major_formatter(plain())
    b.yaxis.set_minor_formatter(plain(labelOnlyBase=False))
    b.legend(fontsize=8)
    b.set_title("speed against cost of transport")
    fig.tight_layout()
    return fig

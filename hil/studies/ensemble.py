"""Ensembles of twin runs over the spec's uncertain parameters.

    w2r-hil run --physics --mode roll --ensemble 32 --workers 2 --seed 1 --csv members.csv --figure bands.png

Each member draws every parameter the spec marks `estimate` (its
`parameters:` section, w2r.codegen.parameters) uniformly from its interval,
plus its own IMU noise seed and a start pitch; with a step (--step-mm H@X)
the step's position is drawn from [X, X + STEP_SPREAD_M], about one
revolution's travel, so the edge meets every phase of the roll. The members
run on the shared runner (w2r.hil.studies.runner: this process, local
cores or a Dask scheduler) in the order they were drawn; member i's draw
depends only on the seed and i, so the same seed gives the same report for
any worker count, and a larger N only adds members.

`--sensitivity` runs the nominal spec and, for each estimate, the spec with
that one value at either end of its interval (the rest nominal, the same
noise seed): which figures hang on which unsourced constant.

The figures are those of `w2r-hil run --physics`'s summary (w2r-host
analyze's, measured from the first row in the gait's mode), and a member
succeeds when it rolls on with no recovery after its first roll (or walks
forward), with no fault; the report gives each figure's median, 5-95 %
band and range over the members.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import os
import random
import threading

from . import outcome
from .runner import StudyError

# Parameters of the replay HIL's leg plant only: the twin's legs are MuJoCo
# bodies, so drawing them would change nothing.
REPLAY_ONLY = ("plant.leg_inertia_kgm2", "plant.stop_stiffness_nm_per_rad", "plant.stop_damping_nms")
START_PITCH_DEG = 2.0      # start pitch drawn from +-this (the robot stands, then settles on its feet)
STEP_SPREAD_M = 0.30       # a step's position drawn from [X, X + this]: one revolution is ~0.29 m
CROSSED_PAST_M = 0.10      # a member crossed a step when its body ends this far past the edge
MIN_SPEED_M_S = 0.05       # rolling slower than this is "no progress" (the tuner's --min-speed)
MAX_MEMBERS = 1000
MODE_AT_S = 0.1            # as the tuner sends it: taken once homing has finished
BAND = (5.0, 95.0)

FIGURES = (  # key in a member's result, label, unit, decimals
    ("speed_m_s", "speed", "m/s", 3),
    ("s_per_cycle", "time per revolution / walk cycle", "s", 2),
    ("cot", "CoT, eq. (4)-(5)", "", 2),
    ("cot_power", "CoT from modelled power", "", 2),
    ("recoveries", "recoveries after the first roll", "", 0),
)


def drawn_keys(model) -> list:
    """The spec keys an ensemble draws: every estimate the twin reads."""
    return [k for k, e in model.parameters if "estimate" in e and k not in REPLAY_ONLY]


def _rng(seed, i, what):
    return random.Random(hashlib.sha256(f"w2r-ensemble:{seed}:{i}:{what}".encode()).digest())


def draw(model, n, seed, step=None, nominal=False):
    """n members: [{"i", "values", "noise_seed", "init_pitch_deg", "step"}].
    nominal: the spec's values for every parameter (only the noise seed,
    the start pitch and the step's position are drawn)."""
    if not 1 <= n <= MAX_MEMBERS:
        raise StudyError(f"--ensemble {n}: give 1 to {MAX_MEMBERS} members")
    keys = drawn_keys(model)
    if not keys:
        raise StudyError(f"{model.path}: its parameters: section marks no value as an estimate, "
                         "so an ensemble has nothing to draw (w2r-hil params lists them)")
    iv = dict(model.parameters)
    out = []
    for i in range(n):
        r = _rng(seed, i, "draw")
        values = {k: r.uniform(*iv[k]["estimate"]) for k in keys}
        if nominal:
            values = {}
        member = {"i": i, "values": values, "noise_seed": r.getrandbits(63) or 1,
                  "init_pitch_deg": r.uniform(-START_PITCH_DEG, START_PITCH_DEG), "step": None}
        if step is not None:
            h, x = step
            member["step"] = (h, x + r.uniform(0.0, STEP_SPREAD_M))
        out.append(member)
    return out


def sensitivity_members(model, seed, step=None):
    """The nominal member, then each estimate at its low and high end."""
    out = [{"i": 0, "label": "nominal", "values": {}, "noise_seed": seed, "init_pitch_deg": 0.0, "step": step}]
    for k, e in model.parameters:
        if "estimate" not in e or k in REPLAY_ONLY:
            continue
        for end, v in zip(("low", "high"), e["estimate"]):
            out.append({"i": len(out), "label": f"{k} {end}", "key": k, "values": {k: v}, "noise_seed": seed,
                        "init_pitch_deg": 0.0, "step": step})
    return out


# ------------------------------------------------------------ one member


def with_values(model, values: dict):
    """The validated model with physical values replaced (spec keys as in
    w2r.codegen.parameters.PHYSICAL); nothing else changes, so the firmware
    and its build stay the spec's own."""
    robot, plant, twin = dict(model.robot), dict(model.plant), dict(model.twin)
    geometry, imu = model.geometry, model.imu
    masses = dict(robot.get("masses_kg") or {})
    geo = {}
    imu_pos = dict(zip(("y", "z"), imu.position_mm))
    for key, v in values.items():
        head, _, rest = key.partition(".")
        if head == "robot" and rest.startswith("masses_kg."):
            masses[rest.split(".", 1)[1]] = v
        elif head == "robot":
            robot[rest] = v
        elif head == "plant":
            plant[rest] = v
        elif head == "twin":
            twin[rest] = v
        elif key in ("geometry.com_mm.y", "geometry.com_mm.z", "geometry.joint_mm.y", "geometry.joint_mm.z"):
            geo[{"com_mm.y": "y_G", "com_mm.z": "z_G", "joint_mm.y": "y_L", "joint_mm.z": "z_L"}[rest]] = v
        elif key in ("imu.position_mm.y", "imu.position_mm.z"):
            imu_pos[key[-1]] = v
        else:
            raise StudyError(f"parameters.{key}: an ensemble cannot vary it (not a number the twin reads)")
    if masses:
        robot["masses_kg"] = masses
    if geo:
        geometry = dataclasses.replace(geometry, **geo)
    if (imu_pos["y"], imu_pos["z"]) != tuple(imu.position_mm):
        imu = dataclasses.replace(imu, position_mm=(imu_pos["y"], imu_pos["z"]))
    return dataclasses.replace(model, robot=robot, plant=plant, twin=twin, geometry=geometry, imu=imu)


_SPECS: dict = {}
_LOCK = threading.Lock()


def spec_bundle(path, text=None) -> tuple:
    """What a worker needs to load the spec, maybe on another machine: the
    spec and every base its `extends:` chain names, as ((path relative to
    their common folder, text), ...), the spec first. text: the spec's own
    text instead of its file's (a design candidate, a hidden robot), its
    bases still the file's."""
    from w2r.codegen import spec_files
    files = [(os.path.abspath(p), data.decode("utf-8")) for p, data in spec_files(str(path))]
    if text is not None:
        files[:1] = [(os.path.abspath(str(path)), text)]
    top = os.path.commonpath([os.path.dirname(p) for p, _ in files])
    return tuple((os.path.relpath(p, top), text) for p, text in files)


def _spec_here(spec):
    """The spec (a spec_bundle) as files and its model in this process.
    The files go to the build cache under their content's hash, laid out
    as they were so that `extends:` resolves: a tune or an ensemble in a
    loop reuses one folder instead of leaving one behind per process."""
    key = hashlib.sha256(repr(spec).encode()).hexdigest()
    if key not in _SPECS:
        from w2r.codegen import load_spec
        from w2r.hil.build import shared_cache
        d = shared_cache() / "specs" / key[:20]
        for rel, text in spec:
            path = d / rel
            if not path.is_file() or path.read_text(encoding="utf-8") != text:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
                tmp.write_text(text, encoding="utf-8")
                os.replace(tmp, path)    # workers writing the same bytes at once
        path = str(d / spec[0][0])
        _SPECS[key] = (path, load_spec(path))
    return _SPECS[key]


_LIBS: dict = {}


def _lib_here(path, model):
    """The native build of a spec file _spec_here wrote, found once per
    process: that file never changes, so every run of a study is the same
    build, and build()'s hit path (it hashes every source and header) was
    ~9 ms of each twin run, a sixth of a fit's trial."""
    if path not in _LIBS:
        from w2r.hil import build as hilbuild
        _LIBS[path] = str(hilbuild.build("normal", spec=path, model=model))
    return _LIBS[path]


def measure(result, model, gait):
    """A twin run's figures (w2r-host analyze on its log) and outcome."""
    from .outcome import run_figures
    f = run_figures(result, model)
    keys = ("speed_m_s", "distance_m", "revolutions", "walk_cycles")
    return {**{k: f[k] for k in keys},
            "s_per_cycle": f["s_per_walk_cycle"] if gait == "walk" else f["s_per_revolution"],
            "cot": f["cot"], "cot_power": f["cot_power"], "recoveries": f["recoveries"], "fault": f["fault"],
            "final_x_m": f["final_x_m"]}


def succeeded(run, gait) -> bool:
    if run["fault"]:
        return False
    if gait == "walk":
        return run["speed_m_s"] > 0 and (run["walk_cycles"] or 0) >= 1
    return run["recoveries"] == 0 and run["speed_m_s"] >= MIN_SPEED_M_S and run["revolutions"] >= 1


def run_twin(spec, member, schedule, duration_s, timestep_s, world, tunables=None):
    """One twin run of the spec with member's values, noise seed, start
    pitch and step (the firmware's native build in the loop); returns
    (session result: columns and CSV lines, the model it ran). Shared by the
    ensembles, the robust tune and `w2r-design fit`. Call under _LOCK."""
    from w2r.hil import loopcost, session
    from w2r.hil.device import Physics
    from w2r.hil.twin.mjcf import World, build_mjcf, twin_figures
    path, model = _spec_here(spec)
    lib = _lib_here(path, model)
    m = with_values(model, member["values"])
    fig = twin_figures(m)
    kw = dict(world)
    cost_mode = kw.pop("loop_cost", "mean")
    kw.setdefault("friction", fig["floor_friction"])
    if member.get("step") is not None:
        kw["step_mm"], kw["step_x_m"] = member["step"]
    try:
        xml, meta = build_mjcf(m, World(timestep_s=timestep_s, **kw))
    except ValueError as e:
        raise StudyError(f"member {member['i']}: {e}") from None
    physics = Physics(xml, meta, noise_scale=member.get("noise_scale", 1.0), seed=member["noise_seed"],
                      init_pitch_deg=member["init_pitch_deg"], history=True,
                      imu_tilt_deg=fig["imu_tilt_deg"], figures=fig, loop_cost=loopcost.table(cost_mode))
    emu = session.Emulator(None, m, path, physics=physics, lib=lib)
    settings = session.param_ids(emu.layout, sorted((tunables or {}).items()))
    result = session.replay(emu, schedule, duration_s, params=settings)
    if settings:
        try:
            session.check_params(result, settings)
        except session.EmulationError as e:
            raise StudyError(f"{e} ({len(settings)} tunables set at power-up)") from None
    return result, m


def member_task(spec, member, schedule, gait, duration_s, timestep_s, world, tunables=None):
    """Run one member where this is called (this process or a Dask
    worker); pure in its arguments. tunables: {name: value} set over the
    link at power-up, as `w2r-design tune` sets a trial's values."""
    with _LOCK:
        result, m = run_twin(spec, member, schedule, duration_s, timestep_s, world, tunables)
        run = measure(result, m, gait)
    run["ok"] = succeeded(run, gait)
    if member.get("step") is not None:
        run["crossed"] = run["final_x_m"] is not None and run["final_x_m"] > member["step"][1] + CROSSED_PAST_M
    return run


def batch_task(spec, members, schedule, gait, duration_s, timestep_s, world):
    """member_task over several members in one call: a Dask task costs the
    client and the scheduler some milliseconds of CPU each, as much as a
    short member's run, so the members go out in a few batches per worker."""
    return [member_task(spec, m, schedule, gait, duration_s, timestep_s, world) for m in members]


BATCHES_PER_WORKER = 4     # enough to even out members of different lengths


def robust_trial_task(spec, values, plan, gait, duration_s, objective, min_speed):
    """One `w2r-design tune --robust N` trial: the trial's tunables on every
    member of a fixed ensemble (plan: {"members", "quantile", "timestep_s"}).
    Its score is the quantile of the objective over the members, a failed
    member counting as the worst value (quantile 1: the worst case, so one
    failure fails the trial); the shape is trial_task's (w2r.hil.tune)."""
    runs = []
    for m in plan["members"]:
        r = member_task(spec, m, [(MODE_AT_S, gait)], gait, duration_s, plan["timestep_s"], {},
                        tunables=values)
        r["scenario"] = f"member {m['i']}"
        r["ok"] = r["ok"] and r["speed_m_s"] >= min_speed
        runs.append(r)
    key = outcome.objective_key(objective)
    bad = math.inf if outcome.minimises(objective) else -math.inf
    per = [r[key] if r["ok"] and r[key] is not None else bad for r in runs]
    q = plan["quantile"]
    score = percentile(per, 100.0 * q if outcome.minimises(objective) else 100.0 * (1.0 - q))
    ok = sum(1 for r in runs if r["ok"])
    out = {"values": values, "runs": runs, "failed": None, "success": ok / len(runs)}
    if not math.isfinite(score):
        out["failed"] = f"{len(runs) - ok} of {len(runs)} members failed (quantile {q:g})"
    else:
        good = [v for v in per if math.isfinite(v)]
        out["worst"] = score
        out["mean"] = sum(good) / len(good)
    return out


# ------------------------------------------------------------ statistics


def percentile(values, q):
    """Linear-interpolated percentile (numpy's default method) of a
    non-empty list, without numpy."""
    v = sorted(values)
    k = (len(v) - 1) * q / 100.0
    lo = math.floor(k)
    hi = min(lo + 1, len(v) - 1)
    if k == lo or v[hi] == v[lo]:
        return v[lo]          # also keeps an infinite end exact
    return v[lo] + (v[hi] - v[lo]) * (k - lo)


def bands(runs):
    """{figure key: (median, p5, p95, min, max, n)} over the members that
    have the figure (CoT needs distance, a revolution time a revolution)."""
    out = {}
    for key, *_ in FIGURES:
        vals = [float(r[key]) for r in runs if r.get(key) is not None and math.isfinite(float(r[key]))]
        if vals:
            out[key] = (percentile(vals, 50), percentile(vals, BAND[0]), percentile(vals, BAND[1]),
                        min(vals), max(vals), len(vals))
    return out


def report_text(runs, members, gait, head):
    """The ensemble's report (deterministic: no times, no worker count)."""
    n = len(runs)
    ok = sum(1 for r in runs if r["ok"])
    what = "rolled on with no recovery and no fault" if gait != "walk" else "walked forward with no fault"
    lines = list(head)
    lines.append(f"success: {ok}/{n} members ({100.0 * ok / n:.0f} %) {what}")
    if any("crossed" in r for r in runs):
        c = sum(1 for r in runs if r.get("crossed"))
        lines.append(f"step crossed: {c}/{n} members ({100.0 * c / n:.0f} %; body more than "
                     f"{CROSSED_PAST_M:g} m past the edge at the end)")
    lines += _band_lines(runs, gait, f"over all {n} members")
    good = [r for r in runs if r["ok"]]
    if good and len(good) < n:
        lines += _band_lines(good, gait, f"over the {len(good)} successful members")
    return "\n".join(lines) + "\n"


def _band_lines(runs, gait, what):
    lines = []
    b = bands(runs)
    lines.append(f"{'figure, ' + what:36s} {'median':>8s} {'5-95 % band':>17s} {'range':>17s} {'members':>8s}")
    for key, label, unit, dec in FIGURES:
        if gait == "walk" and key == "recoveries":
            continue
        if gait == "walk" and key == "s_per_cycle":
            label = "time per walk cycle"
        if key not in b:
            lines.append(f"{label:36s} {'-':>8s}")
            continue
        med, p5, p95, lo, hi, k = b[key]
        f = f"{{:.{dec}f}}"
        name = f"{label} ({unit})" if unit else label
        lines.append(f"{name:36s} {f.format(med):>8s} {f.format(p5) + ' - ' + f.format(p95):>17s} "
                     f"{f.format(lo) + ' - ' + f.format(hi):>17s} {k:>8d}")
    return lines


def members_csv(runs, members):
    """One row per member: its draws, then its figures."""
    keys = sorted({k for m in members for k in m["values"]})
    cols = ["member"] + keys + ["noise_seed", "init_pitch_deg", "step_x_m", "ok", "crossed", "speed_m_s",
                                "s_per_cycle", "revolutions", "walk_cycles", "recoveries", "cot", "cot_power",
                                "fault", "final_x_m"]
    out = [",".join(cols)]

    def fmt(v):
        if v is None:
            return ""
        if isinstance(v, bool):
            return "1" if v else "0"
        if isinstance(v, float):
            return repr(v)
        return str(v)
    for m, r in zip(members, runs):
        row = [m.get("label", str(m["i"]))] + [m["values"].get(k) for k in keys]
        row += [m["noise_seed"], m["init_pitch_deg"], None if m.get("step") is None else m["step"][1]]
        row += [r["ok"], r.get("crossed"), r["speed_m_s"], r["s_per_cycle"], r["revolutions"], r["walk_cycles"],
                r["recoveries"], r["cot"], r["cot_power"], r["fault"], r["final_x_m"]]
        out.append(",".join(fmt(v) for v in row))
    return "\n".join(out) + "\n"


def sensitivity_text(runs, members, gait):
    """Each estimate at its ends against the nominal run."""
    nom = runs[0]

    def f(v, d):
        return "-" if v is None else f"{v:.{d}f}"
    lines = [f"{'parameter at its end':44s} {'value':>10s} {'speed':>7s} {'s/cycle':>8s} {'CoT (4)':>8s} "
             f"{'CoT pow':>8s} {'rec':>4s} {'ok':>3s}"]
    for m, r in zip(members, runs):
        v = next(iter(m["values"].values()), None)
        lines.append(f"{m['label']:44s} {'' if v is None else format(v, '.4g'):>10s} {f(r['speed_m_s'], 3):>7s} "
                     f"{f(r['s_per_cycle'], 2):>8s} {f(r['cot'], 2):>8s} {f(r['cot_power'], 2):>8s} "
                     f"{r['recoveries']:>4d} {'yes' if r['ok'] else 'no':>3s}")
    # the largest moves of the speed, for the reader
    moves = sorted(((abs(r["speed_m_s"] - nom["speed_m_s"]), r["speed_m_s"] - nom["speed_m_s"], m["label"])
                    for m, r in zip(members[1:], runs[1:])), reverse=True)[:3]
    if moves:
        lines.append("largest speed changes: " + "; ".join(f"{lab} ({d:+.3f} m/s)" for _, d, lab in moves))
    return "\n".join(lines) + "\n"


def draw_figure(path, runs, gait, title):
    """Strip plots of each figure's members with the median and 5-95 % band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    b = bands(runs)
    keys = [k for k in FIGURES if k[0] in b and not (gait == "walk" and k[0] == "recoveries")]
    fig, axes = plt.subplots(1, len(keys), figsize=(3.0 * len(keys), 3.4))
    axes = list(axes) if len(keys) > 1 else [axes]
    for ax, (key, label, unit, _) in zip(axes, keys):
        vals = [(float(r[key]), r["ok"]) for r in runs if r.get(key) is not None]
        xs = [((j * 0.6180339887) % 1.0 - 0.5) * 0.5 for j in range(len(vals))]
        ax.scatter(xs, [v for v, _ in vals], s=12, c=["tab:blue" if ok else "tab:red" for _, ok in vals])
        med, p5, p95 = b[key][:3]
        ax.axhspan(p5, p95, color="tab:blue", alpha=0.12, lw=0)
        ax.axhline(med, color="tab:blue", lw=1.5)
        ax.set_xticks([])
        ax.set_xlim(-0.5, 0.5)
        if key.startswith("cot") and all(v > 0 for v, _ in vals):
            ax.set_yscale("log")    # a member that barely moved has a CoT in the hundreds
        if key == "s_per_cycle":
            label = "time per walk cycle" if gait == "walk" else "time per revolution"
        ax.set_title(label if not unit else f"{label} ({unit})", fontsize=8)
    fig.suptitle(title + " (blue: succeeded, red: failed; line: median, shade: 5-95 % band)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110, format=os.path.splitext(path)[1][1:].lower() or "png")
    plt.close(fig)


# ------------------------------------------------------------ the command


def run_cli(args, model_path, out):
    """`w2r-hil run --physics --ensemble N` / `--sensitivity`; returns the exit status."""
    import sys

    from w2r.codegen import load_spec
    from w2r.codegen.cli_common import Outputs

    from .. import build as hilbuild
    from . import runner as runner_mod
    if not args.mode:
        raise StudyError("an ensemble needs the gait to run: --mode roll or --mode walk")
    schedule = [(t if t is not None else MODE_AT_S, m) for t, m in args.mode]
    gait = schedule[-1][1]
    if gait not in ("roll", "walk"):
        raise StudyError(f"--mode {gait}: an ensemble measures rolling or walking")
    for path in (args.csv, args.figure):
        if path:
            folder = os.path.dirname(os.path.abspath(path))
            if not os.path.isdir(folder):
                raise StudyError(f"{path}: cannot write it: the folder {folder} does not exist")
    model = load_spec(model_path)
    spec = spec_bundle(model_path)
    duration = args.duration if args.duration is not None else 10.0
    timestep = (args.timestep_ms if args.timestep_ms is not None else 1.0) / 1000.0
    world = {}
    if args.friction is not None:
        world["friction"] = args.friction
    if args.slope_deg is not None:
        world["slope_deg"] = args.slope_deg
    if getattr(args, "loop_cost", None) not in (None, "mean"):
        world["loop_cost"] = args.loop_cost
    if args.sensitivity:
        members = sensitivity_members(model, args.seed, args.step)
    else:
        members = draw(model, args.ensemble, args.seed, args.step, nominal=args.nominal)
    hilbuild.build("normal", spec=model_path, model=model)   # one build, before any worker starts
    runner = runner_mod.make(batch_task, args.workers, args.scheduler)
    size = max(1, math.ceil(len(members) / (runner.workers * BATCHES_PER_WORKER)))
    calls = [(spec, members[k:k + size], schedule, gait, duration, timestep, world)
             for k in range(0, len(members), size)]
    try:
        runs = [run for batch in runner.map(calls) for run in batch]
    finally:
        runner.close()
    world_txt = ", ".join([f"friction {world['friction']:g}"] if "friction" in world else []
                          + ([f"slope {world['slope_deg']:g} deg"] if "slope_deg" in world else [])
                          + ([f"step {args.step[0]:g} mm at {args.step[1]:g}"
                              + ("" if args.sensitivity else f"-{args.step[1] + STEP_SPREAD_M:g}") + " m"]
                             if args.step else [])) or "flat floor"
    modes = " ".join(f"{m}@{t:g}" for t, m in schedule)
    if args.sensitivity:
        text = (f"sensitivity of {model_path}: {modes}, {duration:g} s, {timestep * 1000:g} ms step, {world_txt}, "
                f"IMU noise seed {args.seed}; each estimate at its interval's ends, the rest nominal\n"
                + sensitivity_text(runs, members, gait))
    else:
        head = [f"ensemble of {len(members)} twin runs of {model_path}: {modes}, {duration:g} s, "
                f"{timestep * 1000:g} ms step, {world_txt}, seed {args.seed}",
                ("drawn: no parameter (--nominal: the spec's values), " if args.nominal else
                 f"drawn: {len(drawn_keys(model))} estimates from their intervals ({', '.join(drawn_keys(model))}), ")
                + f"IMU noise seed, start pitch +-{START_PITCH_DEG:g} deg"
                + (f", step position in [{args.step[1]:g}, {args.step[1] + STEP_SPREAD_M:g}] m" if args.step else "")]
        text = report_text(runs, members, gait, head)
        if getattr(args, "attribute", False):
            from .. import params
            from . import attribution
            keys = drawn_keys(model)
            iv = dict(model.parameters)
            text += attribution.text(runs, members, keys, {k: iv[k]["estimate"] for k in keys},
                                     {k: params.resolve(model, k) for k in keys})
    outs = Outputs()
    try:
        outs.text(args.csv, members_csv(runs, members))
        if args.figure:
            title = f"{gait}: {len(members)} members, seed {args.seed}"
            outs.draw(args.figure, lambda p: draw_figure(p, runs, gait, title))
    except BaseException:
        outs.discard()
        raise
    outs.commit()
    out = out or sys.stdout
    out.write(text)
    return 0

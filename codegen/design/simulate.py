"""Leg shapes in the loop: `w2r-design search ... --simulate-top K`.

The paper ranks leg shapes quasi-statically, by J1 (eq. 2, the integral of
the gravitational moment arm r_GP over a turn: more negative = gravity helps
more) and J2 (eq. 3, the leg travel the idealized trajectory needs), and
hypothesises that shapes with a large gravitational contribution and little
actuation roll cheaply. Here the K best designs of Algorithm 1's random
search are rolled in the physics twin, each by the firmware of its own spec:

1. the input spec (`--spec`, default ./gait.yaml) with the design written
   into its `geometry:` section (joint, CoM, keypoints, Algorithm 1's flat
   tip), as text, where the spec writes each value;
2. that spec analysed as `w2r-design suggest` does (same resolution, as many
   states as the spec's rolling cycle), and the proposed states written into
   the rolling cycle of gaits.roll: each cycle state's leg targets, and the
   theta_G guard of its transition to the next one replaced by the guard
   `suggest --write-snippet` proposes. The recoveries and every other
   transition stay as the spec has them;
3. the tunables that no longer apply (a constant the replaced guards no
   longer read, a target the suggestion puts outside its tunable range)
   and the constants no guard reads any more are left out, so the result is
   a valid spec; it is validated by w2r-codegen's checker, and it is what the
   twin runs: `w2r-hil run --physics --gait design.yaml` repeats a row.

"Best" is Pareto rank on (J1, J2), both lower = better: the lower-bound
front first, then the front of what remains, each front in order of J2.
Two reference rows come first: the input spec as written (its hand-tuned
thresholds) and its own geometry with the suggested states.

Each design's twin runs are one task of the tune machinery (w2r.hil.tune:
the same scenarios, failure rules and figures as a tune trial, on local
cores or a Dask scheduler). Every design spec is its own firmware build
(cached by content): geometry and states are the spec, not run-time
parameters.
"""
from __future__ import annotations

import csv
import io
import math
import os
import re
import tempfile
from dataclasses import dataclass, field
from typing import Optional

from .spec import UserError

DEFAULT_SCENARIOS = ("flat",)   # the hypothesis is about rolling on flat ground
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


# ------------------------------------------------------------ ranking


def rank(J1, J2, k):
    """Indices of the k best designs: Pareto fronts on (J1, J2) in turn,
    each front ordered by J2. Returns [(index, front number from 1)]."""
    import numpy as np

    from .search import pareto_front
    left = np.arange(len(J1))
    out = []
    front_no = 0
    while len(out) < k and len(left):
        front_no += 1
        f = pareto_front(J1[left], J2[left])
        out += [(int(left[i]), front_no) for i in f]
        left = np.delete(left, f)
    return out[:k]


# ------------------------------------------------------------ spec text edits


def _doc(text, name):
    from .. import yamlsrc
    from ..diag import Diagnostics
    diag = Diagnostics(name, text)
    doc = yamlsrc.load(text, diag)
    if doc is None or diag.errors:
        raise UserError(diag.format(diag.errors[0]).splitlines()[0])
    return doc


def _num(v):
    s = f"{v:.2f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


class _Edits:
    """Replacements in a text by (line, col) ranges, applied together."""

    def __init__(self, text):
        self.lines = text.split("\n")
        self.spans = []          # (line, c0, c1, new): columns 0-based, same line
        self.blocks = []         # (first, last, [new lines]): lines 1-based, inclusive

    def number(self, pos, new, what):
        line, col = pos
        m = NUMBER.match(self.lines[line - 1], col - 1)
        if not m:
            raise UserError(f"line {line}:{col}: no number where {what} is written")
        self.spans.append((line, col - 1, m.end(), new))

    def scalar(self, pos, new):
        line, col = pos
        src = self.lines[line - 1]
        m = re.compile(r"[\w.+-]+").match(src, col - 1)
        self.spans.append((line, col - 1, m.end(), new))

    def quoted(self, pos, new, what):
        line, col = pos
        src = self.lines[line - 1]
        q = src[col - 1]
        end = src.find(q, col) if q in "\"'" else -1
        if end < 0:
            raise UserError(f"line {line}:{col}: {what} must be a quoted string on one line to be replaced")
        self.spans.append((line, col - 1, end + 1, '"' + new + '"'))

    def lines_(self, first, last, new):
        self.blocks.append((first, last, new))

    def text(self):
        lines = list(self.lines)
        for line, c0, c1, new in sorted(self.spans, key=lambda e: (e[0], -e[1])):
            lines[line - 1] = lines[line - 1][:c0] + new + lines[line - 1][c1:]
        for first, last, new in sorted(self.blocks, reverse=True):
            lines[first - 1:last] = new
        return "\n".join(lines)


@dataclass(frozen=True)
class Design:
    """One Algorithm 1 design in the spec's geometry terms (mm, deg)."""
    y_L: float
    z_L: float
    y_G: float
    z_G: float
    phi_deg: tuple
    r_mm: tuple


def design_of(legs, i) -> Design:
    return Design(float(legs.y_L[i]), float(legs.z_L[i]), float(legs.y_G[i]), float(legs.z_G[i]),
                  tuple(float(v) for v in legs.phi_deg[i]), tuple(float(v) for v in legs.r_mm[i]))


def with_geometry(text, name, d: Design) -> str:
    """The spec text with the design in its geometry: section."""
    doc = _doc(text, name)
    g = doc.get("geometry")
    if not isinstance(g, dict):
        raise UserError(f"{name}: has no 'geometry:' section to write the designs into")
    e = _Edits(text)
    for key, (y, z) in (("joint_mm", (d.y_L, d.z_L)), ("com_mm", (d.y_G, d.z_G))):
        node = g.get(key)
        if not (isinstance(node, dict) and "y" in node and "z" in node):
            raise UserError(f"{name}: geometry.{key} must be written as {{y: ..., z: ...}}")
        e.number(node.pos("y"), _num(y), f"geometry.{key}.y")
        e.number(node.pos("z"), _num(z), f"geometry.{key}.z")
    leg = g.get("leg")
    kp = leg.get("keypoints") if isinstance(leg, dict) else None
    if not isinstance(kp, list) or not kp:
        raise UserError(f"{name}: geometry.leg.keypoints is missing")
    first, last = kp.pos(0)[0], kp.pos(len(kp) - 1)[0]
    src = e.lines[first - 1]
    dash = src[:kp.pos(0)[1] - 1]
    if len({kp.pos(i)[0] for i in range(len(kp))}) != len(kp) or not dash.rstrip().endswith("-"):
        raise UserError(f"{name}:{first}: geometry.leg.keypoints must be a block list, one [phi_deg, r_mm] per line")
    e.lines_(first, last, [f"{dash}[{_num(p)}, {_num(r)}]" for p, r in zip(d.phi_deg, d.r_mm)])
    # Algorithm 1's step 4: the tip tangent normal to the joint-tip line
    if "tip" in leg:
        e.scalar(leg.pos("tip"), "flat")
    return e.text()


def _cycle_transitions(doc):
    """[(state, transition node)] of the rolling cycle: from gaits.roll's
    upright state, the first transition guarded by theta_G alone (the rule
    of check.rolling_cycle, which the spec check uses)."""
    from . import check
    cycle = check.rolling_cycle(doc)
    if isinstance(cycle, str):
        raise UserError(f"cannot place the suggested states: {cycle}")
    states = doc["gaits"]["roll"]["states"]
    constants = doc.get("constants")
    out = []
    names = [s.name for s in cycle]
    for k, name in enumerate(names):
        nxt = names[(k + 1) % len(names)]
        for tr in states[name].get("transitions") or []:
            # the first theta_G-only transition: the one rolling_cycle followed to nxt
            if isinstance(tr, dict) and tr.get("to") == nxt and \
                    check.guard_set(check.with_constants(tr.get("when"), constants)):
                out.append((name, tr))
                break
    return out


def cycle_length(text, name) -> int:
    return len(_cycle_transitions(_doc(text, name)))


def with_states(text, name, regions) -> str:
    """The spec text with the suggested regions as its rolling cycle."""
    from . import snippet
    doc = _doc(text, name)
    cyc = _cycle_transitions(doc)
    if len(cyc) != len(regions):
        raise UserError(f"{name}: the rolling cycle has {len(cyc)} states, the suggestion {len(regions)}")
    states = doc["gaits"]["roll"]["states"]
    e = _Edits(text)
    for (sname, tr), reg, nreg in zip(cyc, regions, regions[1:] + regions[:1]):
        targets = states[sname].get("targets")
        if not isinstance(targets, dict) or not all(leg in targets for leg in ("front", "rear")):
            raise UserError(f"{name}: gaits.roll.states.{sname}.targets must give front and rear in degrees")
        for leg, v in (("front", reg.front_deg), ("rear", reg.rear_deg)):
            e.number(targets.pos(leg), _num(v), f"gaits.roll.states.{sname}.targets.{leg}")
        e.quoted(tr.pos("when"), snippet._interval_guard(nreg.end_deg, nreg.start_deg),
                 f"the guard of {sname} -> {tr['to']}")
    return _prune(e.text(), name, {s: r for (s, _), r in zip(cyc, regions)})


def _prune(text, name, placed):
    """Leave out the tunables and constants the new states made meaningless."""
    doc = _doc(text, name)
    guards = []
    for gait in (doc.get("gaits") or {}).values():
        for st in ((gait or {}).get("states") or {}).values():
            guards += [tr.get("when") for tr in (st or {}).get("transitions") or [] if isinstance(tr, dict)]
    used = lambda c: any(isinstance(w, str) and re.search(r"\b%s\b" % re.escape(c), w) for w in guards)  # noqa: E731
    e = _Edits(text)
    drop = set()
    consts = doc.get("constants") if isinstance(doc.get("constants"), dict) else {}
    tun = doc.get("tunables") if isinstance(doc.get("tunables"), dict) else {}
    for c in consts:
        if not used(c):
            drop.add(consts.keypos(c)[0])
    for t, rng in tun.items():
        m = re.match(r"^gaits\.roll\.states\.(\w+)\.targets\.(front|rear)$", str(t))
        if t in consts and not used(t):
            drop.add(tun.keypos(t)[0])
        elif m and m.group(1) in placed and isinstance(rng, list) and len(rng) == 2:
            reg = placed[m.group(1)]
            v = reg.front_deg if m.group(2) == "front" else reg.rear_deg
            if not rng[0] <= v <= rng[1]:
                drop.add(tun.keypos(t)[0])
    for line in sorted(drop):
        e.lines_(line, line, [])
    return e.text()


# ------------------------------------------------------------ candidates


@dataclass
class Candidate:
    label: str                     # "spec", "spec+suggest", "#123"
    design_id: Optional[int]
    front: Optional[int]           # Pareto front number in the search
    J1_search: Optional[float]     # the search's figures (5 deg grid)
    J2_search: Optional[float]
    r_max_mm: Optional[float]
    J1: float = math.nan           # the design spec's own analysis (1 deg, as `w2r-design metrics`)
    J2: float = math.nan
    thresholds: str = ""
    text: str = ""
    skipped: Optional[str] = None
    result: dict = field(default_factory=dict)
    states: str = "suggest"        # "suggest": the suggested states; "spec": the spec's own

    @property
    def file_label(self) -> str:
        return self.label.replace("#", "design-").replace("+", "-").replace(" ", "-")


def _analyse(text, name, n_states):
    """(spec, analysis) of a spec text, as `w2r-design suggest` reads it."""
    from .analysis import analyse
    from .spec import load
    with tempfile.TemporaryDirectory(prefix="w2r-sim-") as d:
        path = os.path.join(d, name)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        spec = load(path)
    try:
        a = analyse(spec.geometry, spec.front_range, spec.rear_range, n_states=n_states)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return spec, a


def _validate(text, name):
    """The model of a spec text, or raise UserError with its first error."""
    from .. import check_spec
    with tempfile.TemporaryDirectory(prefix="w2r-sim-") as d:
        path = os.path.join(d, name)
        with open(path, "w", encoding="utf-8") as fh:
            fh.write(text)
        model, diag = check_spec(path)
    if model is None:
        err = sorted(diag.errors, key=lambda x: x.pos)[0]
        raise UserError(f"line {err.pos[0]}: {err.message}")
    from w2r.hil.twin.mjcf import World, build_mjcf
    try:
        build_mjcf(model, World())
    except ValueError as exc:
        raise UserError(f"the twin cannot build it: {exc}") from None
    return model


def prepare(base_text, base_name, legs, table, k):
    """The reference rows and the k best designs, each twice: with the
    suggested states and with the spec's own states (geometry alone
    changed), each with its spec text."""
    n_states = cycle_length(base_text, base_name)
    out = [Candidate("spec", None, None, None, None, None, states="spec"),
           Candidate("spec+suggest", None, None, None, None, None, states="suggest")]
    for i, f in rank(table["J1_mm_rad"], table["J2_rad"], k):
        for states in ("suggest", "spec"):
            out.append(Candidate(f"#{i} {states}", i, f, float(table["J1_mm_rad"][i]), float(table["J2_rad"][i]),
                                 float(table["r_max_mm"][i]), states=states))
    for c in out:
        try:
            geo_text = base_text if c.design_id is None else with_geometry(base_text, base_name, design_of(legs, c.design_id))
            _, a = _analyse(geo_text, base_name, n_states)
            c.J1, c.J2 = a.J1, a.J2
            regs = a.regions
            if c.states == "spec":
                c.text = geo_text
                c.thresholds = "the spec's states"
            else:
                c.text = with_states(geo_text, base_name, regs)
                c.thresholds = (", ".join(f"{x.name}->{y.name} {y.start_deg:g}" for x, y in zip(regs, regs[1:] + regs[:1]))
                                + "; " + " ".join(f"{x.name} {x.front_deg:g}/{x.rear_deg:g}" for x in regs))
            _validate(c.text, base_name)
        except UserError as exc:
            if c.design_id is None:
                raise UserError(f"{base_name}: {exc}") from None
            c.skipped = str(exc)
    return out


# ------------------------------------------------------------ command line


def add_arguments(s):
    """The --simulate-top options of `w2r-design search`."""
    g = s.add_argument_group("leg shapes in the twin (--simulate-top)")
    g.add_argument("--simulate-top", type=int, default=0, metavar="K",
                   help="number of best designs (Pareto rank on J1, J2) to roll in the physics twin, each with the "
                        "states `w2r-design suggest` proposes and with the spec's; writes a table (STEM-sim.csv), a "
                        "plot (STEM-sim.png) and each design's spec (STEM-sim-design-ID-*.yaml) beside -o "
                        "(default %(default)s: none)")
    g.add_argument("--spec", default="gait.yaml",
                   help="the spec the designs are written into, and whose own design --plot marks with a star "
                        "(default ./%(default)s)")
    w = g.add_mutually_exclusive_group()
    w.add_argument("--workers", type=int, default=None,
                   help="number of specs simulated in parallel on local cores (default: all cores; 1: in this "
                        "process)")
    w.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="simulate on this Dask scheduler's workers (default: local cores)")
    g.add_argument("--scenario", action="append", default=None, metavar="SCENARIO",
                   help="as for `w2r-design tune` (repeatable; replaces the spec's scenarios: list; "
                        "default: that list, else flat)")
    from w2r.hil.tune import DEFAULT_DURATION_S, DEFAULT_MIN_SPEED
    g.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, metavar="S",
                   help="twin time per scenario, in s (default %(default)g s)")
    g.add_argument("--min-speed", type=float, default=DEFAULT_MIN_SPEED, metavar="M/S",
                   help="in m/s: slower is no progress (default %(default)g m/s)")


class Plan:
    """What --simulate-top will do, checked before the search runs."""

    def __init__(self, args):
        from w2r.hil import tune
        self.args = args
        k = args.simulate_top
        if not 1 <= k <= 100:
            raise UserError(f"--simulate-top {k}: simulate 1 to 100 designs")
        if k > args.n:
            raise UserError(f"--simulate-top {k}: more than the {args.n} designs searched (-n)")
        if args.duration <= 0 or not math.isfinite(args.duration):
            raise UserError(f"--duration {args.duration:g}: give a positive number of seconds")
        if args.workers is not None and args.workers < 1:
            raise UserError(f"--workers {args.workers}: at least one worker")
        self.model = tune._load(args.spec, "w2r-design search --simulate-top")
        if self.model.geometry is None:
            raise UserError(f"{args.spec}: has no 'geometry:' section to write the designs into")
        with open(args.spec, encoding="utf-8") as fh:
            self.text = fh.read()
        self.name = os.path.basename(args.spec)
        cycle_length(self.text, args.spec)
        self.scenarios, self.scenario_source = tune.resolve_scenarios(args.scenario, self.model, DEFAULT_SCENARIOS)
        stem = os.path.splitext(args.output)[0] + "-sim"
        self.csv, self.png, self.stem = stem + ".csv", stem + ".png", stem
        if args.scheduler:
            tune.check_scheduler(args.scheduler)    # before the search: an unreachable address is said at once

    def run(self, legs, table, out):
        """Simulate; returns the Outputs to commit (nothing is written here)."""
        from w2r.hil import build as hilbuild
        from w2r.hil import tune

        from ..cli_common import Outputs
        cands = prepare(self.text, self.name, legs, table, self.args.simulate_top)
        live = [c for c in cands if not c.skipped]
        workers = self.args.workers or (None if self.args.scheduler else (os.cpu_count() or 1))
        hilbuild.build("normal", spec=self.args.spec)      # the spec's own build, before the workers start
        runner = (tune.LocalRunner() if (workers == 1 and not self.args.scheduler)
                  else tune.DaskRunner(workers, self.args.scheduler))
        names = ", ".join(sc.name for sc in self.scenarios)
        print(f"simulating {len(live)} specs (2 references, {len(live) - 2} design specs: each design with the "
              f"suggested states and with the spec's; {len(cands) - len(live)} skipped) in the twin: scenarios {names} ({self.scenario_source}), {self.args.duration:g} s each, "
              f"{runner.workers} worker(s){' at ' + self.args.scheduler if self.args.scheduler else ''}", file=out)
        from w2r.hil.studies.ensemble import spec_bundle
        calls = [(spec_bundle(self.args.spec, c.text), {}, self.scenarios, "roll", self.args.duration,
                  "cot", self.args.min_speed) for c in live]
        try:
            results = runner.map(calls)
        finally:
            runner.close()
        for c, r in zip(live, results):
            c.result = r
        print(report(cands), file=out)
        print(hypothesis(cands), file=out)
        outs = Outputs()
        try:
            outs.text(self.csv, csv_text(cands))
            outs.draw(self.png, lambda p: plot(p, cands))
            for c in live:
                if c.label != "spec":
                    outs.text(f"{self.stem}-{c.file_label}.yaml", c.text)
        except BaseException:
            outs.discard()
            raise
        return outs


# ------------------------------------------------------------ results


def _flat(c):
    runs = c.result.get("runs") or []
    return next((r for r in runs if r["scenario"] == "flat"), runs[0] if runs else {})


def status(c) -> str:
    if c.skipped:
        return "skipped: " + c.skipped
    return "rolls" if not c.result.get("failed") else "fails: " + c.result["failed"]


def _f(v, fmt="{:.3f}"):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


COLUMNS = ("row", "design_id", "front", "J1_mm_rad", "mean_arm_mm", "J2_rad", "J1_search", "J2_search", "r_max_mm",
           "flat_speed_m_s", "flat_cot_eq4", "flat_cot_power", "revolutions", "recoveries", "fault",
           "worst_cot_eq4", "status", "states")


def rows(cands):
    out = []
    for c in cands:
        f = _flat(c)
        out.append({
            "row": c.label, "design_id": "" if c.design_id is None else c.design_id, "front": c.front or "",
            "J1_mm_rad": _f(c.J1, "{:.1f}"), "mean_arm_mm": _f(c.J1 / (2 * math.pi), "{:.2f}"),
            "J2_rad": _f(c.J2, "{:.2f}"), "J1_search": _f(c.J1_search, "{:.1f}"), "J2_search": _f(c.J2_search, "{:.2f}"),
            "r_max_mm": _f(c.r_max_mm, "{:.1f}"), "flat_speed_m_s": _f(f.get("speed_m_s"), "{:.4f}"),
            "flat_cot_eq4": _f(f.get("cot")), "flat_cot_power": _f(f.get("cot_power")),
            "revolutions": _f(f.get("revolutions"), "{:.1f}"), "recoveries": f.get("recoveries", ""),
            "fault": f.get("fault") or ("" if not f else "none"), "worst_cot_eq4": _f(c.result.get("worst")),
            "status": status(c), "states": c.thresholds})
    return out


def csv_text(cands):
    buf = io.StringIO()
    w = csv.DictWriter(buf, COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows(cands))
    return buf.getvalue()


def report(cands):
    cols = ("row", "front", "J1_mm_rad", "J2_rad", "r_max_mm", "flat_speed_m_s", "flat_cot_eq4", "flat_cot_power",
            "revolutions", "recoveries", "status")
    head = ("row", "front", "J1 mm rad", "J2 rad", "r_max", "m/s", "CoT eq4", "CoT P", "revs", "rec", "outcome")
    table = [head] + [tuple(str(r[c]) for c in cols) for r in rows(cands)]
    widths = [max(len(t[i]) for t in table[:]) if i < len(head) - 1 else 0 for i in range(len(head))]
    lines = ["  ".join(v.ljust(w) if i == len(head) - 1 or i == 0 else v.rjust(w) for i, (v, w) in
                       enumerate(zip(t, widths))).rstrip() for t in table]
    lines.append("states (suggested thresholds; targets front/rear deg):")
    lines += [f"  {c.label}: {c.thresholds}" for c in cands if c.thresholds]
    return "\n".join(lines)


def _spearman(x, y):
    import numpy as np
    if len(x) < 3:
        return None
    rx, ry = (np.argsort(np.argsort(v)).astype(float) for v in (np.asarray(x), np.asarray(y)))
    if rx.std() == 0 or ry.std() == 0:
        return None
    return float(np.corrcoef(rx, ry)[0, 1])


def hypothesis(cands):
    """What the runs say about 'large |J1|, small J2 roll cheaply', in numbers."""
    lines = []
    for states, what in (("suggest", "with the suggested states"), ("spec", "with the spec's own states")):
        ds = [c for c in cands if c.design_id is not None and not c.skipped and c.states == states]
        if not ds:
            continue
        rolled = [c for c in ds if not c.result.get("failed")]
        lines.append(f"designs {what}: {len(rolled)} of {len(ds)} roll on every scenario")
        for sel_name, sel in (("rolling", rolled), ("moving at all", [c for c in ds if _flat(c).get("cot") is not None])):
            if len(sel) >= 3:
                cot = [_flat(c)["cot"] for c in sel]
                spd = [_flat(c)["speed_m_s"] for c in sel]
                j1, j2 = [c.J1 for c in sel], [c.J2 for c in sel]
                lines.append(f"  {sel_name} ({len(sel)}): Spearman rank correlation of the flat eq. (4) CoT with "
                             f"J1 {_f(_spearman(j1, cot), '{:+.2f}')}, with J2 {_f(_spearman(j2, cot), '{:+.2f}')}; "
                             f"of the speed with J1 {_f(_spearman(j1, spd), '{:+.2f}')}, "
                             f"with J2 {_f(_spearman(j2, spd), '{:+.2f}')}")
    if lines:
        lines.append("  (the hypothesis predicts CoT rising with J1, which is negative: more negative = more "
                     "gravity help, and rising with J2)")
    return "\n".join(lines)


def plot(path, cands):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    ds = [c for c in cands if not c.skipped]
    groups = []
    for states, marker, name in (("suggest", "o", "suggested states"), ("spec", "^", "spec's states")):
        sel = [c for c in ds if c.design_id is not None and c.states == states]
        groups.append((f"{name}, rolls", [c for c in sel if not c.result.get("failed")],
                       dict(marker=marker, color="tab:blue", ls="")))
        groups.append((f"{name}, fails", [c for c in sel if c.result.get("failed")],
                       dict(marker=marker, color="tab:red", ls="", mfc="none")))
    groups.append(("spec as written", [c for c in ds if c.label == "spec"], dict(marker="s", color="k", ls="")))
    groups.append(("spec geometry, suggested states", [c for c in ds if c.label == "spec+suggest"],
                   dict(marker="D", color="tab:green", ls="")))
    for col, (key, label) in enumerate((("J1", "J1, mm rad (eq. 2; more negative = more gravity help)"),
                                        ("J2", "J2, rad (eq. 3; leg travel)"))):
        for row, (fig_key, ylabel, log) in enumerate((("speed_m_s", "flat speed, m/s", False),
                                                      ("cot", "flat CoT, eq. (4)-(5)", True))):
            ax = axes[row, col]
            for kind, sel, style in groups:
                keep = [c for c in sel if _flat(c).get(fig_key) is not None and (not log or _flat(c)[fig_key] > 0)]
                if not keep:
                    continue
                xs, ys = [getattr(c, key) for c in keep], [_flat(c)[fig_key] for c in keep]
                ax.plot(xs, ys, ms=6, label=f"{kind} ({len(keep)})", **style)
                for c, x, y in zip(keep, xs, ys):
                    if c.design_id is not None:
                        ax.annotate(str(c.design_id), (x, y), fontsize=6, xytext=(3, 2), textcoords="offset points")
            if log:
                ax.set_yscale("log")
            ax.set_xlabel(label)
            ax.set_ylabel(ylabel)
            if row == 0 and col == 0:
                ax.legend(fontsize=7)
    fig.suptitle("Algorithm 1 designs in the physics twin (failed: hollow; figures from the flat scenario)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

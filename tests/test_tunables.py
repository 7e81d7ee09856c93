"""Tunables without rebuilds: named guard constants and leg targets declared
tunable in the spec are firmware parameters (set_param / get_param), range
checked on the device, read by the guards at run time, and the reference
interpreter given the same values agrees with the firmware step for step."""
import os

import pytest

from cli_runs import hil_run
from codegen_runs import codegen
from test_codegen_invalid import pos_of
from w2r.codegen import load_spec
from w2r.codegen.interp import Engine, Inputs
from w2r.codegen.render import render_all
from w2r.codegen.tunables import to_native

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REC = os.path.join(ROOT, "hil", "recordings")


SPEC = os.path.join(ROOT, "gait.yaml")
K_NAMES = ["t_S1_rest", "theta_S2", "theta_S3", "theta_S1", "gaits.roll.states.S1.targets.front",
           "gaits.roll.states.S1.targets.rear", "gaits.roll.states.S2.targets.front",
           "gaits.roll.states.S2.targets.rear", "gaits.roll.states.S3.targets.front",
           "gaits.roll.states.S3.targets.rear", "gaits.roll.states.R1.targets.rear"]


@pytest.fixture(scope="module")
def tspec():
    return SPEC


@pytest.fixture(scope="module")
def tmodel(tspec):
    return load_spec(tspec)


# ------------------------------------------------------------ the spec


def test_tunables_become_parameters_after_the_fixed_ones(tmodel):
    names = [p.name for p in tmodel.params]
    # six per leg (kp, ki, kd, output_limit, integral_limit, deadband_deg), then tau
    assert names[:13][-1] == "estimator.tau_s" and names[5] == "pid.front.deadband_deg"
    assert names[13:] == K_NAMES
    by = {t.name: t for t in tmodel.tunables}
    assert (by["theta_S2"].kind, by["theta_S2"].unit, by["theta_S2"].slot) == ("const", "deg", 1)
    assert (by["t_S1_rest"].unit, by["t_S1_rest"].default) == ("s", 1.0)
    assert by["gaits.roll.states.S2.targets.front"].kind == "target"
    assert by["pid.front.kp"].kind == "param" and by["pid.front.kp"].slot == -1
    db = by["pid.rear.deadband_deg"]
    assert (db.kind, db.unit, db.lo, db.hi, db.default) == ("param", "deg", 0.0, 1.9, 0.0)
    # the device's range: up to the leg's tolerance_deg
    q = tmodel.params[names.index("pid.rear.deadband_deg")]
    assert (q.lo, q.hi, q.default, q.unit) == (0.0, 2.0, 0.0, "deg")
    p = tmodel.params[names.index("theta_S2")]
    assert (p.lo, p.hi, p.default) == (-60.0, -10.0, -30.0)


def test_guards_read_tunable_constants_from_the_k_table(tmodel, tspec):
    files, _, ctx = render_all(tmodel, tspec)
    tables = files["w2r_tables.cpp"]
    assert "return (s.theta_G < s.k[1]) && (s.theta_G > -12000L);" in tables
    assert "return (s.t_state > s.k[0]) && (s.theta_G > -6000L)" in tables
    # S3 -> S1: the tunable early close, or the first version's fallback past -pi
    assert "return (s.theta_G < s.k[3]) || ((s.theta_G > 0L) && (s.theta_G < 15000L));" in tables
    cpd = [leg.counts_per_deg for leg in tmodel.legs]
    targets = [0, 0, int(round(25 * cpd[0])), 0, int(round(45 * cpd[0])), int(round(45 * cpd[1])), int(round(26 * cpd[1]))]
    assert [k["default"] for k in ctx["k"]] == [1000, -3000, -7500, -15500] + targets
    s2 = next(s for s in ctx["states"] if s["name"] == "S2")
    assert s2["target_k"] == [6, 7]
    # untuned guards keep their literals
    assert "(s.theta_G < -2000L)" in tables
    assert "K_PARAM_FIRST = 13" in files["w2r_gait.h"]


def test_an_untuned_constant_is_inlined(tmp_path, default_spec_text):
    assert "  theta_S2: [-60, -10]\n" in default_spec_text
    text = default_spec_text.replace("  theta_S2: [-60, -10]\n", "")
    spec = tmp_path / "gait.yaml"
    spec.write_text(text)
    model = load_spec(str(spec))
    files, _, _ = render_all(model, str(spec))
    assert "return (s.theta_G < -3000L) && (s.theta_G > -12000L);" in files["w2r_tables.cpp"]
    assert "theta_S2" not in [p.name for p in model.params]


def test_the_device_conversion_is_float32():
    # 0.1 s is not exact in float32: the device's floorf(v * 1000 + 0.5) lands on 100
    assert to_native(0.1, 1000.0) == 100
    assert to_native(-30.004, 100.0) == -3000
    assert to_native(25.0, 27.272222222222222) == 682
    assert to_native(25.0, 13.636111111111111) == 341


# (id, old text in the tunable spec, new text, marker at the reported position, message fragment)
T_CORPUS = [
    ("unknown-tunable", "  t_S1_rest: [0.3, 2.0]", "  t_S1_rst: [0.3, 2.0]", "t_S1_rst",
     "tunables: unknown tunable 't_S1_rst'; did you mean 't_S1_rest'?"),
    ("unknown-target-path", "  gaits.roll.states.S2.targets.front:", "  gaits.roll.states.S9.targets.front:",
     "gaits.roll.states.S9", "unknown tunable 'gaits.roll.states.S9.targets.front'"),
    ("empty-range", "  t_S1_rest: [0.3, 2.0]", "  t_S1_rest: [1.0, 1.0]", "[1.0, 1.0]",
     "tunables.t_S1_rest = [1, 1] is an empty range"),
    ("inverted-range", "  theta_S2: [-60, -10]", "  theta_S2: [-10, -60]", "[-10, -60]",
     "tunables.theta_S2 = [-10, -60] is inverted"),
    ("not-a-range", "  t_S1_rest: [0.3, 2.0]", "  t_S1_rest: 0.7", "0.7",
     "tunables.t_S1_rest must be a range [min, max] of two numbers"),
    ("default-outside", "  theta_S2: [-60, -10]", "  theta_S2: [-60, -40]", "[-60, -40]",
     "tunables.theta_S2 = [-60, -40] excludes the spec's value -30"),
    ("target-default-outside", "S2.targets.front: [0, 45]", "S2.targets.front: [30, 45]", "[30, 45]",
     "excludes the spec's value 25"),
    ("param-default-outside", "  pid.front.kp: [0.05, 0.5]", "  pid.front.kp: [0.2, 0.5]", "[0.2, 0.5]",
     "tunables.pid.front.kp = [0.2, 0.5] excludes the spec's value 0.16"),
    ("target-beyond-leg-range", "S2.targets.front: [0, 45]", "S2.targets.front: [0, 50]", "[0, 50]",
     "goes beyond legs.front.range_deg [-10, 45]"),
    ("param-beyond-device-range", "  pid.front.kp: [0.05, 0.5]", "  pid.front.kp: [0.05, 2.5]", "[0.05, 2.5]",
     "goes beyond the parameter's range on the device [0, 2]"),
    ("deadband-beyond-tolerance", "  pid.front.deadband_deg: [0, 1.9]", "  pid.front.deadband_deg: [0, 2.5]", "[0, 2.5]",
     "tunables.pid.front.deadband_deg = [0, 2.5] goes beyond the parameter's range on the device [0, 2]"),
    ("deadband-not-written", "integral_limit: 0.2, deadband_deg: 0}\n  rear", "integral_limit: 0.2}\n  rear",
     "pid.front.deadband_deg: [", "tunables.pid.front.deadband_deg: the spec does not write pid.front.deadband_deg "
     "(its default 0 applies); write it, e.g. deadband_deg: 0 in pid.front"),
    ("const-beyond-signal-range", "  theta_S1: [-180, -120]", "  theta_S1: [-190, -120]", "[-190, -120]",
     "goes beyond the range of theta_G [-180, 180]"),
    ("hold-target", "S2.targets.front: [0, 45]", "S2.targets.front: [0, 45]\n  gaits.stop.states.STOP.targets.rear: [0, 1]",
     "gaits.stop.states.STOP.targets.rear", "the target is 'hold'; only a target in degrees can be tuned"),
    ("constant-two-units", '"theta_G < theta_S2 and theta_G > -120"', '"theta_G < theta_S2 and t_state > theta_S2"',
     "theta_S2\"}", "constant 'theta_S2' is compared with t_state (s) here but with theta_G (deg) on line"),
    ("tunable-constant-unused", "  theta_S1: -155  ", "  theta_S1: -155\n  t_X: 1  ", "t_X: [",
     "tunables.t_X: constant 't_X' is not used by any guard"),
    ("constant-hides-signal", "  theta_S1: -155  ", "  theta_S1: -155\n  omega_G: 3  ", "omega_G: 3",
     "constant 'omega_G' would hide the guard word or signal 'omega_G'"),
    ("constant-not-number", "  t_S1_rest: 1.0  ", "  t_S1_rest: soon  ", "soon", "constants.t_S1_rest must be a number"),
    ("bare-constant-guard", '"theta_G < theta_S3"', '"theta_S3"', "theta_S3\"", "not a bare value"),
    # 13 fixed parameters and 11 tuned: one more fits the device's EEPROM
    # slot (25), the second is refused at its range (the firmware's
    # static_assert used to be the first to notice)
    ("one-run-time-parameter-too-many", "  gaits.roll.states.R1.targets.rear: [5, 45]\n",
     "  gaits.roll.states.R1.targets.rear: [5, 45]\n  gaits.roll.states.R1.targets.front: [0, 20]\n"
     "  gaits.roll.states.R2.targets.front: [0, 30]\n", "R2.targets.front: |[0, 30]",
     "tunables.gaits.roll.states.R2.targets.front is one run-time parameter too many: the firmware keeps at "
     "most 25 (13 fixed, so 12 constants or targets), and this spec tunes 13; tune fewer"),
]


def _codegen(spec, out):
    return codegen(spec, "-o", out)


@pytest.mark.parametrize("case", T_CORPUS, ids=[c[0] for c in T_CORPUS])
def test_invalid_tunables(tmp_path, default_spec_text, case):
    name, old, new, marker, fragment = case
    base = default_spec_text
    if name == "tunable-constant-unused":
        base = base.replace("  t_S1_rest: [0.3, 2.0]\n", "  t_S1_rest: [0.3, 2.0]\n  t_X: [0, 2]\n")
    assert base.count(old) >= 1, f"corpus entry {name} no longer matches"
    text = base.replace(old, new, 1)
    spec = tmp_path / "gait.yaml"
    spec.write_text(text)
    out = tmp_path / "gen"
    r = _codegen(spec, out)
    assert r.returncode == 2, r.stdout + r.stderr
    assert not out.exists() and r.stdout == ""
    line, col = pos_of(text, marker)
    expected = f"{spec}:{line}:{col}: "
    hits = [h for h in r.stderr.splitlines() if h.startswith(expected)]
    assert hits, f"expected an error at {expected}\n{r.stderr}"
    assert any(fragment in h for h in hits), f"{fragment!r} not in {hits}"


def test_tunable_spec_generates(tmp_path, tspec):
    r = _codegen(tspec, tmp_path / "gen")
    assert r.returncode == 0, r.stderr
    assert "constants." not in r.stderr   # every default is exact in native units: no rounding to report


# ------------------------------------------------------------ in the firmware


def _replay(tspec, tmodel, settings, trace=False, rec="roll"):
    from w2r.hil.recording import load
    from w2r.hil.session import Emulator, check_params, param_ids, replay
    recording = load(os.path.join(REC, rec + ".csv"))
    emu = Emulator(recording, tmodel, tspec)
    if trace:
        emu.dev.trace_gait()
    ids = param_ids(emu.layout, settings)
    r = replay(emu, recording.modes, recording.duration_s, params=ids)
    check_params(r, ids)
    r.trace = emu.dev.gait_trace() if trace else None
    return r


def _s1_s2_thetas(trace, states):
    return [s["theta_G"] for s in trace
            if states[s["state_before"]] == "S1" and states[s["state_after"]] == "S2"]


def test_a_set_constant_moves_the_transition_and_the_interpreter_agrees(tspec, tmodel):
    states = list(tmodel.state_names)
    for value in (-30.0, -50.0):
        r = _replay(tspec, tmodel, [("theta_S2", value)], trace=True)
        assert ("theta_S2", "ok", value) in r.params
        thetas = _s1_s2_thetas(r.trace, states)
        assert len(thetas) >= 5
        # the guard fired on the first sample past the threshold in force
        assert all(value * 100 - 300 < t < value * 100 for t in thetas), (value, thetas)
        eng = Engine(tmodel, r.trace[0]["now_ms"] - r.trace[0]["t_state"], params={"theta_S2": value})
        eng.state = tmodel.state(states[r.trace[0]["state_before"]])
        for i, step in enumerate(r.trace):
            assert eng.state.name == states[step["state_before"]], i
            eng.step(Inputs(step["now_ms"], step["theta_G"], step["omega_G"], step["leg_deg"][0],
                            step["leg_deg"][1], bool(step["reached"][0]), bool(step["reached"][1]), step["mode"]))
            assert eng.state.name == states[step["state_after"]], (i, step["now_ms"])


def test_a_set_leg_target_is_the_target_in_force(tspec, tmodel):
    from w2r.hil.session import EmulationError  # noqa: F401  (the module must import)
    r = _replay(tspec, tmodel, [("gaits.roll.states.S2.targets.front", 15.0)])
    cols = r.columns
    rows = [dict(zip(cols, line.split(","))) for line in r.lines]
    s2 = {round(float(x["front_target_deg"]), 1) for x in rows if x["state"] == "S2"}
    assert s2 == {15.0}, s2


def test_out_of_range_is_refused_and_nothing_written(tmp_path, tspec):
    out = tmp_path / "x.csv"
    r = hil_run("--imu", os.path.join(REC, "roll.csv"), "--gait", tspec, "--csv", out, "--set", "theta_S2=-70")
    assert r.returncode == 2
    assert r.stderr.strip() == "w2r-hil: --set theta_S2=-70: the device refused it as out of range; it stays -30"
    assert not out.exists()


# ------------------------------------------------------------ over the pty, as a user


@pytest.mark.slow
def test_w2r_host_set_of_a_guard_constant_changes_the_threshold(hil_serve, tmp_path, tspec):
    import re

    from test_host_helpers import run
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "roll.csv"), spec=tspec, speed=1, loop=True, link=link)
    r = run("set", link, "theta_S2", "-50", "--spec", tspec)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "theta_S2 = -50 deg"
    assert run("get", link, "theta_S2", "--spec", tspec).stdout.strip() == "theta_S2 = -50 deg"
    r = run("set", link, "theta_S2", "-70", "--spec", tspec)
    assert r.returncode == 1
    assert "outside the parameter's allowed range" in r.stderr and "it stays -50" in r.stderr
    assert run("send", link, "roll", "--spec", tspec).returncode == 0
    r = run("monitor", link, "--spec", tspec, "--plain", "--duration", 4, timeout=180)
    assert r.returncode == 0, r.stderr
    thetas = [float(m.group(1)) for m in re.finditer(r"^evt .* S1->S2 req=roll theta=(-?[0-9.]+)$", r.stdout, re.M)]
    assert len(thetas) >= 2, r.stdout[-2000:]
    assert all(-53 < t < -50 for t in thetas), thetas


from w2r.hil.pytest_plugin import hil_serve  # noqa: E402,F401  (fixture)


def test_every_parameter_set_at_once_is_read_back(tmp_path, tspec, tmodel):
    # 20 values at power-up: their readbacks overflow the device's transmit
    # buffer unless the run sends one and waits for its answer, as w2r-host set does.
    from w2r.codegen.protocol import layout_dict
    params = layout_dict(tmodel)["params"]
    assert len(params) >= 20
    sets = []
    for p in params:
        sets += ["--set", "%s=%r" % (p["name"], p["default"])]
    out = tmp_path / "x.csv"
    r = hil_run("--imu", os.path.join(REC, "roll.csv"), "--gait", tspec, "--csv", out, *sets)
    assert r.returncode == 0, r.stderr
    assert "never read the value back" not in r.stderr
    assert out.exists()

"""`w2r-design fit`: the twin's estimates fitted to a monitor log, through
the real command line, on a log the twin itself made with hidden values
(IMU noise twice the datasheet's, dropped rows, a reconnect's gap, a device
restart before it, no ground-truth columns: what a user's monitor writes)."""

import os
import random
import re

import pytest

from cli_runs import design_run, hil_run

from w2r.codegen import load_spec

HERE = os.path.dirname(os.path.abspath(__file__))
SPEC = os.path.join(os.path.dirname(HERE), "gait.yaml")
MONITOR_COLUMNS_END = "world_x_m"   # the twin's ground truth starts here
TRUTH = {"plant.no_load_rpm": 50.0, "geometry.com_mm.y": 3.0}   # the hidden robot's (fitted below)


def _spec(tmp_path, name, **values):
    """gait.yaml with values replaced where it writes them (plant: lines
    and the CoM's flow mapping)."""
    text = open(SPEC, encoding="utf-8").read()
    for old, new in values.items():
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def _monitor_log(raw, out, seed=3):
    """The twin's log as a robot's monitor would have written it."""
    lines = raw.read_text(encoding="utf-8").splitlines()
    comments = [x for x in lines if x.startswith("#")]
    rows = [x.split(",") for x in lines if not x.startswith("#")]
    head = rows[0][:rows[0].index(MONITOR_COLUMNS_END)]
    body = [r[:len(head)] for r in rows[1:]]
    r = random.Random(seed)
    kept = [b for b in body if float(b[0]) <= 0.5]       # an earlier power-up, then a restart
    for b in body:
        t = float(b[0])
        if 1.5 <= t < 1.8 or r.random() < 0.05:          # a reconnect's gap; dropped frames
            continue
        kept.append(b)
    out.write_text("\n".join(comments + [",".join(head)] + [",".join(b) for b in kept]) + "\n", encoding="utf-8")
    return out


def _s_per_rev(spec, tmp_path, seed):
    r = hil_run("--physics", "--gait", spec, "--mode", "roll@0.1", "--duration", "10", "--seed", seed,
                "--csv", tmp_path / f"held-out-{os.path.basename(str(spec))}.csv")
    assert r.returncode == 0, r.stderr
    return float(re.search(r"revolutions \(([\d.]+) s each\)", r.stdout).group(1))


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fit")
    # the owner's spec: what they know of their robot; the robot itself
    # has a slower motor and its CoM further back (the hidden values)
    user = _spec(tmp, "user.yaml", **{"com_mm: {y: 4, z: 3}": "com_mm: {y: 4, z: 2}",
                                      "  stall_torque_nm: 0.35": "  stall_torque_nm: 0.28"})
    text = user.read_text(encoding="utf-8")
    robot = tmp / "robot.yaml"
    robot.write_text(text.replace("  no_load_rpm: 60", f"  no_load_rpm: {TRUTH['plant.no_load_rpm']:g}")
                     .replace("com_mm: {y: 4, z: 2}", f"com_mm: {{y: {TRUTH['geometry.com_mm.y']:g}, z: 2}}"),
                     encoding="utf-8")
    raw = tmp / "raw.csv"
    r = hil_run("--physics", "--gait", robot, "--mode", "roll@0.1", "--duration", "4", "--seed", "5",
                "--imu-noise", "2", "--csv", raw, "--quiet")
    assert r.returncode == 0, r.stderr
    log = _monitor_log(raw, tmp / "run.csv")
    out = tmp / "fitted.yaml"
    r = design_run("fit", log, "--gait", user, "-o", out, "--trials", "40", "--seed", "1",
                   "--fit", "plant.no_load_rpm", "--fit", "geometry.com_mm.y")
    assert r.returncode == 0, r.stderr
    return {"tmp": tmp, "user": user, "robot": robot, "log": log, "out": out, "report": r.stdout}


@pytest.mark.slow
def test_fit_reads_a_monitor_log_with_a_restart_gaps_and_noise(fitted):
    rep = fitted["report"]
    assert "segment 2 of 2" in rep                      # the longer one, after the restart
    gaps = re.search(r"(\d+) gaps in t_s .* the longest ([\d.]+) s", rep)
    assert int(gaps.group(1)) >= 5 and 0.29 <= float(gaps.group(2)) <= 0.33   # the reconnect's 0.3 s
    assert "waits for the twin's homing" in rep        # roll was taken as homing ended


@pytest.mark.slow
def test_fit_brings_the_twin_to_the_log_and_writes_a_spec_that_says_where_from(fitted):
    rep = fitted["report"]
    spec_r = float(re.search(r"spec's values ([\d.]+) deg", rep).group(1))
    fit_r = float(re.search(r"fitted \(trial \d+\) ([\d.]+) deg", rep).group(1))
    # each stretch between the log's events is compared from the twin's own
    # event (fit.residual), so even the spec's values are not off by a whole
    # phase; the twin's events are read from the rows the log kept and the
    # legs' stage ends at the first state change's own time (fit_log.as_logged,
    # reference): the spec's 3.73 deg here, the fitted 0.45 (8.3x). Reading
    # the twin's events from all its rows, it was 4.02 -> 1.53 (2.6x), which
    # this bound fails
    assert fit_r < spec_r / 4, rep
    model = load_spec(str(fitted["out"]))
    entries = dict(model.parameters)
    for key in ("plant.no_load_rpm", "geometry.com_mm.y"):
        row = next(x for x in rep.splitlines() if x.startswith(key))
        value, lo, hi = map(float, re.search(r" ([\d.e+-]+) +\[([\d.e+-]+), ([\d.e+-]+)\]", row).groups())
        assert lo <= value <= hi
        # the hidden robot's value inside the interval the fit states, and
        # the interval narrower than the estimate it started from
        plo, phi = dict(load_spec(str(fitted["user"])).parameters)[key]["estimate"]
        assert lo <= TRUTH[key] <= hi, (key, TRUTH[key], lo, hi)
        assert hi - lo < phi - plo, (key, lo, hi, plo, phi)
        e = entries[key]
        assert e["estimate"][0] == pytest.approx(lo, rel=1e-3) and e["estimate"][1] == pytest.approx(hi, rel=1e-3)
        assert "w2r-design fit of run.csv (sha256 " in e["fitted"] and "segment 2" in e["fitted"]
    # the motor constant's profile likelihood (held along its estimate, the
    # CoM re-fitted at each value) stays within the noise floor at the truth
    prof = re.search(r"profile likelihood of plant\.no_load_rpm .*?\[([\d.e+-]+), ([\d.e+-]+)\];", rep)
    assert prof and float(prof.group(1)) <= TRUTH["plant.no_load_rpm"] <= float(prof.group(2)), rep
    assert re.search(r"^correlated pairs \(\|r\| >= 0.5, from the curvature\): ", rep, re.M), rep
    g = model.geometry
    assert f"{g.y_G:.4g}" in next(x for x in rep.splitlines() if x.startswith("geometry.com_mm.y"))
    # everything else is the owner's spec as it was
    assert model.plant["stall_torque_nm"] == 0.28 and g.z_G == 2


@pytest.mark.slow
def test_the_fitted_twin_predicts_a_held_out_run(fitted):
    """Another noise seed, 10 s (the fit saw 3 s): the fitted twin over its
    stated uncertainty (the best values and the four corners of the two
    fitted intervals) brackets the robot's time per revolution, and the
    median of those five predictions is within 5 % of it. A single value
    would not do: the revolution time jumps between regimes for changes the
    intervals allow (1.01 s at 50.94 rpm with CoM y 3 mm, 1.14 s at 50.94
    rpm with 2.974 mm, when this was written), so a prediction is a band."""
    tmp = fitted["tmp"]
    truth = _s_per_rev(fitted["robot"], tmp, 9)
    text = fitted["out"].read_text(encoding="utf-8")
    model = load_spec(str(fitted["out"]))
    iv = dict(model.parameters)
    (rlo, rhi), (ylo, yhi) = iv["plant.no_load_rpm"]["estimate"], iv["geometry.com_mm.y"]["estimate"]
    preds = [_s_per_rev(fitted["out"], tmp, 9)]
    for k, (rpm, y) in enumerate([(rlo, ylo), (rlo, yhi), (rhi, ylo), (rhi, yhi)]):
        t = re.sub(r"^  no_load_rpm: .*$", f"  no_load_rpm: {rpm!r}", text, count=1, flags=re.M)
        t = re.sub(r"com_mm: \{y: [^,]+,", f"com_mm: {{y: {y!r},", t, count=1)
        assert t.count(f"no_load_rpm: {rpm!r}") == 1 and t.count(f"{{y: {y!r},") == 1
        corner = tmp / f"corner{k}.yaml"
        corner.write_text(t, encoding="utf-8")
        preds.append(_s_per_rev(corner, tmp, 9))
    assert min(preds) <= truth <= max(preds), (truth, preds)
    mid = sorted(preds)[len(preds) // 2]
    # issue 25: within 5 %
    assert abs(mid - truth) / truth <= 0.05, (truth, preds)


def _bad(tmp_path, text, *extra):
    log = tmp_path / "bad.csv"
    log.write_text(text, encoding="utf-8")
    out = tmp_path / "fitted.yaml"
    r = design_run("fit", log, "--gait", SPEC, "-o", out, "--trials", "2", *extra)
    assert r.returncode == 2 and not out.exists()
    msg = r.stderr.strip()
    assert msg.startswith("w2r-design: ") and msg.count("\n") == 0, msg
    return msg


HEAD = ("t_s,seq,mode,state,body_deg,front_deg,rear_deg,front_target_deg,rear_target_deg,front_duty,rear_duty,"
        "req_mode\n")


def _rows(t0, n, mode="roll"):
    return "".join(f"{t0 + 0.01 * k:.3f},{k},{mode},S1,0,0,0,0,0,0,0,{mode}\n" for k in range(n))


def test_a_spec_that_extends_another_is_refused_before_the_fit(tmp_path):
    log = tmp_path / "run.csv"
    log.write_text(HEAD + _rows(0.0, 50), encoding="utf-8")
    out = tmp_path / "fitted.yaml"
    heavy = os.path.join(os.path.dirname(SPEC), "examples", "heavy.yaml")
    r = design_run("fit", log, "--gait", heavy, "-o", out, "--trials", "2")
    assert r.returncode == 2 and not out.exists()
    assert r.stderr.strip().count("\n") == 0
    assert f"--gait {heavy} extends " in r.stderr and "it needs a whole spec (one without extends:)" in r.stderr


def test_bad_logs_are_one_sentence_each(tmp_path):
    assert "bad.csv:1: missing column(s) rear_duty" in _bad(tmp_path, HEAD.replace(",rear_duty", "") + "0.01,1\n")
    late = _bad(tmp_path, HEAD + _rows(35.0, 300))
    assert "segment 1 begins 35.00 s after the device's power-up" in late and "bad.csv:2:" in late
    still = _bad(tmp_path, HEAD + _rows(0.03, 300, "stop"))
    assert "0.0 s in roll or walk mode" in still
    short = _bad(tmp_path, HEAD + _rows(0.03, 20, "stop") + _rows(0.23, 30))
    assert "needs at least 1 s of the robot moving" in short or "fit needs at least 50" in short
    mode = _bad(tmp_path, HEAD + _rows(0.03, 200).replace(",roll\n", ",fly\n", 1))
    assert "column req_mode: 'fly' is not a mode" in mode
    other = _bad(tmp_path, "# format: walk2roll-log 1\n# spec_hash: 0x00000001\n" + HEAD + _rows(0.03, 300))
    assert "spec hash 0x00000001" in other and "give the spec it ran" in other
    assert "no segment 3" in _bad(tmp_path, HEAD + _rows(0.03, 300), "--segment", "3")
    assert "--fit plant.leg_inertia_kgm2: the twin does not use it" in _bad(
        tmp_path, HEAD + _rows(0.03, 300), "--fit", "plant.leg_inertia_kgm2")
    assert "--fit robot.mass_kg:" in _bad(tmp_path, HEAD + _rows(0.03, 300), "--fit", "robot.mass_kg")

"""The unmodified firmware in the HIL: gait sequences on the bundled
recordings, determinism, faults, mechanical range, differential against the
reference interpreter, and the sanitizer build."""

import os
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cli_runs import hil_run
from w2r.codegen.interp import Engine, Inputs
from w2r.hil.recording import load
from w2r.hil.session import Emulator, load_model, replay

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RECORDINGS = os.path.join(ROOT, "hil", "recordings")
BUNDLED = ("upright", "walk", "roll", "rollback", "walk_to_roll")
# The stops are spring-dampers (hil/device.py PLANT_DEFAULTS): at full drive
# a leg presses about 0.3 deg into one, a little more on impact.
STOP_COMPLIANCE_DEG = 1.0


def rec_path(name):
    return os.path.join(RECORDINGS, name + ".csv")


@pytest.fixture(scope="module")
def spec():
    return load_model(None)


_RUNS = {}


def run_once(spec, name, schedule=None, faults=(), trace=False, duration=None):
    """Replay a bundled recording headless (cached per arguments)."""
    key = (name, tuple(schedule or ()), tuple(faults), trace, duration)
    if key not in _RUNS:
        model, path = spec
        recording = load(rec_path(name))
        emu = Emulator(recording, model, path, faults=faults)
        if trace:
            emu.dev.trace_gait()
        result = replay(emu, recording.modes if schedule is None else schedule,
                        duration or recording.duration_s)
        result.trace = emu.dev.gait_trace() if trace else None
        result.ranges = emu.leg_ranges()
        result.serial = emu.dev.serial_stats()
        _RUNS[key] = result
    return _RUNS[key]


def pairs(result):
    return [(a, b) for _, a, b in result.transitions]


def rows(result):
    cols = result.columns
    return [dict(zip(cols, line.split(","))) for line in result.lines]


def test_roll_goes_s1_s2_s3_once_per_revolution_without_recovery(spec):
    r = run_once(spec, "roll")
    assert pairs(r)[0] == ("STOP", "S1")
    cycle = [("S1", "S2"), ("S2", "S3"), ("S3", "S1")]
    # six revolutions; the recording then stops upright, and a robot standing
    # still in S1 for 1 s gets S1's start-up kick (R1), after the last roll
    assert pairs(r)[1:] == cycle * 6 + [("S1", "R1")]
    s3 = [t for t, _, b in r.transitions if b == "S3"]
    assert all(abs(d - 1.25) < 0.05 for d in (b - a for a, b in zip(s3, s3[1:])))
    assert r.transitions[-1][0] - r.transitions[-2][0] == pytest.approx(1.0, abs=0.02)
    last = rows(r)[-1]
    assert last["rolls"] == "6" and last["recoveries"] == "1" and last["fault"] == "none"


def test_rollback_enters_recovery_then_rolls_again(spec):
    r = run_once(spec, "rollback")
    p = pairs(r)
    first_r1 = p.index(("S1", "R1"))
    assert ("S2", "S1") in p[:first_r1], "rolling back in S2 returns to S1 first"
    assert p[first_r1 + 1] == ("R1", "S1")
    after = p[first_r1:]
    assert after.count(("S2", "S3")) == 2, "then two more revolutions"
    assert int(rows(r)[-1]["recoveries"]) >= 1


def test_walk_cycles_a_b_c(spec):
    r = run_once(spec, "walk")
    p = pairs(r)
    assert p[0] == ("STOP", "A")
    body = p[1:]
    assert body[:3] == [("A", "B"), ("B", "C"), ("C", "A")]
    assert all(b in ("A", "B", "C") for _, b in body)
    assert body.count(("C", "A")) >= 10


def test_walk_to_roll_switches_through_a(spec):
    r = run_once(spec, "walk_to_roll")
    p = pairs(r)
    switch = p.index(("A", "S1"))
    assert all(b in ("A", "B", "C") for _, b in p[1:switch])
    # three revolutions, then standing still upright: S1's start-up kick
    assert p[switch + 1:] == [("S1", "S2"), ("S2", "S3"), ("S3", "S1")] * 3 + [("S1", "R1")]
    t_switch = r.transitions[switch][0]
    assert 3.8 <= t_switch < 4.8, "A is reached within a walking cycle of the 3.8 s request"


def test_upright_in_stop_does_nothing(spec):
    # nothing but the start-up homing (gait.yaml homing: closing against the
    # stops) and the step off the stop that ends it
    r = run_once(spec, "upright")
    assert r.transitions == []
    assert r.homed_s is not None and r.homed_s < 1.0
    after = [row for row in rows(r) if float(row["t_s"]) > r.homed_s + 0.5]
    # holding: the legs stay put; what duty remains is the PID against the
    # gearbox's stiction (a few PWM steps), never a push
    for leg in ("front", "rear"):
        angles = [float(row[f"{leg}_deg"]) for row in after]
        assert max(angles) - min(angles) < 0.2
        assert max(abs(float(row[f"{leg}_duty"])) for row in after) < spec[0].stall_effort


@pytest.mark.parametrize("name", BUNDLED)
def test_legs_stay_in_the_mechanical_range_and_the_link_is_clean(spec, name):
    r = run_once(spec, name)
    lo, hi = spec[0].legs[0].range_deg
    for leg, (mn, mx) in r.ranges.items():
        assert lo - STOP_COMPLIANCE_DEG <= mn and mx <= hi + STOP_COMPLIANCE_DEG, (leg, mn, mx)
    assert r.serial["tx_overflows"] == 0, "the firmware never writes more than the TX ring holds"
    assert r.link.crc_errors == 0 and r.link.lost == 0
    assert r.identify is not None and r.identify["spec_hash"] == spec[0].spec_hash
    # Telemetry at the spec's 100 Hz, back to back.
    ts = [float(row["t_s"]) for row in rows(r)]
    assert len(ts) == pytest.approx(100 * load(rec_path(name)).duration_s, abs=3)


def test_run_is_byte_identical_across_runs(tmp_path):
    outs = []
    for i in range(2):
        csv = tmp_path / ("out%d.csv" % i)
        r = hil_run("--imu", rec_path("rollback"), "--csv", csv, "--serial-noise", "0.002")
        assert r.returncode == 0, r.stderr
        outs.append((csv.read_bytes(), r.stdout.replace(str(csv), "OUT")))
    assert outs[0] == outs[1]
    assert outs[0][0].count(b"\n") > 500  # ~13 % of frames lost to the noise


def test_serial_noise_is_survived_and_counted(tmp_path):
    csv = tmp_path / "noisy.csv"
    r = hil_run("--imu", rec_path("roll"), "--csv", csv, "--serial-noise", "0.001")
    assert r.returncode == 0, r.stderr
    stdout = r.stdout
    summary = stdout.strip().splitlines()[-1]
    crc = int(summary.split("link: ")[1].split(" crc")[0])
    assert crc > 0, "corrupted frames are detected by the CRC"
    assert summary.count("S2   -> S3") == 0  # (the summary line itself)
    assert stdout.count("S2   -> S3") >= 5, "the host still sees the rolling events"


def fault_rows(r, fault):
    """Rows reporting the fault; every faulted run also keeps the legs in range."""
    lo, hi = -10.0, 45.0
    for leg, (mn, mx) in r.ranges.items():
        assert lo - STOP_COMPLIANCE_DEG <= mn and mx <= hi + STOP_COMPLIANCE_DEG, (leg, mn, mx)
    return [row for row in rows(r) if row["fault"] == fault]


def test_fault_imu_absent_keeps_motors_off(spec):
    r = run_once(spec, "roll", faults=[("imu-absent", None, None)])
    all_rows = rows(r)
    assert all(row["fault"] == "imu_absent" for row in all_rows)
    assert all(row["front_duty"] == row["rear_duty"] == "0.0000" for row in all_rows)
    assert r.ranges["front"] == (0.0, 0.0) and r.ranges["rear"] == (0.0, 0.0)


def test_fault_imu_freeze_trips_timeout_and_zeroes_duty(spec):
    freeze, timeout = 2.0, spec[0].imu.timeout_s
    r = run_once(spec, "roll", faults=[("imu-freeze", None, freeze)])
    faulted = fault_rows(r, "imu_timeout")
    assert faulted, "the firmware reports the IMU time-out"
    first = float(faulted[0]["t_s"])
    # Bound: the time-out, plus one inner-loop tick and one telemetry period.
    assert freeze + timeout <= first + 0.01 <= freeze + timeout + 0.001 + 0.01 + 0.01
    assert all(row["front_duty"] == row["rear_duty"] == "0.0000" for row in faulted)
    assert all(row["state"] == "STOP" for row in faulted)


def test_fault_encoder_stuck_trips_stall_and_zeroes_duty(spec):
    stuck, stall = 2.0, spec[0].stall_s
    r = run_once(spec, "roll", faults=[("encoder-stuck", "front", stuck)])
    faulted = fault_rows(r, "stall_front")
    assert faulted
    first = float(faulted[0]["t_s"])
    # The stall needs the duty saturated for stall_s, or (the target having
    # changed) MIN_DRIVE x stall_effort_s of duty-seconds at or above
    # MIN_DRIVE: at the clamp that is sooner; either starts at the next
    # target change after the encoder stops (within one revolution).
    from w2r.codegen.validate import MIN_DRIVE
    model = spec[0]
    soonest = min(stall, MIN_DRIVE * model.stall_effort_s / model.pids[0].output_limit)
    assert stuck + soonest <= first + 0.01 <= stuck + 1.25 + stall + 0.02
    assert all(row["front_duty"] == row["rear_duty"] == "0.0000" for row in faulted)


def test_fault_encoder_stuck_rear_trips_despite_short_saturations(spec):
    # The rear leg saturates only while S3 opens it (~0.4 s, under stall_s);
    # saturated time adds up across revolutions until the encoder moves, so a
    # dead rear encoder still trips within a few revolutions.
    stuck, stall = 2.0, spec[0].stall_s
    r = run_once(spec, "roll", faults=[("encoder-stuck", "rear", stuck)])
    faulted = fault_rows(r, "stall_rear")
    assert faulted, "a dead rear encoder is reported"
    first = float(faulted[0]["t_s"])
    from w2r.codegen.validate import MIN_DRIVE
    model = spec[0]
    soonest = min(stall, MIN_DRIVE * model.stall_effort_s / model.pids[1].output_limit)
    assert stuck + soonest <= first + 0.01 <= stuck + 3 * 1.25 + 0.02
    assert all(row["front_duty"] == row["rear_duty"] == "0.0000" for row in faulted)
    assert all(row["state"] == "STOP" for row in faulted)


# ------------------------------------------------------------ differential


def interp_agrees(model, states, trace):
    """Replay the firmware's per-step signals through the reference
    interpreter: same state before and after, step for step."""
    first = trace[0]
    eng = Engine(model, first["now_ms"] - first["t_state"])
    eng.state = model.state(states[first["state_before"]])
    for i, step in enumerate(trace):
        assert eng.state.name == states[step["state_before"]], "step %d" % i
        eng.step(Inputs(step["now_ms"], step["theta_G"], step["omega_G"], step["leg_deg"][0],
                        step["leg_deg"][1], bool(step["reached"][0]), bool(step["reached"][1]),
                        step["mode"]))
        assert eng.state.name == states[step["state_after"]], "step %d at %d ms" % (i, step["now_ms"])
    return len(trace)


@pytest.mark.parametrize("name", BUNDLED)
def test_interpreter_and_firmware_agree_on_bundled_recordings(spec, name):
    model = spec[0]
    r = run_once(spec, name, trace=True)
    states = list(model.state_names)
    n = interp_agrees(model, states, r.trace)
    rec = load(rec_path(name))
    # The chip samples from the end of its boot (hil/native/lsm6ds3.h BOOT_US, 20 ms).
    assert n == pytest.approx((rec.duration_s - 0.020) * model.imu.odr_hz, abs=3), "one step per IMU sample"
    # Every transition the engine took is the event the host saw, in order.
    taken = [(states[s["state_before"]], states[s["state_after"]]) for s in r.trace
             if s["state_before"] != s["state_after"]]
    assert taken == pairs(r)


@pytest.fixture(scope="module")
def engine_device(spec):
    model, path = spec
    return Emulator(load(rec_path("upright")), model, path).dev


signal = st.tuples(
    st.integers(1, 60),                      # ms since the previous step
    st.integers(-18000 + 1, 18000),          # theta_G, centidegrees
    st.integers(-60000, 60000),              # omega_G, cdeg/s
    st.integers(-1500, 5000), st.integers(-1500, 5000),   # leg angles
    st.booleans(), st.booleans(),            # reached
    st.sampled_from([0, 1, 2]),              # requested mode
)


@pytest.mark.slow
@settings(max_examples=250, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seq=st.lists(signal, min_size=1, max_size=120), start=st.integers(0, 5000))
def test_interpreter_and_native_engine_agree_on_random_signals(spec, engine_device, seq, start):
    model = spec[0]
    dev = engine_device
    dev.gait_reset(start)
    eng = Engine(model, start)
    states = list(model.state_names)
    now = start
    for dt, theta, omega, front, rear, fr, rr, mode in seq:
        now += dt
        before, after, _ = dev.gait_step(now, theta, omega, (front, rear), (fr, rr), mode)
        assert states[before] == eng.state.name
        eng.step(Inputs(now, theta, omega, front, rear, fr, rr, mode))
        assert states[after] == eng.state.name


# ------------------------------------------------------------ sanitizer


@pytest.mark.slow
@pytest.mark.parametrize("flag, ctype, report", [
    ("sk_oob", "c_uint8", "AddressSanitizer: global-buffer-overflow"),
    ("sk_ub", "c_int32", "runtime error: signed integer overflow"),
])
def test_sanitizer_build_does_report_a_bug(tmp_path, flag, ctype, report):
    """The sanitizer test below is only worth something if a report fails
    the run: the self-test sketch's deliberate out-of-bounds write must."""
    from w2r.hil import build as hilbuild
    script = tmp_path / "oob.py"
    script.write_text(
        "import ctypes, sys\n"
        "from w2r.codegen import load_spec\n"
        "from w2r.hil import build\n"
        "from w2r.hil.device import Device, config_from_spec\n"
        "from w2r.hil.recording import load\n"
        "dev = Device(load(sys.argv[1]), config_from_spec(load_spec(sys.argv[2])),\n"
        "             str(build.build('asan', sketch=True)))\n"
        "dev.setup()\n"
        "ctypes.%s.in_dll(dev.lib, '%s').value = 1\n"
        "dev.run_until(dev.now_us / 1e6 + 0.01)\n" % (ctype, flag))  # setup() waited for the IMU's boot
    r = subprocess.run([sys.executable, str(script), rec_path("upright"), os.path.join(ROOT, "gait.yaml")],
                       capture_output=True, text=True, env=hilbuild.sanitizer_env(), timeout=600)
    assert r.returncode != 0
    assert report in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", BUNDLED)
def test_sanitizer_build_runs_bundled_recordings_clean(tmp_path, name):
    csv = tmp_path / "asan.csv"
    env = dict(os.environ)
    r = subprocess.run([sys.executable, "-m", "w2r.hil.cli", "run", "--sanitize", "--imu", rec_path(name),
                        "--csv", str(csv), "--quiet"], capture_output=True, text=True, env=env, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr
    # Same firmware, same inputs: the sanitized build says exactly the same.
    plain = tmp_path / "plain.csv"
    assert hil_run("--imu", rec_path(name), "--csv", plain, "--quiet").returncode == 0
    assert csv.read_bytes() == plain.read_bytes()

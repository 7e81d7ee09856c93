"""The physics twin through the real command line: `w2r-hil run --physics`
(deterministic, ground truth in the CSV, the summary, faults, a too-weak
motor's recoveries, the 8 mm step, the IMU columns replayed open loop) and `w2r-hil serve --physics` driven by `w2r-host send`."""

import contextlib
import io
import os

import pytest

from cli_runs import hil_run, rows

from w2r.hil.device import TRUTH_COLUMNS
from w2r.hil.pytest_plugin import hil_serve  # noqa: F401  (fixture)

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SPEC = os.path.join(ROOT, "gait.yaml")
RECOVERY = ("R1", "R2", "R3", "R4")


def transitions(stdout):
    return [line.split()[2::2] for line in stdout.splitlines() if "->" in line]


@pytest.fixture(scope="module")
def roll_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("roll")
    out = []
    for k in range(2):
        r = hil_run("--physics", "--gait", SPEC, "--mode", "roll", "--duration", "4",
                    "--csv", d / ("roll%d.csv" % k), "--film", d / "film.png")
        assert r.returncode == 0, r.stderr
        out.append(r)
    return d, out


def test_physics_run_is_deterministic_with_ground_truth_and_summary(roll_run):
    d, (a, b) = roll_run
    assert (d / "roll0.csv").read_bytes() == (d / "roll1.csv").read_bytes()
    assert a.stdout == b.stdout.replace("roll1.csv", "roll0.csv")
    data = rows(d / "roll0.csv")
    assert len(data) > 390 and list(data[0])[-len(TRUTH_COLUMNS):] == list(TRUTH_COLUMNS)
    # The firmware moved the robot: it left the start and drew power.
    assert transitions(a.stdout)[0] == ["STOP", "S1"]
    x = [float(r["world_x_m"]) for r in data]
    assert max(abs(v - x[0]) for v in x) > 0.01
    # The default gait rolls: a whole revolution within the 4 s.
    assert min(float(r["world_pitch_deg"]) for r in data) < -360
    assert max(float(r["power_w"]) for r in data) > 0.5
    # The firmware's body angle follows the true one (estimator on the
    # twin's IMU through the LSM6DS3 model), away from the +-180 wrap.
    err = [abs(float(r["body_deg"]) - float(r["world_pitch_deg"])) for r in data
           if abs(float(r["world_pitch_deg"])) < 150]
    # 4.7 deg before issue 10's estimator and IMU start-up changes, 5.8
    # after (of which the start: one accelerometer sample during homing's
    # first kick seeds the angle, with the gyro's turn-on samples unused);
    # a broken estimator is off by tens of degrees. 6.5 before the board's
    # timing and sensing came in (issue 25, item 6); loop()'s compute time
    # adds 0.6 and the LSM6DS3's group delay (a 4.8 ms period, ~2.4 deg at
    # rolling speed), the play and the sag 1.4 more: 8.5.
    assert sorted(err)[len(err) // 2] < 9.0
    summary = [line for line in a.stdout.splitlines() if line.startswith("twin: ")]
    assert len(summary) == 3
    assert "m/s" in summary[0] and "body lengths/s" in summary[0]
    assert "revolutions" in summary[1] and "recoveries" in summary[1]
    assert "CoT" in summary[2] and "eq. (5)" in summary[2]
    png = (d / "film.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def transition_times(stdout):
    return [float(line.split()[0]) for line in stdout.splitlines() if "->" in line]


@pytest.mark.parametrize("mode", ["walk", "roll"])
def test_twin_imu_columns_replay_to_the_same_states(tmp_path, mode):
    # The IMU columns of a twin log, replayed open loop (`run --imu`), give
    # the firmware the same state sequence: the twin's IMU stream is a
    # recording like any other. A row at t = 0 keeps the log's clock (the
    # loader counts from the first sample).
    twin = tmp_path / "twin.csv"
    r = hil_run("--physics", "--mode", mode, "--duration", "5", "--csv", twin)
    assert r.returncode == 0, r.stderr
    data = rows(twin)
    cols = ["t_s", "ax_g", "ay_g", "az_g", "gx_dps", "gy_dps", "gz_dps"]
    rec = tmp_path / "rec.csv"
    with open(rec, "w") as f:
        f.write("# modes: %s@0\n" % mode + ",".join(cols) + "\n")
        f.write(",".join(["0.000"] + [data[0][c] for c in cols[1:]]) + "\n")
        f.writelines(",".join(row[c] for c in cols) + "\n" for row in data)
    rp = hil_run("--imu", rec, "--csv", tmp_path / "replayed.csv")
    assert rp.returncode == 0, rp.stderr
    # The same states in the same order; the replay's legs carry no load
    # (the replay plant), so they home and reach their targets sooner and it
    # gets further in the same time: compare the common length.
    seq, replayed = transitions(r.stdout), transitions(rp.stdout)
    n = min(len(seq), len(replayed))
    assert n >= 12 and replayed[:n] == seq[:n]
    if mode == "roll":
        # Past homing (0.1 s sooner unloaded), the rolling guards read only
        # the body angle, its rate and the time in state, so each transition
        # comes at the twin's time give or take the IMU's resampling from the
        # 100 Hz log (a few ms).
        t, tp = transition_times(r.stdout)[1:n], transition_times(rp.stdout)[1:n]
        assert max(abs(a - b) for a, b in zip(t, tp)) < 0.05, list(zip(t, tp))


def test_too_weak_motor_ends_in_recovery(tmp_path):
    # plant.stall_torque_nm at 0.13 N m (under 40 % of the default): the
    # legs still move, but the robot never builds the momentum to carry it
    # over its back (theta_G about +130 with the legs closed), so each
    # revolution ends in the spec's recovery states, R3 / R4 (rear leg open,
    # then closed past nominal) getting it off its back, R1 kicking it on.
    # (At 0.08 N m the homing push is too weak to move the loaded front leg;
    # docs/twin.md.)
    text = open(SPEC).read().replace("stall_torque_nm: 0.35", "stall_torque_nm: 0.13")
    assert "stall_torque_nm: 0.13" in text
    spec = tmp_path / "weak.yaml"
    spec.write_text(text)
    # 20 s: R3 now waits for the robot to rest on its back (t_S1_rest), so a
    # revolution of the weak robot takes longer; on this tree it got 0.15 m
    # in 10 s (0.22 m with the earlier trigger, over 0.3 m before the TCB PWM
    # fix) and 1.21 m in 20 s.
    r = hil_run("--physics", "--gait", spec, "--mode", "roll", "--duration", "20", "--csv", tmp_path / "w.csv")
    assert r.returncode == 0, r.stderr
    states = [b for _, b in transitions(r.stdout)]
    assert sum(s in RECOVERY for s in states) >= 3, states
    assert "R3" in states and "R4" in states, "the on-its-back recovery"
    # Recovery after recovery to the end: it never settles into the
    # recovery-free S1 -> S2 -> S3 cycle the default motor rolls.
    late = [b for t, b in zip(transition_times(r.stdout), states) if t > 14.0]
    assert any(s in RECOVERY for s in late), states
    data = rows(tmp_path / "w.csv")
    assert int(data[-1]["recoveries"]) >= 3
    assert all(row["fault"] == "none" for row in data)
    # and it does not lie on its back for good: it still gets somewhere
    assert float(data[-1]["world_x_m"]) - float(data[0]["world_x_m"]) > 0.3


def test_at_an_8mm_step_the_robot_keeps_trying_without_a_fault(tmp_path):
    # Section V.E: the paper's robot rolls over obstacles up to 8 mm. In the
    # twin the outcome is chaotic: over noise seeds and step positions the
    # default gait crosses 8 mm in about a third of the runs (docs/twin.md,
    # "Terrain"), so no single run's outcome is pinned here. What holds in
    # every run: no fault, it crosses or the recovery states act at the step, and the
    # robot is never driven back behind its start (R3 fires only once the
    # robot rests on its back, so it no longer pushes a robot that rolls
    # backward further back).
    out = tmp_path / "step.csv"
    r = hil_run("--physics", "--mode", "roll", "--step-mm", "8@0.5", "--duration", "10", "--csv", out)
    assert r.returncode == 0, r.stderr
    data = rows(out)
    assert all(row["fault"] == "none" for row in data)
    x = [float(row["world_x_m"]) for row in data]
    assert max(x) > 0.35, "it reaches the step"
    assert min(x) > -0.1, "never pushed back behind the start (the first R3 sent some 0.7 m back)"
    crossed = x[-1] > 0.5 + 0.1
    # keeps trying: a recovery (R1's kick, or R3 / R4 off its back) once at the step
    at_step = next(i for i, v in enumerate(x) if v > 0.35)
    tried = {row["state"] for row in data[at_step:]} & {"R1", "R3", "R4"}
    assert crossed or tried, "crosses, or keeps trying"


@pytest.mark.parametrize("mode, fault, code, duration", [
    ("walk", "encoder-stuck:front@2", "stall_front", 30),  # faults with the legs open: rocks a while
    ("walk", "imu-freeze@2", "imu_timeout", 8),
    ("roll", "imu-freeze@2", "imu_timeout", 30),
])
def test_fault_stops_motors_and_the_robot_comes_to_rest(tmp_path, mode, fault, code, duration):
    # The firmware's safety supervisor sees the fault in the twin as on the
    # robot (a stuck encoder under a saturated PID: stall; no new IMU
    # sample: timeout), turns the motors off and the robot settles. A robot
    # that faults mid-roll rocks on its curved legs for a while (the model
    # has no rolling resistance), hence the longer run.
    out = tmp_path / "f.csv"
    r = hil_run("--physics", "--mode", mode, "--duration", duration, "--fault", fault, "--csv", out)
    assert r.returncode == 0, r.stderr
    data = rows(out)
    faulted = [row for row in data if row["fault"] != "none"]
    # Fault at 2 s; the stall watch needs safety.stall_effort_s (1 s) of
    # effort without motion, which starts at the leg's next move.
    assert faulted and faulted[0]["fault"] == code and float(faulted[0]["t_s"]) < 4.0
    after = data[data.index(faulted[0]) + 5:]
    assert all(row["fault"] == code for row in after)
    assert all(float(row["front_duty"]) == 0 and float(row["rear_duty"]) == 0 for row in after)
    assert all(float(row["power_w"]) == 0 for row in after)
    last = data[-100:]  # the last second: at rest
    for col, tol in (("world_x_m", 0.0005), ("world_z_m", 0.0005), ("world_pitch_deg", 0.2)):
        v = [float(row[col]) for row in last]
        assert max(v) - min(v) < tol, col
    # Legs within the mechanical range all run (printed by the run), with
    # the stops' soft-constraint give.
    line = next(line for line in r.stdout.splitlines() if line.startswith("w2r-hil run:"))
    for part in line.split("legs ")[1].split(", "):
        lo, hi = (float(v) for v in part.split()[1].split(".."))
        assert -11.0 <= lo and hi <= 46.0, line


@pytest.mark.parametrize("argv, needle", [
    (["--friction", "-1"], "--friction"),
    (["--step-mm", "10"], "--step-mm"),
    (["--film", "x.bmp"], "--film"),
    (["--film", "x.png", "--film-speed", "2"], "--film-speed"),
    (["--imu", "hil/recordings/roll.csv"], "--imu"),
])
def test_bad_physics_options_are_one_sentence_exit_2(tmp_path, argv, needle):
    out = tmp_path / "o.csv"
    r = hil_run("--physics", "--mode", "roll", "--csv", out, *argv)
    assert r.returncode == 2
    assert needle in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_world_options_need_physics(tmp_path):
    r = hil_run("--imu", os.path.join(ROOT, "hil", "recordings", "roll.csv"), "--friction", "0.3",
                "--csv", tmp_path / "o.csv")
    assert r.returncode == 2 and r.stderr.strip() == "w2r-hil: --friction needs --physics"


@pytest.mark.slow
def test_serve_physics_driven_by_w2r_host_send(hil_serve, tmp_path):
    from w2r.host.cli import main as host_main
    link = tmp_path / "ttyTWIN"
    dev = hil_serve(None, speed=2, link=link)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        assert host_main(["send", str(link), "roll", "--spec", SPEC, "--timeout", "20"]) == 0, err.getvalue()
        log = tmp_path / "mon.csv"
        code = host_main(["monitor", str(link), "--spec", SPEC, "--plain", "--duration", "3", "--csv", str(log)])
    assert code == 0, err.getvalue()
    data = rows(log)
    assert {row["mode"] for row in data} == {"roll"}
    assert any(row["state"] != "STOP" for row in data)
    # the twin answers the legs: the body angle moves (a recording would too,
    # but there is none here)
    body = [float(row["body_deg"]) for row in data]
    assert max(body) - min(body) > 10
    assert dev.stop() == 0, dev.stderr

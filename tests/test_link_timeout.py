"""The optional link watchdog (safety.link_timeout_s), through the real CLIs:
`w2r-hil run` with `--fault link-lost@T` (host bytes dropped from T) stops
the robot within the timeout; heartbeats keep it going; with the default
(off) a silent link changes nothing; and `w2r-hil serve` + `w2r-host monitor`
(which sends the heartbeats) on the emulated serial device."""
import os
import subprocess
import sys

import pytest

from cli_runs import hil_run, rows

from w2r.hil.pytest_plugin import hil_serve  # noqa: F401  (fixture)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GAIT = os.path.join(ROOT, "gait.yaml")
UPRIGHT = os.path.join(ROOT, "hil", "recordings", "upright.csv")
TIMEOUT_S = 1.0
T_LOST = 3.0
WALK = ("A", "B", "C")


def with_watchdog(default_text, initial="stop"):
    text = default_text.replace("  stall_effort_s: 1.0\n", "  stall_effort_s: 1.0\n  link_timeout_s: %g\n" % TIMEOUT_S, 1)
    assert "link_timeout_s" in text, "gait.yaml's safety section changed; update this test's insertion point"
    return text.replace("  initial: stop ", "  initial: %s " % initial, 1)


@pytest.fixture(scope="module")
def watchdog_spec(tmp_path_factory):
    with open(GAIT, encoding="utf-8") as f:
        text = f.read()
    d = tmp_path_factory.mktemp("watchdog")
    (d / "gait.yaml").write_text(with_watchdog(text))
    (d / "untethered.yaml").write_text(with_watchdog(text, initial="walk"))
    return d


def first(data, pred):
    return next((r for r in data if pred(r)), None)


@pytest.mark.slow
def test_lost_link_stops_the_robot_within_the_timeout(watchdog_spec, tmp_path):
    out = tmp_path / "lost.csv"
    r = hil_run("--imu", UPRIGHT, "--gait", watchdog_spec / "gait.yaml", "--mode", "walk",
                "--fault", "link-lost@%g" % T_LOST, "--duration", "6", "--csv", out)
    assert r.returncode == 0, r.stderr
    data = rows(out)
    before = [x for x in data if float(x["t_s"]) < T_LOST]
    assert all(x["fault"] == "none" for x in before)
    assert {x["state"] for x in before} & set(WALK), "the robot should walk before the link is lost"
    hit = first(data, lambda x: x["fault"] != "none")
    assert hit is not None and hit["fault"] == "link_lost"
    # The last heartbeat came at most a quarter of the timeout before T; the
    # device trips within the timeout of it (one telemetry period to show it).
    t = float(hit["t_s"])
    assert T_LOST + TIMEOUT_S * 0.75 - 0.01 <= t <= T_LOST + TIMEOUT_S + 0.02, t
    after = [x for x in data if float(x["t_s"]) >= t]
    assert all(x["fault"] == "link_lost" and x["state"] == "STOP" for x in after)
    assert all(float(x["front_duty"]) == 0 and float(x["rear_duty"]) == 0 for x in after)


@pytest.mark.slow
def test_heartbeats_keep_a_watched_robot_going(watchdog_spec, tmp_path):
    out = tmp_path / "alive.csv"
    r = hil_run("--imu", UPRIGHT, "--gait", watchdog_spec / "gait.yaml", "--mode", "walk",
                "--duration", "6", "--csv", out)
    assert r.returncode == 0, r.stderr
    data = rows(out)
    assert all(x["fault"] == "none" for x in data)
    assert int(data[-1]["steps"]) >= 4


@pytest.mark.slow
def test_a_robot_that_never_heard_a_host_runs_on(watchdog_spec, tmp_path):
    # The watchdog arms at the first host frame: a link cut from power-up
    # (nobody there) leaves an untethered robot walking.
    out = tmp_path / "alone.csv"
    r = hil_run("--imu", UPRIGHT, "--gait", watchdog_spec / "untethered.yaml", "--fault", "link-lost@0",
                "--duration", "5", "--csv", out)
    assert r.returncode == 0, r.stderr
    data = rows(out)
    assert all(x["fault"] == "none" for x in data)
    assert int(data[-1]["steps"]) >= 4 and data[-1]["req_mode"] == "walk"


def test_default_spec_ignores_a_silent_link(tmp_path):
    # Off by default: the robot never hears the stop sent after the link
    # went silent, and nothing else differs from a run that never sent it.
    quiet, lost = tmp_path / "quiet.csv", tmp_path / "lost.csv"
    a = hil_run("--imu", UPRIGHT, "--gait", GAIT, "--mode", "walk", "--duration", "6", "--csv", quiet)
    b = hil_run("--imu", UPRIGHT, "--gait", GAIT, "--mode", "walk", "--mode", "stop@4",
                "--fault", "link-lost@2", "--duration", "6", "--csv", lost)
    assert a.returncode == 0 and b.returncode == 0, a.stderr + b.stderr
    assert quiet.read_bytes() == lost.read_bytes()
    data = rows(lost)
    assert all(x["fault"] == "none" for x in data)
    assert data[-1]["req_mode"] == "walk" and data[-1]["state"] in WALK


def test_link_lost_is_a_known_fault_name():
    r = hil_run("--imu", UPRIGHT, "--fault", "link-gone@1", "--csv", "/nonexistent/x.csv")
    assert r.returncode == 2
    assert "link-lost@SECONDS" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_monitor_heartbeats_then_lost_link_on_the_emulated_device(watchdog_spec, tmp_path, hil_serve):
    # The robot starts walking on its own (modes.initial walk); the monitor's
    # first frame arms the watchdog and its heartbeats (a quarter of the
    # timeout) keep it going until the emulated link drops the host's bytes.
    spec = watchdog_spec / "untethered.yaml"
    t_lost = 5.0
    dev = hil_serve(UPRIGHT, spec=spec, loop=True, extra=("--fault", "link-lost@%g" % t_lost))
    log, snap = tmp_path / "mon.csv", tmp_path / "view.txt"
    env = dict(os.environ, COLUMNS="80", LINES="24")
    r = subprocess.run([sys.executable, "-m", "w2r.host.cli", "monitor", dev.port, "--spec", str(spec), "--plain",
                        "--duration", "8", "--csv", str(log), "--snapshot", str(snap)],
                       capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr
    view = snap.read_text()
    assert "wd 1 s" in view and "link_lost" in view, view
    assert dev.stop() == 0, dev.stderr
    data = rows(log)
    assert data, r.stderr
    before = [x for x in data if float(x["t_s"]) < t_lost]
    assert before and all(x["fault"] == "none" for x in before)
    assert {x["state"] for x in before} & set(WALK)
    hit = first(data, lambda x: x["fault"] != "none")
    assert hit is not None and hit["fault"] == "link_lost", r.stderr
    # the watchdog measures from the last frame that arrived, which was before T
    assert float(hit["t_s"]) <= t_lost + TIMEOUT_S + 0.02
    after = [x for x in data if float(x["t_s"]) >= float(hit["t_s"])]
    assert all(float(x["front_duty"]) == 0 and float(x["rear_duty"]) == 0 for x in after)

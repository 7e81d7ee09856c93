"""The monitor owns the port and the other verbs go through it (issue 22):
with `w2r-host monitor PORT` running, `send`, `get` and `set` on the same
PORT reach the emulated robot through the monitor's socket and print what
they print on the port itself; the monitor shows each in its event line; a
second monitor joins as a viewer and takes the port over when the first
quits; a killed monitor's socket is found stale and removed; the live
view's command line sets and reads parameters, with Tab completion.

All through the real CLIs against the real firmware (`w2r-hil serve` on a
pty); waits are generous polls, the assertions are about what was printed
and what the device holds, never about wall time."""
import os
import signal
import stat
import time

import pytest

from test_host_helpers import ROOT, SPEC, Terminal, csv_rows, read_csv, run, start, wait_for
from w2r.hil.pytest_plugin import hil_serve  # noqa: F401  (fixture)
from w2r.host.cmdline import complete
from w2r.host.relay import socket_path

UPRIGHT = os.path.join(ROOT, "hil", "recordings", "upright.csv")
SPEED = 4


def same(a, b):
    return (a.returncode, a.stdout, a.stderr) == (b.returncode, b.stdout, b.stderr)


def owner(link, tmp_path, name="owner"):
    csv_path = tmp_path / f"{name}.csv"
    mon = start("monitor", link, "--spec", SPEC, "--plain", "--csv", csv_path, "--duration", 600)
    wait_for(lambda: csv_rows(csv_path) >= 20, timeout=120, what=f"rows logged by the {name} monitor")
    return mon, csv_path


def stop(mon):
    if mon.poll() is None:
        mon.send_signal(signal.SIGINT)
    try:
        return mon.communicate(timeout=30)
    finally:
        if mon.poll() is None:
            mon.kill()


@pytest.mark.slow
def test_send_get_set_go_through_the_running_monitor(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(UPRIGHT, speed=SPEED, loop=True, link=link)
    cmds = (("set", link, "pid.front.kp", "0.2"), ("get", link, "pid.front.kp"),
            ("set", link, "pid.front.kp", "3"), ("send", link, "walk"), ("send", link, "stop"))
    wait_for(lambda: run("get", link, "pid.front.kp", "--spec", SPEC).returncode == 0, timeout=60,
             what="the device answering")
    direct = [run(*c, "--spec", SPEC) for c in cmds]
    assert [r.returncode for r in direct] == [0, 0, 1, 0, 0], [r.stderr for r in direct]
    mon, _ = owner(link, tmp_path)
    try:
        sock = socket_path(link)
        st, dst = os.stat(sock), os.stat(os.path.dirname(sock))
        assert stat.S_ISSOCK(st.st_mode) and stat.S_IMODE(st.st_mode) == 0o600
        assert stat.S_IMODE(dst.st_mode) == 0o700 and st.st_uid == os.getuid()
        # the port is the monitor's, yet every command works and prints the same
        relayed = [run(*c, "--spec", SPEC) for c in cmds]
        for c, a, b in zip(cmds, direct, relayed):
            assert same(a, b), (c, a, b)
        assert relayed[1].stdout == "pid.front.kp = 0.2 1/deg\n"
        assert "rejected set pid.front.kp = 3" in relayed[2].stderr
    finally:
        out, err = stop(mon)
    assert mon.returncode == 130, err
    cmd = [ln for ln in out.splitlines() if ln.startswith("cmd ")]
    for text in ("cmd set pid.front.kp 0.2 (w2r-host pid", "cmd set pid.front.kp 0.2: pid.front.kp = 0.2 1/deg",
                 "cmd get pid.front.kp: pid.front.kp = 0.2 1/deg", "cmd send walk: ok", "cmd send stop: ok",
                 "cmd set pid.front.kp 3: out_of_range, pid.front.kp = 0.2 1/deg"):
        assert any(ln.startswith(text) for ln in cmd), (text, cmd)
    assert not os.path.exists(sock), "the monitor leaves no socket behind"


@pytest.mark.slow
def test_a_second_monitor_joins_as_a_viewer_and_takes_over(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(UPRIGHT, speed=SPEED, loop=True, link=link)
    first, first_csv = owner(link, tmp_path)
    second = None
    try:
        second, second_csv = owner(link, tmp_path, name="viewer")
        # the viewer decodes the frames the owner relays: same rows, same layout
        h1, _ = read_csv(first_csv)
        h2, _ = read_csv(second_csv)
        assert h1 == h2
        out1, err1 = stop(first)
        assert first.returncode == 130, err1
        assert "cmd viewer joined" in out1
        # the owner is gone: the viewer opens the port itself and goes on logging
        n = csv_rows(second_csv)
        wait_for(lambda: csv_rows(second_csv) >= n + 100, timeout=60, what="rows after the owner quit")
        r = run("send", link, "walk", "--spec", SPEC)      # now through the viewer turned owner
        assert r.returncode == 0 and r.stdout == f"walk: acknowledged by {link}\n", r.stderr
        out2, err2 = stop(second)
    finally:
        stop(first)
        if second is not None:
            stop(second)
    assert second.returncode == 130, err2
    assert "link up: reconnected" in out2 and "cmd send walk: ok" in out2
    assert "Traceback" not in err1 + err2


def test_a_killed_monitors_socket_is_removed(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(UPRIGHT, speed=SPEED, loop=True, link=link)
    mon, _ = owner(link, tmp_path)
    sock = socket_path(link)
    assert os.path.exists(sock)
    mon.proc.send_signal(signal.SIGKILL)
    mon.proc.wait()
    assert os.path.exists(sock), "a killed monitor cannot tidy up"
    r = run("get", link, "pid.front.kp", "--spec", SPEC)
    assert r.returncode == 0 and r.stdout == "pid.front.kp = 0.16 1/deg\n", r.stderr
    assert not os.path.exists(sock)


def test_tab_completion_of_commands_and_parameter_names():
    names = ["pid.front.kp", "pid.front.kd", "pid.rear.kp", "imu.alpha"]
    assert complete("se", names) == ("set ", [])
    assert complete("set pid.f", names) == ("set pid.front.k", ["pid.front.kp", "pid.front.kd"])
    assert complete("get pid.r", names) == ("get pid.rear.kp", [])
    assert complete("get zz", names) == ("get zz", [])
    assert complete("set pid.front.kp 0", names) == ("set pid.front.kp 0", [])
    line, cands = complete("", names)
    assert line == "" and "set" in cands and "clear-fault" in cands


@pytest.mark.slow
def test_the_live_views_command_line(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(UPRIGHT, speed=SPEED, loop=True, link=link)
    term = Terminal(["monitor", link, "--spec", SPEC, "--duration", "300"], err_path=tmp_path / "err.txt")
    try:
        term.wait(": command", timeout=120)   # the live view with its key help
        term.send(":set pid.front.kp 0.3\r")
        term.wait("set pid.front.kp 0.3: pid.front.kp = 0.3 1/deg")
        # the device holds it: a get from another process, through this monitor
        r = run("get", link, "pid.front.kp", "--spec", SPEC)
        assert r.returncode == 0 and r.stdout == "pid.front.kp = 0.3 1/deg\n", r.stderr
        term.wait("get pid.front.kp: pid.front.kp = 0.3 1/deg")   # the get in the event line
        mark = time.monotonic()
        term.send(":get pid.fr\t")
        term.wait(":get pid.front.█", since=mark)               # Tab completing pid.fr
        term.wait("pid.front.kp  pid.front.ki  pid.front.kd", since=mark)   # the candidates
        term.send("kd\r")
        term.wait("get pid.front.kd: pid.front.kd = ", since=mark)
        term.send(":get\r")
        term.wait("pid.rear.kp = 0.16 1/deg", since=mark)      # every parameter after get
        term.send(":set pid.nope 1\r")
        term.wait("unknown parameter 'pid.nope'", since=mark)   # a typo's sentence
        assert term.quit() == 0
    finally:
        text = term.close()
    assert "Traceback" not in text


def test_roll_sent_while_the_legs_home_is_not_a_rejected_command(hil_serve, tmp_path):
    # Issue 22: a clean demo showed "commands rejected 5": `send roll` right
    # after power-up asked again and again while the legs homed, and the
    # device counted every refusal. send now waits for the telemetry to show
    # homing done, says "not homed yet" once, and asks once.
    link = str(tmp_path / "tty")
    hil_serve(UPRIGHT, speed=0.5, loop=True, link=link)
    r = run("send", link, "roll", "--spec", SPEC)
    assert r.returncode == 0 and r.stdout == f"roll: acknowledged by {link}\n", r.stderr
    assert r.stderr.count("not homed yet") <= 1
    log = tmp_path / "log.csv"
    m = run("monitor", link, "--spec", SPEC, "--plain", "--duration", 1, "--csv", log)
    assert m.returncode == 0, m.stderr
    header, rows = read_csv(log)
    assert rows and {row[header.index("rx_errors")] for row in rows} == {"0"}
    assert {row[header.index("req_mode")] for row in rows} == {"roll"}


@pytest.mark.slow
def test_requests_refused_while_homing_are_reported_once_not_counted(hil_serve, tmp_path):
    # The firmware counts a roll refused while the legs home as a rejected
    # command; the view leaves those out of "commands rejected" and says
    # "not homed yet" instead. `home` starts a homing whenever asked.
    link = str(tmp_path / "tty")
    hil_serve(UPRIGHT, speed=0.25, loop=True, link=link)
    log, snap = tmp_path / "log.csv", tmp_path / "view.txt"
    term = Terminal(["monitor", link, "--spec", SPEC, "--duration", "300", "--csv", log, "--snapshot", snap])
    try:
        term.wait("legs homed", timeout=120)      # after power-up
        term.send(":home\r")
        term.wait("home: ok")
        term.send("r")
        term.wait("roll: not homed yet")          # roll refused while homing
        term.send("r")

        def rolled():
            term.send("r")
            time.sleep(0.3)
            header, rows = read_csv(log)
            return rows and rows[-1][header.index("req_mode")] == "roll"
        wait_for(rolled, what="roll taken once homed")
        assert term.quit() == 0
    finally:
        term.close()
    header, rows = read_csv(log)
    refused = max(int(r[header.index("rx_errors")]) for r in rows if len(r) == len(header))
    assert refused >= 2, "the device counts each refusal"
    assert "not homed yet: walk and roll wait until the legs are homed" in term.text()
    errors = [ln for ln in snap.read_text().splitlines() if "commands rejected" in ln]
    assert len(errors) == 1 and "commands rejected 0" in errors[0], errors


def test_the_socket_is_named_from_the_ports_real_path_in_a_private_dir(tmp_path, monkeypatch):
    from w2r.host.errors import HostError
    from w2r.host.relay import runtime_dir
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(run_dir))
    target = tmp_path / ("x" * 200) / "ttyACM0"
    target.parent.mkdir()
    target.write_text("")
    alias = tmp_path / "robot"
    alias.symlink_to(target)
    p = socket_path(str(alias))
    assert p == socket_path(str(target)), "every name of one device meets at one socket"
    assert len(p) <= 107 and p.startswith(str(run_dir / "w2r") + os.sep) and p.endswith(".sock")
    assert p != socket_path(str(tmp_path / "ttyACM1"))
    assert stat.S_IMODE(os.stat(run_dir / "w2r").st_mode) == 0o700
    os.chmod(run_dir / "w2r", 0o755)        # someone else could reach in: refused, in one sentence
    try:
        runtime_dir()
        raise AssertionError("a directory others can enter was used")
    except HostError as exc:
        assert "not private to you" in str(exc) and "0755" in str(exc)

"""End to end: the real `w2r-host` CLI against the real firmware running in
the HIL (`w2r-hil serve`, a pty exactly like /dev/ttyACM0).

Assertions use device time (t_s) and the logs, never host wall-clock
durations; waits are generous polls.
"""
import os
import re
import signal

import pytest

from test_host_helpers import ROOT, SPEC, csv_rows, read_csv, run, start, summary, wait_for
from w2r.codegen import load_spec
from w2r.codegen.protocol import layout_dict
from w2r.host.rows import columns

from w2r.hil.pytest_plugin import hil_serve  # noqa: E402,F401  (fixture)

LAYOUT = layout_dict(load_spec(SPEC))
REC = os.path.join(ROOT, "hil", "recordings")
ROLL_STATES = {"S1", "S2", "S3", "R1", "R2"}
# None of these tests is about pacing (the assertions use device time): the
# emulated robot runs at 4x real time, so a monitor window of S wall seconds
# sees 4 S seconds of the robot.
SPEED = 4


def rows_of(path):
    header, rows = read_csv(path)
    assert header == columns(LAYOUT)
    assert all(len(r) == len(header) for r in rows)
    return [dict(zip(header, r)) for r in rows]


def monitor(link, tmp_path, seconds, *extra, name="log"):
    csv_path = tmp_path / f"{name}.csv"
    r = run("monitor", link, "--spec", SPEC, "--plain", "--csv", csv_path, "--duration", seconds, *extra,
            timeout=120 + seconds)
    assert r.returncode == 0, r.stderr
    return rows_of(csv_path), r


@pytest.mark.slow
def test_monitor_roll_rate_columns_states(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "roll.csv"), speed=SPEED, loop=True, link=link)
    assert run("send", link, "roll", "--spec", SPEC).returncode == 0
    rows, r = monitor(link, tmp_path, 5 / SPEED)
    assert len(rows) > 100
    t = [float(x["t_s"]) for x in rows]
    rate = (len(rows) - 1) / (t[-1] - t[0])
    assert abs(rate - LAYOUT["telemetry_hz"]) <= 0.05 * LAYOUT["telemetry_hz"]
    assert {x["req_mode"] for x in rows} == {"roll"}
    states = {x["state"] for x in rows}
    assert states <= ROLL_STATES and "S3" in states and "S2" in states
    # the recording rolls forward: the unwrapped angle goes down
    u = [float(x["unwrapped_deg"]) for x in rows]
    assert min(u) < u[0] - 300
    assert summary(r.stderr)["CRC_errors"] == 0
    for line in r.stdout.splitlines():
        assert line.startswith(("tel ", "evt ", "identify ", "wifi ")), line   # wifi: its frame once a second


def test_send_walk_roll_stop_state_follows(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), speed=SPEED, loop=True, link=link)
    for mode, allowed in (("walk", {"A", "B", "C"}), ("roll", ROLL_STATES), ("stop", {"STOP"})):
        r = run("send", link, mode, "--spec", SPEC)
        assert r.returncode == 0, r.stderr
        assert f"{mode}: acknowledged" in r.stdout
        rows, _ = monitor(link, tmp_path, 0.75, name=mode)
        assert rows and {x["req_mode"] for x in rows} == {mode}
        # the newest rows are in the mode's own states (the machine follows)
        assert rows[-1]["state"] in allowed, (mode, rows[-1]["state"])


def test_set_gain_readback_and_range(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), speed=SPEED, loop=True, link=link)
    r = run("set", link, "pid.rear.kd", "0.0075", "--spec", SPEC)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "pid.rear.kd = 0.0075 s/deg"
    r = run("get", link, "pid.rear.kd", "--spec", SPEC)
    assert r.stdout.strip() == "pid.rear.kd = 0.0075 s/deg"
    r = run("set", link, "pid.rear.kd", "3", "--spec", SPEC)
    assert r.returncode == 1
    assert "rejected set pid.rear.kd = 3: the value is outside the parameter's allowed range" in r.stderr
    assert "it stays 0.0075" in r.stderr
    r = run("get", link, "pid.rear.kp", "--spec", SPEC)
    assert r.stdout.strip() == "pid.rear.kp = 0.16 1/deg"


def test_kill_and_restart_reconnects(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    csv_path, raw_path = tmp_path / "log.csv", tmp_path / "log.raw"
    dev = hil_serve(os.path.join(REC, "roll.csv"), speed=SPEED, loop=True, link=link)
    mon = start("monitor", link, "--spec", SPEC, "--plain", "--csv", csv_path, "--raw", raw_path,
                "--duration", 600)
    try:
        wait_for(lambda: csv_rows(csv_path) >= 50, what="rows before the kill")
        dev.proc.send_signal(signal.SIGKILL)   # the device vanishes mid-stream
        dev.proc.wait()
        if os.path.islink(link):               # a killed HIL cannot tidy up
            os.unlink(link)
        n_before = csv_rows(csv_path)
        hil_serve(os.path.join(REC, "roll.csv"), speed=SPEED, loop=True, link=link)
        wait_for(lambda: csv_rows(csv_path) >= n_before + 50, timeout=120, what="rows after the restart")
        mon.send_signal(signal.SIGTERM)
        out, err = mon.communicate(timeout=30)
    finally:
        if mon.poll() is None:
            mon.kill()
    assert mon.returncode == 0, err
    assert "link lost" in err and "link stats:" in err
    assert "link up: reconnected" in out
    rows = rows_of(csv_path)
    assert len(rows) == len([ln for ln in out.splitlines() if ln.startswith("tel ")])
    t = [float(x["t_s"]) for x in rows]
    assert any(b < a for a, b in zip(t, t[1:]))   # the device restarted: t_s began again
    again = tmp_path / "again.csv"
    assert run("decode", raw_path, "--csv", again).returncode == 0
    assert again.read_bytes() == csv_path.read_bytes()


@pytest.mark.slow
def test_device_from_another_spec_is_refused(hil_serve, tmp_path):
    other = tmp_path / "other.yaml"
    text = open(SPEC, encoding="utf-8").read()
    text2 = re.sub(r"(telemetry:\s*\n\s*baud: \d+\s*\n\s*rate_hz:) 100", r"\1 50", text)
    assert text2 != text
    other.write_text(text2)
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), spec=str(other), speed=SPEED, loop=True, link=link)
    csv_path = tmp_path / "x.csv"
    # A layout cache that has never seen other.yaml: the worker's own may
    # (the serve's first build of it runs w2r-codegen, which stores its
    # layout), and then the device's hash would rightly win (test_host_layouts)
    fresh = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "fresh-cache"))
    r = run("monitor", link, "--spec", SPEC, "--plain", "--csv", csv_path, "--duration", 20, env=fresh)
    assert r.returncode == 1, r.stderr
    want = layout_dict(load_spec(str(other)))["spec_hash"]
    # (no layout of that hash in that cache: nothing here matches it)
    assert f"spec with hash 0x{want:08x}" in r.stderr and f"is 0x{LAYOUT['spec_hash']:08x}" in r.stderr
    assert "w2r-codegen" in r.stderr and "--spec" in r.stderr and "flash" not in r.stderr
    assert not csv_path.exists() and r.stdout == ""
    # and with the right spec it decodes
    r = run("monitor", link, "--spec", other, "--plain", "--duration", 1.0)
    assert r.returncode == 0 and "tel " in r.stdout


def test_serial_noise_counted_and_decoding_resumes(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "roll.csv"), speed=SPEED, loop=True, link=link,
              extra=("--serial-noise", "0.0005", "--seed", "3"))
    csv_path = tmp_path / "log.csv"
    mon = start("monitor", link, "--spec", SPEC, "--plain", "--csv", csv_path, "--duration", 600)
    try:
        wait_for(lambda: csv_rows(csv_path) >= 600, timeout=120, what="600 rows through the noise")
        mon.send_signal(signal.SIGINT)
        out, err = mon.communicate(timeout=30)
    finally:
        if mon.poll() is None:
            mon.kill()
    assert mon.returncode == 130, err     # Ctrl-C: the log stays, exit 130
    s = summary(err)
    assert s["CRC_errors"] + s["lost"] > 0 and s["lost"] > 0
    rows = rows_of(csv_path)
    # decoding resumed after every error: far more rows than errors
    assert len(rows) >= 600 and len(rows) > 10 * s["CRC_errors"]


def test_live_view_against_the_hil_says_loop_time_is_not_measured(hil_serve, tmp_path):
    # no virtual time passes inside one loop() pass: the view says n/a, not 0 us
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), speed=1, loop=True, link=link)
    snap = tmp_path / "view.txt"
    r = run("monitor", link, "--spec", SPEC, "--duration", 1.5, "--snapshot", snap, timeout=120)
    assert r.returncode == 0, r.stderr
    text = snap.read_text()
    assert "max n/a" in text and "max 0 us" not in text
    assert "legs homed" in text


def _rss_kib(pid):
    with open(f"/proc/{pid}/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:"))


def test_a_flood_on_the_link_blocks_the_writer_and_the_device_keeps_answering(hil_serve, tmp_path):
    # Issue 13: 200 MB written to a served pty grew the HIL by 200 MB and
    # identify went unanswered for a minute. The bridge now holds a bounded
    # backlog: a writer faster than the baud rate is held back by the pty
    # (as USB flow control holds it), the HIL stays small, and once the flood
    # stops the robot answers as before.
    link = str(tmp_path / "tty")
    dev = hil_serve(os.path.join(REC, "upright.csv"), speed=SPEED, loop=True, link=link)
    rss0 = _rss_kib(dev.proc.pid)
    fd = os.open(link, os.O_WRONLY | os.O_NOCTTY | os.O_NONBLOCK)
    junk = bytes(range(256)) * 256          # 64 KiB, no SYNC-free guarantee needed
    written, refused = 0, False
    try:
        while written < 64 * 1024 * 1024:
            try:
                written += os.write(fd, junk)
            except BlockingIOError:
                refused = True               # the pty is full: the writer must wait
                break
    finally:
        os.close(fd)
    assert refused, f"{written} bytes accepted without back-pressure"
    assert written < 4 * 1024 * 1024, written
    assert _rss_kib(dev.proc.pid) - rss0 < 20 * 1024
    # the flood drains at the baud rate; then the device answers a command
    r = run("get", link, "pid.front.kp", "--spec", SPEC, "--timeout", "30", timeout=120)
    assert r.returncode == 0, r.stderr


@pytest.mark.slow
def test_get_without_a_name_lists_every_parameter_with_its_value(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), speed=SPEED, loop=True, link=link)
    assert run("set", link, "pid.rear.kd", "0.0075", "--spec", SPEC).returncode == 0
    r = run("get", link, "--spec", SPEC)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    params = LAYOUT["params"]
    assert [ln.split()[0] for ln in lines] == [p["name"] for p in params]
    for ln, p in list(zip(lines, params))[::max(1, len(params) // 3)]:
        # each line's value is the one `get NAME` reads (a few of them: a process each)
        one = run("get", link, p["name"], "--spec", SPEC).stdout.strip()
        assert ln.split("[")[0].split() == one.split(), (ln, one)
    kd = next(ln for ln in lines if ln.startswith("pid.rear.kd "))
    assert "= 0.0075 s/deg" in kd and kd.endswith("(changed)")

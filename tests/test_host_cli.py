"""`w2r-host` through its real command line against a pty device.

The device here is w2r.host.fakedev (a protocol-speaking stand-in); the same
scenarios against the real firmware in the HIL are in test_host_hil.py.
These stay because they exercise the link handling quickly and without a
native build.
"""
import signal

import pytest

from test_host_helpers import SPEC, csv_rows, read_csv, run, start, summary, wait_for
from w2r.codegen import load_spec
from w2r.codegen.protocol import layout_dict
from w2r.host.fakedev import FakeDevice
from w2r.host.rows import columns

LAYOUT = layout_dict(load_spec(SPEC))


@pytest.fixture
def link(tmp_path):
    return str(tmp_path / "ttyW2R")


@pytest.fixture
def device(link):
    dev = FakeDevice(LAYOUT, link=link, mode="roll").start()
    yield dev
    dev.stop()


def test_monitor_csv_raw_and_decode(device, link, tmp_path):
    csv_path, raw_path, out = tmp_path / "log.csv", tmp_path / "log.raw", tmp_path / "again.csv"
    r = run("monitor", link, "--spec", SPEC, "--plain", "--duration", 2, "--csv", csv_path, "--raw", raw_path)
    assert r.returncode == 0, r.stderr
    header, rows = read_csv(csv_path)
    assert header == columns(LAYOUT)
    assert header[:17] == ["t_s", "seq", "mode", "state", "body_deg", "front_deg", "rear_deg",
                           "front_target_deg", "rear_target_deg", "front_duty", "rear_duty",
                           "ax_g", "ay_g", "az_g", "gx_dps", "gy_dps", "gz_dps"]
    assert len(rows) > 20 and all(len(x) == len(header) for x in rows)
    tel_lines = [ln for ln in r.stdout.splitlines() if ln.startswith("tel ")]
    assert len(tel_lines) == len(rows)
    assert {x[3] for x in rows} <= {"S1", "S2", "S3"}
    # Device time says the rate; host wall-clock never enters an assert.
    t = [float(x[0]) for x in rows]
    rate = (len(rows) - 1) / (t[-1] - t[0])
    assert abs(rate - LAYOUT["telemetry_hz"]) <= 0.05 * LAYOUT["telemetry_hz"]
    d = run("decode", raw_path, "--csv", out)
    assert d.returncode == 0, d.stderr
    assert out.read_bytes() == csv_path.read_bytes()


def test_send_get_set(device, link):
    for verb in ("walk", "stop", "roll", "clear-fault"):
        r = run("send", link, verb, "--spec", SPEC)
        assert r.returncode == 0, r.stderr
        assert "acknowledged" in r.stdout
    r = run("get", link, "pid.front.kp", "--spec", SPEC)
    assert r.returncode == 0 and r.stdout.strip() == "pid.front.kp = 0.16 1/deg"
    r = run("set", link, "pid.front.kp", "0.25", "--spec", SPEC)
    assert r.returncode == 0 and r.stdout.strip() == "pid.front.kp = 0.25 1/deg"
    r = run("get", link, "pid.front.kp", "--spec", SPEC)
    assert r.stdout.strip() == "pid.front.kp = 0.25 1/deg"
    r = run("set", link, "pid.front.kp", "9", "--spec", SPEC)
    assert r.returncode == 1
    assert "outside the parameter's allowed range" in r.stderr and "stays 0.25" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_unknown_param_suggests_without_a_port():
    r = run("get", "/dev/does-not-exist", "pid.frnt.kp", "--spec", SPEC)
    assert r.returncode == 2
    assert "unknown parameter 'pid.frnt.kp' (did you mean pid.front.kp" in r.stderr
    r = run("set", "/dev/does-not-exist", "pid.front.kp", "abc", "--spec", SPEC)
    assert r.returncode == 2 and "is not a number" in r.stderr


def test_missing_port(tmp_path):
    csv_path = tmp_path / "x.csv"
    r = run("monitor", tmp_path / "nope", "--spec", SPEC, "--csv", csv_path)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0
    assert f"serial port {tmp_path / 'nope'} does not exist" in r.stderr
    assert not csv_path.exists()


def test_busy_port(device, link):
    import serial
    holder = serial.Serial(link, 115200, exclusive=True)
    try:
        r = run("send", link, "stop", "--spec", SPEC)
    finally:
        holder.close()
    assert r.returncode == 2 and f"serial port {link} is busy" in r.stderr


def test_link_error_sentences():
    import errno

    from w2r.host.link import _why
    assert "dialout" in str(_why("/dev/ttyACM0", OSError(errno.EACCES, "Permission denied")))
    assert "does not exist" in str(_why("/dev/ttyACM0", OSError(errno.ENOENT, "No such file")))
    assert "is busy" in str(_why("/dev/ttyACM0", Exception("Could not exclusively lock port x")))


def test_hash_mismatch_refused(link, tmp_path):
    dev = FakeDevice(LAYOUT, link=link, spec_hash=0x12345678).start()
    try:
        csv_path = tmp_path / "x.csv"
        r = run("monitor", link, "--spec", SPEC, "--plain", "--csv", csv_path, "--duration", 10)
    finally:
        dev.stop()
    assert r.returncode == 1
    assert "got spec hash 0x12345678" in r.stderr
    assert f"expected 0x{LAYOUT['spec_hash']:08x}" in r.stderr
    assert "w2r-codegen" in r.stderr and "pio run -t upload" in r.stderr
    assert r.stdout == "" and not csv_path.exists()


def test_reconnect_keeps_every_frame(link, tmp_path):
    csv_path, raw_path = tmp_path / "log.csv", tmp_path / "log.raw"
    dev = FakeDevice(LAYOUT, link=link, mode="walk").start()
    mon = start("monitor", link, "--spec", SPEC, "--plain", "--csv", csv_path, "--raw", raw_path,
                "--duration", 300)
    try:
        wait_for(lambda: csv_rows(csv_path) >= 30, what="rows before the restart")
        dev.stop()                       # the device vanishes (HIL killed)
        n_before = csv_rows(csv_path)
        dev = FakeDevice(LAYOUT, link=link, mode="roll").start()   # and comes back
        wait_for(lambda: csv_rows(csv_path) >= n_before + 30, what="rows after the restart")
        mon.send_signal(signal.SIGTERM)
        out, err = mon.communicate(timeout=30)
    finally:
        dev.stop()
        if mon.poll() is None:
            mon.kill()
    assert mon.returncode == 0, err
    assert "link lost" in err and "last " in err and "link stats:" in err
    assert "link up: reconnected" in out
    header, rows = read_csv(csv_path)
    assert all(len(x) == len(header) for x in rows)
    modes = [x[2] for x in rows]
    assert "walk" in modes and "roll" in modes
    assert summary(err)["reconnects"] == 1
    # every frame received is in the log: the raw capture decodes to the same
    again = tmp_path / "again.csv"
    assert run("decode", raw_path, "--csv", again).returncode == 0
    assert again.read_bytes() == csv_path.read_bytes()
    assert len([ln for ln in out.splitlines() if ln.startswith("tel ")]) == len(rows)


def test_noise_counted_and_decoding_resumes(link, tmp_path):
    dev = FakeDevice(LAYOUT, link=link, mode="roll", noise=0.002, seed=4).start()
    csv_path = tmp_path / "log.csv"
    mon = start("monitor", link, "--spec", SPEC, "--plain", "--csv", csv_path, "--duration", 300)
    try:
        wait_for(lambda: csv_rows(csv_path) >= 300, timeout=90, what="300 rows through the noise")
        mon.send_signal(signal.SIGINT)
        out, err = mon.communicate(timeout=30)
    finally:
        dev.stop()
        if mon.poll() is None:
            mon.kill()
    assert mon.returncode == 0, err
    s = summary(err)
    assert s["CRC_errors"] > 0 and s["lost"] > 0
    header, rows = read_csv(csv_path)
    assert len(rows) >= 300 and all(len(x) == len(header) for x in rows)


def test_monitor_rich_view_runs(device, link):
    r = run("monitor", link, "--spec", SPEC, "--duration", 1.5)
    assert r.returncode == 0, r.stderr
    assert "theta_G" in r.stdout and "frames/s" in r.stdout


def test_bad_spec_is_one_clear_error(tmp_path, link):
    r = run("monitor", link, "--spec", tmp_path / "missing.yaml")
    assert r.returncode == 2 and "missing.yaml not found" in r.stderr


def test_help_lists_verbs():
    r = run("--help")
    assert r.returncode == 0
    for verb in ("monitor", "send", "get", "set", "decode", "analyze", "plot"):
        assert verb in r.stdout


def test_decode_rejects_non_capture(tmp_path):
    p = tmp_path / "junk.raw"
    p.write_bytes(b"hello")
    r = run("decode", p, "--csv", tmp_path / "o.csv")
    assert r.returncode == 2 and "is not a w2r-host raw capture" in r.stderr
    assert not (tmp_path / "o.csv").exists()


def test_sigkill_leaves_a_valid_csv_with_every_row(device, link, tmp_path):
    csv_path, raw_path = tmp_path / "log.csv", tmp_path / "log.raw"
    mon = start("monitor", link, "--spec", SPEC, "--plain", "--csv", csv_path, "--raw", raw_path,
                "--duration", 300)
    try:
        wait_for(lambda: csv_rows(csv_path) >= 80, what="rows before the kill")
    finally:
        mon.kill()          # SIGKILL: no handler runs, nothing is flushed at exit
    text = csv_path.read_text()
    assert text.endswith("\n")
    header, rows = read_csv(csv_path)
    assert len(rows) >= 80 and all(len(x) == len(header) for x in rows)
    # The raw capture is written before decoding, so it holds at least as
    # much: the CSV is a prefix of what the capture decodes to.
    again = tmp_path / "again.csv"
    assert run("decode", raw_path, "--csv", again).returncode == 0
    assert again.read_text().startswith(text)


def test_live_view_keys_send_modes(link, tmp_path):
    import os
    import pty
    import subprocess
    import sys
    import threading

    dev = FakeDevice(LAYOUT, link=link, mode="stop").start()
    master, slave = pty.openpty()
    seen = []

    def drain():
        # rich redraws continuously; keep reading so the view never blocks
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:
                return
            if not data:
                return
            seen.append(data)

    err = open(tmp_path / "err.txt", "w")
    proc = subprocess.Popen([sys.executable, "-m", "w2r.host.cli", "monitor", link, "--spec", SPEC,
                             "--duration", "120"], stdin=slave, stdout=slave, stderr=err,
                            env=dict(os.environ, COLUMNS="120", LINES="40", TERM="xterm"))
    os.close(slave)
    threading.Thread(target=drain, daemon=True).start()
    try:
        wait_for(lambda: b"keys:" in b"".join(seen), what="the live view with its key help")
        os.write(master, b"r")
        wait_for(lambda: dev.req_mode == LAYOUT["modes"].index("roll"), what="roll requested by the r key")
        os.write(master, b"w")
        wait_for(lambda: dev.req_mode == LAYOUT["modes"].index("walk"), what="walk requested by the w key")
        os.write(master, b"q")
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        dev.stop()
        os.close(master)
        err.close()


def test_decode_tolerates_a_cut_off_last_record(device, link, tmp_path):
    csv_path, raw_path = tmp_path / "log.csv", tmp_path / "log.raw"
    r = run("monitor", link, "--spec", SPEC, "--plain", "--duration", 1, "--csv", csv_path, "--raw", raw_path)
    assert r.returncode == 0, r.stderr
    blob = raw_path.read_bytes()
    raw_path.write_bytes(blob[:-3])     # as a kill mid-write would leave it
    out = tmp_path / "again.csv"
    d = run("decode", raw_path, "--csv", out)
    assert d.returncode == 0 and "cut off" in d.stderr
    assert csv_path.read_text().startswith(out.read_text())

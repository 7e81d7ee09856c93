"""`w2r-host` through its real command line against the emulated robot
(the real firmware in the HIL, `w2r-hil serve` on a pty): capture, decode,
the live view and its keys, a busy or missing port. test_host_hil.py has
the commands, reconnection, spec refusal and link noise.
"""
import os

import pytest

from test_host_helpers import ROOT, SPEC, Terminal, csv_rows, read_csv, run, start, wait_for
from w2r.codegen import load_spec
from w2r.codegen.protocol import layout_dict
from w2r.hil.pytest_plugin import hil_serve  # noqa: F401  (fixture)
from w2r.host.rows import columns

LAYOUT = layout_dict(load_spec(SPEC))
REC = os.path.join(ROOT, "hil", "recordings")


@pytest.fixture
def link(tmp_path):
    return str(tmp_path / "ttyW2R")


@pytest.fixture
def device(hil_serve, link):
    dev = hil_serve(os.path.join(REC, "roll.csv"), loop=True, link=link)
    assert run("send", link, "roll", "--spec", SPEC).returncode == 0
    return dev


@pytest.mark.slow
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
    assert {x[3] for x in rows} <= {"S1", "S2", "S3", "R1", "R2"}
    # Device time says the rate; host wall-clock never enters an assert.
    t = [float(x[0]) for x in rows]
    rate = (len(rows) - 1) / (t[-1] - t[0])
    assert abs(rate - LAYOUT["telemetry_hz"]) <= 0.05 * LAYOUT["telemetry_hz"]
    d = run("decode", raw_path, "--csv", out)
    assert d.returncode == 0, d.stderr
    assert out.read_bytes() == csv_path.read_bytes()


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


@pytest.mark.slow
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


def test_live_view_keys_send_modes(hil_serve, link, tmp_path):
    import time

    hil_serve(os.path.join(REC, "upright.csv"), loop=True, link=link)
    csv_path = tmp_path / "log.csv"
    term = Terminal(["monitor", link, "--spec", SPEC, "--duration", "120", "--csv", csv_path],
                    err_path=tmp_path / "err.txt")
    try:
        term.wait("keys:")      # the live view with its key help
        # The robot refuses roll while it homes its legs after power-up:
        # press r again, as a user would, until the request stands.
        def pressed_roll():
            term.send("r")
            time.sleep(0.3)
            return req_mode(csv_path) == "roll"
        wait_for(pressed_roll, what="roll requested by the r key")
        term.send("w")
        wait_for(lambda: req_mode(csv_path) == "walk", what="walk requested by the w key")
        assert term.quit() == 0
    finally:
        term.close()

def req_mode(csv_path):
    """The device's requested mode in the newest row of the monitor's log."""
    if csv_rows(csv_path) < 1:
        return None
    header, rows = read_csv(csv_path)
    return rows[-1][header.index("req_mode")] if rows and len(rows[-1]) == len(header) else None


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

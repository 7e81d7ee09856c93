"""The live view as a person sees it: captured screens (the monitor's
--snapshot, the same renderer as the live view) at 80x24 and wide, against
the real firmware in the HIL."""
import os
import subprocess
import sys

import pytest
from rich.cells import cell_len

from test_host_helpers import ROOT, SPEC, csv_rows, start, wait_for
from w2r.hil.pytest_plugin import hil_serve  # noqa: F401  (fixture)

REC = os.path.join(ROOT, "hil", "recordings")


def view(link, tmp_path, columns, *extra, seconds=2.0, name="view", lines=24):
    snap = tmp_path / f"{name}.txt"
    env = dict(os.environ, COLUMNS=str(columns), LINES=str(lines))
    r = subprocess.run([sys.executable, "-m", "w2r.host.cli", "monitor", link, "--spec", SPEC, "--duration",
                        str(seconds), "--snapshot", str(snap), *map(str, extra)], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    return snap.read_text().splitlines(), r


def starting(lines, word):
    return [ln for ln in lines if ln.startswith("│ " + word)]


@pytest.mark.parametrize("columns", [80, 132])
def test_screen_fits_and_shows_every_part(hil_serve, tmp_path, columns):
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "roll.csv"), loop=True, link=link)
    subprocess.run([sys.executable, "-m", "w2r.host.cli", "send", link, "roll", "--spec", SPEC], cwd=ROOT,
                   check=True, capture_output=True, timeout=60)
    lines, _ = view(link, tmp_path, columns)
    assert all(cell_len(ln) == columns for ln in lines), [cell_len(ln) for ln in lines]
    assert len(lines) <= 24
    assert "…" not in "".join(lines[1:])   # (the title may shorten a long port path)
    # one line each, none wrapped onto the next
    for word in ("mode ", "board ", "theta_G ", "leg ", "front ", "rear ", "loop ", "counters ", "link ",
                 "errors "):
        assert len(starting(lines, word)) == 1, (word, lines)
    gauge_at = next(i for i, ln in enumerate(lines) if ln.startswith("│   (deg) "))
    assert "●" in lines[gauge_at] and lines[gauge_at].count("┬") + lines[gauge_at].count("┼") >= 4
    scale = lines[gauge_at + 1].split()
    assert scale[1:6] == ["-180", "-90", "0", "90", "180"]
    head = starting(lines, "leg ")[0]
    assert "angle" in head and "▲" in head and "45°" in head
    for leg in ("front ", "rear "):
        assert "●" in starting(lines, leg)[0]
    # no --csv: no log line; the HIL's loop time explained, not shown as 0 us
    assert not starting(lines, "log ")
    assert "n/a (0 us: the HIL's clock stands still in loop())" in starting(lines, "loop ")[0]


BRAILLE = range(0x2800, 0x2900)


def chart_rows(lines):
    return [ln for ln in lines if any(ord(ch) in BRAILLE for ch in ln)]


@pytest.mark.slow
@pytest.mark.parametrize("columns,rows", [(120, 40), (80, 24)])
def test_spare_rows_hold_a_strip_chart_of_theta_G_and_the_legs(hil_serve, tmp_path, columns, rows):
    """A tall terminal's spare rows show theta_G and both legs over the last
    seconds; at 80x24 there are none to spare and the view is as it was."""
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "roll.csv"), loop=True, link=link)
    subprocess.run([sys.executable, "-m", "w2r.host.cli", "send", link, "roll", "--spec", SPEC], cwd=ROOT,
                   check=True, capture_output=True, timeout=60)
    lines, _ = view(link, tmp_path, columns, seconds=3.0, lines=rows)
    assert all(cell_len(ln) == columns for ln in lines), [cell_len(ln) for ln in lines]
    assert len(lines) <= rows
    assert "…" not in "".join(lines[1:])
    chart = chart_rows(lines)
    if rows == 24:
        assert not chart and not any("last 5 s" in ln for ln in lines), lines
        return
    # the rows left blank before are the chart's, one kept for a notice
    assert len(lines) >= rows - 1, (len(lines), lines)
    head = [i for i, ln in enumerate(lines) if ln.startswith("│ last 5 s: theta_G")]
    assert len(head) == 1, lines
    assert "front" in lines[head[0]] and "rear" in lines[head[0]] and "-10..45" in lines[head[0]]
    assert len(chart) >= 6
    body = [ln[2:-2] for ln in chart]          # inside the panel's border
    labels = [b[:8].strip() for b in body]
    assert labels[0] == "180°" and "-180°" in labels and "0°" in labels and "45°" in labels and labels[-1] == "-10°"
    # each band is drawn: dots, not only blank braille cells, in theta_G's and the legs' rows
    theta_band = body[:labels.index("-180°") + 1]
    leg_band = body[labels.index("-180°") + 1:]
    for band in (theta_band, leg_band):
        assert sum(1 for b in band for ch in b[8:] if ord(ch) in BRAILLE and ch != "\u2800") >= 20, band
    axis = lines[head[0] + 1 + len(chart)]
    assert "-5 s" in axis and axis.rstrip("│ ").endswith("now")


def test_log_line_only_with_csv(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), loop=True, link=link)
    lines, _ = view(link, tmp_path, 80, "--csv", tmp_path / "log.csv")
    log = starting(lines, "log ")
    assert len(log) == 1 and "rows to" in log[0] and "log.csv" in log[0]


@pytest.mark.slow
def test_time_in_state_saturates_visibly(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    # Stop mode from power-up at 60x: past 65.5 s of device time quickly.
    hil_serve(os.path.join(REC, "upright.csv"), loop=True, link=link, speed=60)
    # Look until the device's own clock (the line's "t N s") is past the
    # saturation, however slowly a loaded machine paces the serve.
    for _ in range(120):
        lines, _ = view(link, tmp_path, 80, seconds=1.0)
        mode = starting(lines, "mode ")[0]
        if float(mode.split(" t ")[-1].split(" s")[0]) > 66.0:
            break
    assert "STOP" in mode and "for >65.5 s" in mode, mode


@pytest.mark.slow
def test_link_lost_shows_in_the_view_and_the_dump_goes_to_stderr(hil_serve, tmp_path):
    link = str(tmp_path / "tty")
    dev = hil_serve(os.path.join(REC, "roll.csv"), loop=True, link=link)
    snap, csv = tmp_path / "lost.txt", tmp_path / "log.csv"
    env = dict(os.environ, COLUMNS="80")
    mon = start("monitor", link, "--spec", SPEC, "--duration", 6, "--csv", csv, "--snapshot", snap)
    try:
        wait_for(lambda: csv_rows(csv) >= 50, what="rows before the device goes away")
        dev.stop()
        out, err = mon.communicate(timeout=60)
    finally:
        if mon.poll() is None:
            mon.kill()
    del env
    lines = snap.read_text().splitlines()
    lost = starting(lines, "link lost, reconnecting (")
    assert len(lost) == 1 and " s)" in lost[0]
    assert "link lost on" in err and "link stats:" in err and "last " in err
    assert "link stats:" not in out        # not printed over the live view


@pytest.mark.slow
@pytest.mark.parametrize("columns", [80, 132])
def test_title_says_bod_and_a_dead_imu_line(hil_serve, tmp_path, columns):
    """What the board runs with, from its identify frames: brown-out
    detection off (the HIL's default board has no fuses written) and the IMU
    pacing after INT1 was found dead (a second identify, which the view
    takes), on the board line; the plain output prints the identify frames."""
    link = str(tmp_path / "tty")
    hil_serve(os.path.join(REC, "upright.csv"), loop=True, link=link, extra=("--fault", "imu-int-dead"))
    lines, _ = view(link, tmp_path, columns)
    assert all(cell_len(ln) == columns for ln in lines)
    (board,) = starting(lines, "board ")
    assert "bod off" in board and "imu int1 dead, polling" in board, lines
    r = subprocess.run([sys.executable, "-m", "w2r.host.cli", "monitor", link, "--spec", SPEC, "--plain",
                        "--duration", "1"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    ident = [ln for ln in r.stdout.splitlines() if ln.startswith("identify ")]
    assert ident and all("bod=off" in ln for ln in ident)
    assert "imu_pacing=polling params=spec" in ident[-1], ident


def test_board_line_says_the_wifi_link(hil_serve, tmp_path):
    """A robot on the network (the NINA model, --wifi): the board line says
    its WiFi link is up and its RSSI, from the serial stream alone."""
    link = str(tmp_path / "tty")
    dev = hil_serve(os.path.join(REC, "upright.csv"), loop=True, link=link, extra=("--wifi", "127.0.0.1:0"))
    assert dev.wait_line("wifi: ", timeout=300) is not None
    lines, _ = view(link, tmp_path, 80, seconds=2.5)
    assert all(cell_len(ln) == 80 for ln in lines) and len(lines) <= 24
    (board,) = starting(lines, "board ")
    assert "wifi up -52 dBm" in board, lines

"""The board's oscillator error (issue 21): `w2r-hil run --osc-error PCT`
runs the device's USART on a clock PCT % off and puts the factory's
measurement in SIGROW.OSC16ERR5V; the link garbles bytes once the device's
rate is further from the host's than a UART receiver tolerates. The
firmware corrects BAUD by the calibration byte (firmware/src/w2r_usart.h),
so its telemetry stays clean across the factory range; the formula the core
fixed in 1.8.5 (twice the correction on a fast chip, none on a slow one)
does not."""
import ctypes
import os
import re

import pytest

from cli_runs import hil_run, rows
from w2r.hil import build as hilbuild

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
WALK = os.path.join(ROOT, "hil", "recordings", "walk.csv")
DURATION_S = 3.0

SUMMARY = re.compile(r"w2r-hil run: (\d+) telemetry rows .* (\d+) transitions, .* link: (\d+) crc errors, "
                     r"(\d+) frames lost, (\d+) bytes skipped")
OSC = re.compile(r"oscillator ([+-]\S+) % \(SIGROW.OSC16ERR5V ([+-]\d+)\): the device's USART at (\d+) baud, "
                 r"the host's at (\d+)")


@pytest.mark.parametrize("pct", [-4, -2, 0, 2, 4])
def test_telemetry_is_clean_across_the_oscillator_error(pct, tmp_path):
    out = tmp_path / "run.csv"
    r = hil_run("--imu", WALK, "--duration", DURATION_S, "--osc-error", pct, "--csv", out)
    assert r.returncode == 0, r.stderr
    n_rows, transitions, crc, lost, skipped = map(int, SUMMARY.search(r.stdout).groups())
    assert (crc, lost, skipped) == (0, 0, 0), r.stdout
    # 100 frames a second of the board's clock, every one of them decoded,
    # and the recording's walk request reached the firmware (host -> device
    # is clean too). The firmware's micros() runs on the off oscillator: its
    # time stamps gain pct % on the true time of the run.
    log = rows(out)
    clock = 1 + pct / 100
    assert n_rows == len(log) >= 0.98 * 100 * DURATION_S * clock
    assert float(log[-1]["t_s"]) == pytest.approx(DURATION_S * clock, abs=0.02)
    assert transitions > 0
    osc = OSC.search(r.stdout)
    if pct == 0:
        assert osc is None
        return
    got_pct, sigrow, dev_baud, host_baud = osc.groups()
    assert float(got_pct) == pct and int(sigrow) == round(pct / 100 * 1024)
    # Within the BAUD register's step (1/556) of the host's rate.
    assert abs(int(dev_baud) / int(host_baud) - 1) < 0.002, r.stdout


def receiver_tolerance():
    """The AVR USART's asynchronous operational range for 8N1 at 16 samples
    per bit (ATmega328P datasheet DS40002061A 20.8.3): R_slow, R_fast, with
    the total divided equally between the two ends (the datasheet's
    assumption for its recommended receiver error)."""
    d, s, sf, sm = 8, 16, 8, 9
    r_slow = (d + 1) * s / (s - 1 + d * s + sf)
    r_fast = (d + 2) * s / ((d + 1) * s + sm)
    return (1 - r_slow) / 2, (r_fast - 1) / 2


@pytest.fixture(scope="module")
def uart():
    lib = hilbuild.load_library(str(hilbuild.build("normal", sketch=True)))
    lib.hil_uart_receive.argtypes = [ctypes.c_int, ctypes.c_double]
    lib.hil_uart_receive.restype = ctypes.c_int
    return lib.hil_uart_receive


@pytest.mark.slow
def test_link_model_garbles_past_the_receivers_tolerance(uart):
    slow, fast = receiver_tolerance()
    assert round(slow * 100, 2) == 2.32 and round(fast * 100, 2) == 2.29
    every = range(256)
    for ratio in (1.0, 1 - slow * 0.999, 1 + fast * 0.999):
        assert [uart(b, ratio) for b in every] == list(every), ratio
    # Just past either end: the last data bit is read from its neighbour (a
    # fast sender's stop bit, a slow one's bit 6), so half the bytes change.
    late = [uart(b, 1 + fast * 1.001) for b in every]
    early = [uart(b, 1 - slow * 1.001) for b in every]
    assert late == [b | 0x80 for b in every]
    assert early == [(b & 0x7F) | ((b << 1) & 0x80) for b in every]
    # 4 % off (the old formula's residual): most bytes are lost, the frame
    # sync byte 0xA5 among them.
    for ratio in (0.96, 1.04):
        assert sum(uart(b, ratio) != b for b in every) > 128 and uart(0xA5, ratio) != 0xA5


def test_osc_error_out_of_the_calibration_bytes_range_is_refused(tmp_path):
    out = tmp_path / "run.csv"
    r = hil_run("--imu", WALK, "--duration", 1, "--osc-error", 13, "--csv", out)
    assert r.returncode == 2
    assert "--osc-error: 13 % is outside -12..12" in r.stderr, r.stderr
    assert not out.exists()

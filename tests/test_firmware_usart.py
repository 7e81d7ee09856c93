"""The serial link through the firmware's own USART driver
(firmware/src/w2r_usart.h) instead of the core's Serial (issue 10, the CPU
budget): in the HIL the firmware drives USART3's registers, the model's
transmit buffer is the chip's two bytes (the 63-byte ring is the firmware's
RAM), the rate is the one the BAUD register gives; on the AVR build the
core's HardwareSerial is not linked."""

import os
import subprocess

import pytest

from toolchains import avr_proxy_make, require_tool
from w2r.hil.recording import load
from w2r.hil.session import Emulator, load_model
from w2r.host.framing import Encoder, FrameDecoder

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
F_CPU = 16_000_000


@pytest.fixture(scope="module")
def spec():
    return load_model(None)


def usart_rate(baud):
    """USART3's bit rate for `baud` as the driver programs it: BAUD =
    64 F_CPU / (16 baud) rounded (the megaAVR core's formula; the HIL's
    oscillator error is 0), rate = 64 F_CPU / (16 BAUD)."""
    reg = ((8 * F_CPU) // baud + 1) // 2
    return (64 * F_CPU) // (16 * reg)


def run(spec, mode, at_s, until_s):
    """The firmware on the walk recording; `mode` sent at at_s (after the
    start-up homing), frames decoded up to until_s."""
    model, path = spec
    emu = Emulator(load(os.path.join(ROOT, "hil", "recordings", "walk.csv")), model, path)
    dec = FrameDecoder(emu.layout, directions=("device",))
    emu.setup()
    data = emu.advance(int(at_s * 1e6))
    emu.send(emu.mode_frame(Encoder(emu.layout), mode))
    data += emu.advance(int(until_s * 1e6))
    return emu, [(f.name, dec.values(f)) for f in dec.feed(data)]


def test_firmware_drives_usart3_at_the_rate_its_baud_register_gives(spec):
    model, _ = spec
    emu, got = run(spec, "walk", 1.0, 2.0)
    stats = emu.dev.serial_stats()
    # Serial.begin(115200) in the shim would report 115200 and a 63-byte ring.
    assert stats["baud"] == usart_rate(model.telemetry.baud) != model.telemetry.baud
    assert stats["tx_ring_max"] <= 2, "the model holds only the USART's shift register and buffer"
    assert stats["tx_overflows"] == 0 and stats["writes_before_begin"] == 0
    assert stats["rx_overruns"] == 0
    tel = [v for n, v in got if n == "telemetry"]
    assert len(tel) >= 190, "100 frames a second through the driver's ring and DRE interrupt"
    # The command came in through the RXC interrupt and the driver's receive ring.
    acks = [v for n, v in got if n == "ack"]
    assert acks and emu.layout["ack_status"][acks[-1]["status"]][0] == "ok"
    assert emu.layout["modes"][tel[-1]["req_mode"]] == "walk"


@pytest.mark.slow
def test_avr_build_links_the_drivers_not_the_cores_serial_or_analogwrite(tmp_path_factory):
    require_tool("avr-g++")
    require_tool("avr-nm")
    build, r = avr_proxy_make(tmp_path_factory)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    syms = subprocess.run(["avr-nm", "-C", str(build / "walk2roll.elf")], capture_output=True, text=True).stdout
    assert "HardwareSerial" not in syms and "Serial" not in syms.replace("serialEventRun", "")
    # The motor PWM goes straight to the timer compare registers
    # (firmware/src/w2r_pwm.h), not through the core's analogWrite.
    assert "analogWrite" not in syms
    # The 328P's USART0 RX-complete and data-register-empty vectors are the driver's.
    vectors = {l.split()[-1] for l in syms.splitlines() if l.split()[-1].startswith("__vector_")}
    assert {"__vector_18", "__vector_19"} <= vectors

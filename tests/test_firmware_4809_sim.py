"""The real ATmega4809 program on a simulated ATmega4809 (yasimavr, through
bench/sim_avr4809.py): the product ELF of firmware/avr4809/build.py behind
the board's own bootloader and boards.txt fuses, with an LSM6DS3 register
model on SPI0, Gray-code encoder edges and a host on USART3.

What only the real core shows: the megaAVR vector table at 0x200 (BOOTEND)
and CPUINT dispatch, USART3 on its ALT1 pins at the baud its BAUD register
really gives, the core's TCB3 millis interrupt, the port interrupts.

Needs avr-gcc, $W2R_VENDOR and yasimavr (pip; builds against libelf-dev);
skipped without them unless W2R_REQUIRE_TOOLCHAINS=1.
"""
from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

from toolchains import require_tool, skip_unless, vendor_dir

ROOT = Path(__file__).resolve().parents[1]
F_CPU = 16_000_000

# One simulated run (~7 s of CPU) that every test here reads: the slow tier.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def run():
    require_tool("avr-gcc")
    vendor_dir()
    skip_unless(importlib.util.find_spec("yasimavr") is not None,
                "yasimavr not installed (pip install yasimavr; it builds against libelf-dev)")
    sys.path.insert(0, str(ROOT / "bench"))
    import sim_avr4809
    return sim_avr4809.simulate(trace_ms=0, settle_ms=150, walk=True, watch_tx=True, wifi=True)


def config(name: str) -> int:
    text = (ROOT / "firmware" / "src" / "generated" / "w2r_config.h").read_text()
    return int(re.search(rf"\b{name} = (\w+?)U?L?;", text).group(1), 0)


def test_it_boots_and_identifies_itself_over_usart3(run):
    from w2r.codegen import load_spec
    ident = [run["dec"].values(f) for f in run["identify"]]
    assert ident, f"no identify frame from the simulated ATmega4809 ({len(run['frames'])} frames)"
    assert ident[0]["spec_hash"] == load_spec(str(ROOT / "gait.yaml")).spec_hash
    assert ident[0]["inner_hz"] == config("INNER_HZ")
    assert run["dec"].stats.crc_errors == 0


def test_usart3_bit_time_is_the_configured_baud(run):
    edges = run["tx_edges"]
    assert len(edges) > 200, "USART3's TXD pin (PB4, pin 27) hardly moved"
    gaps = [b - a for a, b in zip(edges, edges[1:]) if b - a < F_CPU // 1000]  # within frames
    bit = min(gaps)
    bits = sum(round(g / bit) for g in gaps)
    baud = F_CPU * bits / sum(gaps)
    assert abs(baud / config("BAUD") - 1) < 0.02, f"TXD runs at {baud:.0f} baud, not {config('BAUD')}"


def test_tcb3_millis_keeps_time(run):
    # t_ms in telemetry comes from the core's millis() (TCB3 interrupt);
    # the frames' arrival cycles are the simulated chip's own clock
    tel = [(c, run["dec"].values(f)["t_ms"]) for f, c in zip(run["frames"], run["frame_cycles"])
           if f.name == "telemetry"]
    assert len(tel) > 20
    (c0, t0), (c1, t1) = tel[0], tel[-1]
    rate = (t1 - t0) / ((c1 - c0) / (F_CPU / 1000))
    assert abs(rate - 1) < 0.02, f"millis() runs at {rate:.3f} x real time"


def test_port_and_usart_vectors_fire(run):
    # RXC: the host's set_mode was received and acknowledged; PORT: the
    # encoder edges moved the legs' counts (only the port handlers count)
    assert any(a["cmd_type"] == 0x81 and a["status"] == 0 for a in run["acks"]), run["acks"]
    tel = [run["dec"].values(f) for f in run["frames"] if f.name == "telemetry"]
    assert tel[-1]["mode"] == 1 and tel[-1]["fault"] == 0, tel[-1]
    assert len({t["front_cdeg"] for t in tel[-8:]} | {t["rear_cdeg"] for t in tel[-8:]}) > 1
    assert tel[-1]["enc_errors"] == 0


def test_the_wifi_link_streams_whole_telemetry_frames_to_the_nina(run):
    """The real program's own NINA driver (w2r_nina.cpp, w2r_wifi.cpp) on
    SPI0 beside the IMU, against bench/sim_avr4809.py's module model: it
    joins, opens its socket and, once a host's datagram came, sends it
    packets of the link's header and whole frames, the same bytes (CRC,
    sequence numbers) as on USART3."""
    from w2r.host.framing import FrameDecoder
    from w2r.host.wifi import HDR
    nina = run["nina"]
    assert len(nina.datagrams) >= 3, f"{nina.commands} commands to the NINA, {len(nina.datagrams)} packets"
    seqs, before_last = [], []
    for d in nina.datagrams:
        assert d[0] == ord("W") and d[1] in (0, 1), f"not the link's datagram (batch or announce): {d[:8].hex()}"
        dec = FrameDecoder(run["layout"])
        frames = list(dec.feed(d[HDR.size:]))
        assert frames and dec.stats.crc_errors == 0 and dec.stats.skipped == 0 and not dec.pending(), \
            f"not whole frames: {d.hex()}"
        assert d[1] == 0 or [f.name for f in frames] == ["identify"], "an announce is the identify frame alone"
        before_last = list(seqs)
        seqs += [f.seq for f in frames if f.name == "telemetry"]
    assert seqs and all((b - a) % 256 >= 1 for a, b in zip(seqs, seqs[1:])), seqs
    # the last packet may carry a frame whose serial bytes are still on the wire
    serial = {f.seq for f in run["frames"] if f.name == "telemetry"}
    assert set(before_last) <= serial, f"frames over WiFi that serial never carried: {sorted(set(before_last) - serial)}"


def test_the_port_handlers_count_each_legs_edges_with_their_sense(run):
    """The 4809's encoder handlers (assembly, w2r_encoder_ports.h): channel
    A leading B counts up, B leading A down (w2r_quadrature.h), one count per
    A edge at 2x decoding, for each leg on its own port. The lines are
    stepped by hand, the motors' edges off, and the counts read back from
    telemetry (each leg's angle, counts_to_cdeg)."""
    from w2r.codegen import load_spec
    model = load_spec(str(ROOT / "gait.yaml"))
    gray = ((0, 0), (1, 0), (1, 1), (0, 1))
    ms = F_CPU // 1000

    def angles():
        run["advance"](20 * ms, edges=False)
        t = [run["dec"].values(f) for f in run["frames"] if f.name == "telemetry"][-1]
        return t["front_cdeg"], t["rear_cdeg"]

    for i, leg in enumerate(model.legs):
        pins = run["legs"][i]
        per_count = 36000.0 / (leg.counts_per_rev * leg.decoding / 4.0)
        for sense in (1, -1):
            before = angles()
            for _ in range(8):   # two Gray cycles: 4 A edges at 2x decoding, 8 at 4x
                pins[2] = (pins[2] + sense) & 3
                pins[0].set_external_state("H" if gray[pins[2]][0] else "L")
                pins[1].set_external_state("H" if gray[pins[2]][1] else "L")
                run["advance"](ms, edges=False)
            after = angles()
            moved = after[i] - before[i]
            expect = sense * 8 * leg.decoding / 4.0 * per_count
            assert abs(moved - expect) <= per_count, \
                f"{leg.name} leg stepped {'forward' if sense > 0 else 'back'}: {moved} cdeg, not {expect:.0f}"
            assert after[1 - i] == before[1 - i], f"the {model.legs[1 - i].name} leg moved with the {leg.name}'s lines"

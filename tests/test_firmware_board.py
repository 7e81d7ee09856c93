"""Firmware against the real board's traps, as the HIL models them: the
megaAVR core's SPISettings conversion, the watchdog and reset cause, the
SPI bus that never completes (issue 10)."""

import ctypes
import os

import pytest

from cli_runs import hil_run
from w2r.codegen import load_spec
from w2r.hil import build as hilbuild
from w2r.hil.device import Device, config_from_spec
from w2r.hil.recording import load
from w2r.hil.session import Emulator, load_model
from w2r.host.framing import Encoder, FrameDecoder

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RECORDINGS = os.path.join(ROOT, "hil", "recordings")
WDRF, PORF = 0x08, 0x01
GIVE_UP = 3     # Controller::WATCHDOG_GIVE_UP: watchdog resets in a row before start-up leaves the IMU alone


@pytest.fixture(scope="module")
def spec():
    return load_model(None)


def rec(name):
    return load(os.path.join(RECORDINGS, name + ".csv"))


def frames(emu, data, decoder):
    return [(f.name, decoder.values(f)) for f in decoder.feed(data)]


class Run:
    """The firmware in the HIL, advanced in small steps, frames decoded."""

    def __init__(self, spec, name="walk", faults=()):
        model, path = spec
        self.emu = Emulator(rec(name), model, path, faults=faults)
        self.dec = FrameDecoder(self.emu.layout, directions=("device",))
        self.enc = Encoder(self.emu.layout)
        self.got = []
        self.emu.setup()

    def to(self, t_s):
        self.got += frames(self.emu, self.emu.advance(int(round(t_s * 1e6))), self.dec)

    def send_mode(self, mode):
        self.emu.send(self.emu.mode_frame(self.enc, mode))

    def named(self, name):
        return [v for n, v in self.got if n == name]


# ------------------------------------------------------------ SPI settings


@pytest.mark.slow
def test_shim_keeps_the_megaavr_spisettings_trap():
    # A sketch that configures the bus through SPI.beginTransaction(SPISettings)
    # gets SPI0 filled with stack bytes (core issue 106): the IMU reads absent.
    model = load_spec(os.path.join(ROOT, "gait.yaml"))
    lib = str(hilbuild.build("normal", sketch=True))
    results = {}
    for api in (0, 1):
        dev = Device(rec("roll"), config_from_spec(model), lib)
        dev.symbol(ctypes.c_uint8, "sk_spi_api").value = api
        dev.setup()
        results[api] = (dev.symbol(ctypes.c_uint8, "sk_who_am_i").value, dev.imu()["spi_errors"])
    assert results[0] == (0x69, 0), "SPI0 written directly: the chip answers"
    assert results[1][0] == 0xFF and results[1][1] > 0, "through the conversion: garbage settings"


def test_firmware_finds_the_imu_on_the_megaavr_core(spec):
    r = Run(spec, "roll")
    r.to(0.5)
    ident = r.named("identify")
    assert ident, "the firmware announced itself"
    tel = r.named("telemetry")
    faults = r.emu.layout["faults"]
    assert tel and all(faults[t["fault"]] == "none" for t in tel), "IMU present, no fault"
    imu = r.emu.dev.imu()
    assert imu["spi_errors"] == 0 and imu["xl_samples"] > 50


# ------------------------------------------------------------ watchdog, reset cause


def test_watchdog_runs_kicked_every_pass_and_power_on_is_reported(spec):
    r = Run(spec, "walk")
    r.to(1.0)
    wd = r.emu.dev.watchdog()
    assert 60000 <= wd["period_us"] <= 130000, "a 64-128 ms watchdog is on"
    clock = r.emu.dev.clock()
    assert wd["kicks"] == clock["loop_calls"], "kicked once per loop() pass"
    assert wd["resets"] == 0
    ident = r.named("identify")[0]
    assert ident["reset_cause"] == PORF


def test_spi_hang_ends_in_a_watchdog_reset_with_motors_off_within_the_period(spec):
    model, _ = spec
    hang = 1.0
    r = Run(spec, "walk", faults=[("spi-hang", None, hang)])
    r.send_mode("walk")
    r.to(hang)
    stby = model.driver["standby_pin"]
    dev = r.emu.dev
    assert dev.pin(stby)["level"] == 1, "walking: driver enabled before the hang"
    period = dev.watchdog()["period_us"] / 1e6
    t, first_reset = hang, None
    while t < hang + 0.3:
        t += 0.001
        r.to(t)
        wd = dev.watchdog()
        if wd["resets"] and first_reset is None:
            first_reset = wd["last_reset_us"] / 1e6
            # released at the reset; setup() again holds STBY low until the IMU answers
            assert dev.pin(stby)["level"] == 0
        if first_reset is not None:
            assert all(dev.leg(i)["drive"] == "standby" for i in (0, 1)), "t=%.3f" % t
    assert first_reset is not None, "the watchdog reset the hung firmware"
    # The last kick came at most one loop pass (< 2 ms) before the hang.
    assert hang < first_reset <= hang + period + 0.002
    # setup() waits on the bus too, so the watchdog resets it again, until
    # the third reset in a row: then start-up leaves the IMU alone and stays
    # stopped with it marked failed (it reset 79 times in 8 s before).
    r.to(hang + 1.5)
    assert dev.watchdog()["resets"] == GIVE_UP
    assert all(dev.leg(i)["drive"] == "standby" for i in (0, 1)) and dev.pin(stby)["level"] == 0
    tel = r.named("telemetry")
    k = next(i for i in range(1, len(tel)) if tel[i]["t_ms"] <= tel[i - 1]["t_ms"])   # its clock began again
    after = tel[k:]
    assert after and all(r.emu.layout["faults"][m["fault"]] == "imu_absent" for m in after)
    assert all(m["front_duty"] == m["rear_duty"] == 0 for m in after)
    ident = r.named("identify")
    assert ident[-1]["reset_cause"] & WDRF, "the last start says it came from the watchdog"


def test_after_a_watchdog_reset_identify_says_watchdog(spec):
    r = Run(spec, "walk", faults=[("spi-hang", None, 1.0)])
    r.to(1.1)
    assert r.emu.dev.watchdog()["resets"] >= 1
    r.emu.dev.fault_spi_hang(None)   # the bus recovers: the next start-up completes
    r.got.clear()
    r.to(1.5)
    ident = r.named("identify")
    assert ident and ident[-1]["reset_cause"] & WDRF
    assert r.emu.dev.watchdog()["rstfr"] == 0, "the firmware cleared RSTFR after reading it"
    tel = r.named("telemetry")
    assert tel and r.emu.layout["states"][tel[-1]["state"]] == "STOP", "restarted, holding still"


def test_cli_spi_hang_reports_the_watchdog_reset(tmp_path):
    out = tmp_path / "hang.csv"
    p = hil_run("--imu", os.path.join(RECORDINGS, "walk.csv"), "--fault", "spi-hang@2", "--duration", "3",
                "--csv", out, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert f"watchdog: {GIVE_UP} resets, the last at " in p.stdout
    assert "device: reset watchdog," in p.stdout
    assert "fault imu_absent reported by the firmware (in STOP; device time since restart 1)" in p.stdout
    lines = [x for x in out.read_text().splitlines() if not x.startswith("#")]
    cols = lines[0].split(",")
    rows = [dict(zip(cols, ln.split(","))) for ln in lines[1:]]
    k = next(i for i in range(1, len(rows)) if float(rows[i]["t_s"]) <= float(rows[i - 1]["t_s"]))
    assert float(rows[k - 1]["t_s"]) < 2.0 + 0.02, "nothing from the hung firmware"
    # the log shows the fault and duty 0 after the restart (it ended at the hang with fault none)
    assert all(r["fault"] == "imu_absent" and r["front_duty"] == r["rear_duty"] == "0.0000" for r in rows[k:])
    assert float(rows[-1]["t_s"]) > 0.5, "telemetry goes on after the give-up"


# ------------------------------------------------------------ homing

STOP_COMPLIANCE_DEG = 1.0  # spring-damper stops (hil/device.py PLANT_DEFAULTS)


def run_walk(spec, leg_start):
    from w2r.hil.session import replay
    model, path = spec
    recording = rec("walk")
    emu = Emulator(recording, model, path, leg_start=leg_start)
    result = replay(emu, recording.modes, 6.0)
    return emu, result


@pytest.mark.parametrize("front,rear", [(20, -5), (0, 0), (40, 30), (-10, 44)])
def test_homing_from_any_start_then_targets_are_true_angles(spec, front, rear):
    model, _ = spec
    emu, r = run_walk(spec, {"front": front, "rear": rear})
    assert r.homed_s is not None and r.homed_s < 1.5, "both legs homed soon after start-up"
    cols = r.columns
    rows = [dict(zip(cols, ln.split(","))) for ln in r.lines]
    # walking follows homing: the gait's own states, no fault
    assert ("A", "B") in [(a, b) for _, a, b in r.transitions]
    assert all(x["fault"] == "none" for x in rows)
    # the firmware's angle is the plant's angle (the zero is the true one),
    # compared once the legs hold still after a stop ...
    dec = FrameDecoder(emu.layout, directions=("device",))
    emu.send(emu.mode_frame(Encoder(emu.layout), "stop"))
    last = [dec.values(f) for f in dec.feed(emu.advance(6_500_000)) if f.name == "telemetry"][-1]
    for i, leg in enumerate(model.legs):
        plant = emu.dev.leg(i)
        assert last[f"{leg.name}_cdeg"] / 100 == pytest.approx(plant["angle_deg"], abs=0.5)
        # ... so the legs never went past their stops, wherever they started
        lo, hi = leg.range_deg
        assert lo - STOP_COMPLIANCE_DEG <= plant["min_seen_deg"] and plant["max_seen_deg"] <= hi + STOP_COMPLIANCE_DEG
    # targets of A (45, 45) are reached as angles of the real legs
    a_rows = [x for x in rows if x["state"] == "B"]
    assert a_rows and all(abs(float(x["front_deg"]) - 45) < 3 for x in a_rows[:3])


def test_walk_and_roll_refused_until_homed_then_accepted(spec):
    r = Run(spec, "walk")
    r.emu.dev.run_until(0.0)
    r.send_mode("walk")
    r.to(0.05)
    acks = r.named("ack")
    status = r.emu.layout["ack_status"]
    assert acks and status[acks[-1]["status"]][0] == "not_homed"
    tel = r.named("telemetry")
    assert tel[-1]["homed"] & 0x80, "homing is running"
    r.to(1.0)
    assert r.named("telemetry")[-1]["homed"] == 0x03
    assert r.named("identify")[0]["homed"] in (0x80, 0x00), "identify at boot: not homed yet"
    r.got.clear()
    r.send_mode("walk")
    r.to(1.2)
    assert status[r.named("ack")[-1]["status"]][0] == "ok"


def test_home_command_rehomes(spec):
    # (the homing time-out is a unit test: firmware/test/test_controller.cpp)
    r = Run(spec, "walk")
    r.to(1.0)
    assert r.named("telemetry")[-1]["homed"] == 0x03
    r.emu.send(r.enc.encode("home"))
    r.to(1.05)
    status = r.emu.layout["ack_status"]
    assert status[r.named("ack")[-1]["status"]][0] == "ok"
    assert r.named("telemetry")[-1]["homed"] & 0x80
    r.to(2.0)
    assert r.named("telemetry")[-1]["homed"] == 0x03


# ------------------------------------------------------------ encoder port ISRs


def _walk_ports(tmp_path, decoding=None):
    """A walk run on the default spec, or on a copy with both legs' encoder_decoding set."""
    model, path = load_model(None)
    if decoding is not None:
        import re
        text = re.sub(r"(?m)^    encoder_decoding: .*\n", "", open(path).read())
        text = re.sub(r"(?m)^(    counts_per_rev: .*\n)", r"\1    encoder_decoding: %d\n" % decoding, text)
        assert text.count("encoder_decoding") == 2
        path = str(tmp_path / f"gait_{decoding}x.yaml")
        open(path, "w").write(text)
        model, path = load_model(path)
    recording = rec("walk")
    emu = Emulator(recording, model, path)
    from w2r.hil.session import replay
    r = replay(emu, recording.modes, 4.0)
    dec = FrameDecoder(emu.layout, directions=("device",))
    emu.send(emu.mode_frame(Encoder(emu.layout), "stop"))
    last = [dec.values(f) for f in dec.feed(emu.advance(4_500_000)) if f.name == "telemetry"][-1]
    return model, emu, r, last


def test_encoders_use_port_interrupts_not_attach_interrupt(tmp_path):
    model, emu, r, last = _walk_ports(tmp_path)
    dev = emu.dev
    edges = sum(dev.leg(i)["edges"] for i in (0, 1))
    wd = dev.watchdog()
    assert edges > 1000
    # every interrupting edge entered a port vector (edges during another
    # handler merge): all of them at 4x, A's at 2x (the default spec)
    share = model.legs[0].decoding / 4.0
    assert 0.9 * share * edges <= wd["port_isr_calls"] <= share * edges * 1.02 + 10
    for leg in model.legs:
        for pin in (leg.enc_a_pin, leg.enc_b_pin):
            assert dev.pin(pin)["mode"] == 2, "INPUT_PULLUP"
    assert dev.clock()["isr_calls"] == wd["port_isr_calls"], "no attachInterrupt handler ran"
    for i, leg in enumerate(model.legs):
        assert last[f"{leg.name}_cdeg"] / 100 == pytest.approx(dev.leg(i)["angle_deg"], abs=0.2)
    assert last["enc_errors"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("decoding", [2, 1])
def test_coarser_decoding_counts_true_angles_with_fewer_interrupts(tmp_path, decoding):
    model, emu, r, last = _walk_ports(tmp_path, decoding)
    assert all(leg.decoding == decoding for leg in model.legs)
    dev = emu.dev
    edges = sum(dev.leg(i)["edges"] for i in (0, 1))
    calls = dev.watchdog()["port_isr_calls"]
    assert calls <= edges * decoding / 4 * 1.05 + 10
    assert ("A", "B") in [(a, b) for _, a, b in r.transitions]
    # 2x: within a count or two. 1x drifts: a shaft that dithers across a
    # rising edge of A (a leg bouncing on its stop) counts that edge again
    # each time (the falling edge that would undo it has no interrupt), so
    # the spec documents 1x as unfit for legs that reverse at their stops.
    res = 360.0 / (model.legs[0].counts_per_rev * decoding / 4)
    tol = 0.2 + 2 * res if decoding == 2 else 1.5
    for i, leg in enumerate(model.legs):
        assert last[f"{leg.name}_cdeg"] / 100 == pytest.approx(dev.leg(i)["angle_deg"], abs=tol)


# ------------------------------------------------------------ command parser


def test_false_sync_with_a_large_len_does_not_swallow_stop(spec):
    # noise: a SYNC byte and LEN 57 (the largest payload), then a real stop;
    # the partial frame times out after its bytes stop and stop is obeyed
    r = Run(spec, "walk")
    r.to(1.0)
    r.send_mode("walk")
    r.to(1.5)
    assert r.emu.layout["states"][r.named("telemetry")[-1]["state"]] in ("A", "B", "C")
    r.got.clear()
    r.emu.send(bytes([0xA5, 57]) + r.enc.encode("set_mode", r.emu.layout["modes"].index("stop")))
    r.to(1.6)
    acks = r.named("ack")
    status = r.emu.layout["ack_status"]
    assert acks and status[acks[-1]["status"]][0] == "ok", "stop answered"
    tel = r.named("telemetry")
    assert r.emu.layout["states"][tel[-1]["state"]] == "STOP"
    assert tel[-1]["rx_errors"] >= 1, "the false frame is counted"

"""Arduino shim, LSM6DS3 model, leg plant and clock, exercised through the
shim self-test sketch (hil/native/test_sketch), built natively like the
firmware."""

import ctypes
import math
import os

import numpy as np
import pytest

from w2r.codegen import load_spec
from w2r.hil import build as hilbuild
from w2r.hil.device import Device, HilError, config_from_spec
from w2r.hil.recording import Recording, load

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RECORDINGS = os.path.join(ROOT, "hil", "recordings")

# One sketch build (~3 s of CPU) that every test here drives: the slow tier.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def model():
    return load_spec(os.path.join(ROOT, "gait.yaml"))


@pytest.fixture(scope="module")
def sketch_lib():
    return str(hilbuild.build("normal", sketch=True))


def make(model, lib, recording=None, **kw):
    recording = recording or load(os.path.join(RECORDINGS, "roll.csv"))
    who = kw.pop("who_am_i", None)
    cfg = config_from_spec(model, **kw)
    if who is not None:
        cfg.imu_who_am_i = who
    dev = Device(recording, cfg, lib)
    return dev


def sym(dev, ctype, name):
    return dev.symbol(ctype, name)


def constant_recording(values, duration=5.0, rate=833.0):
    t = np.arange(int(duration * rate) + 1) / rate
    return Recording("const", t, np.tile(np.asarray(values, dtype=float), (len(t), 1)))


def test_who_am_i_and_control_registers(model, sketch_lib):
    dev = make(model, sketch_lib)
    dev.setup()
    assert sym(dev, ctypes.c_uint8, "sk_who_am_i").value == 0x69
    # Read at once after power-up, while the chip boots: nothing valid.
    assert sym(dev, ctypes.c_uint8, "sk_who_am_i_at_reset").value == 0x00
    imu = dev.imu()
    assert imu["ctrl3_c"] == 0x44 and imu["odr_xl_hz"] == 208.0 and imu["odr_g_hz"] == 208.0
    assert imu["accel_fs_g"] == 4.0 and imu["gyro_fs_dps"] == 1000.0
    alt = make(model, sketch_lib, who_am_i=0x6A)
    alt.setup()
    assert sym(alt, ctypes.c_uint8, "sk_who_am_i").value == 0x6A


@pytest.mark.parametrize("absent", [0xFF, 0x00])
def test_absent_imu_reads_floating_bus(model, sketch_lib, absent):
    dev = make(model, sketch_lib)
    dev.fault_imu_absent(absent)
    dev.setup()
    dev.run_until(0.5)
    assert sym(dev, ctypes.c_uint8, "sk_who_am_i").value == absent
    # STATUS never shows both flags (0x00) or the read garbage is all ones
    # (0xFF passes the sketch's check, but no sample is ever latched).
    assert dev.imu()["xl_samples"] == 0


def test_samples_follow_the_configured_rate_and_full_scale(model, sketch_lib):
    r = load(os.path.join(RECORDINGS, "roll.csv"))
    dev = make(model, sketch_lib, r)
    dev.setup()
    dev.run_until(1.0)
    got = sym(dev, ctypes.c_uint32, "sk_samples").value
    assert got == 204  # one per 1/208 s grid point in (0.020, 1]: the sketch configures after the 20 ms boot
    assert dev.imu()["xl_overwritten"] == 0, "the sketch reads every sample in time"
    # Reconfigure to 833 Hz, +-16 g, 2000 dps: rate and scaling change.
    sym(dev, ctypes.c_uint8, "sk_ctrl1_xl").value = 0x74
    sym(dev, ctypes.c_uint8, "sk_ctrl2_g").value = 0x7C
    sym(dev, ctypes.c_uint8, "sk_reconfigure").value = 1
    dev.run_until(2.0)
    assert sym(dev, ctypes.c_uint32, "sk_samples").value - got == pytest.approx(833, abs=1)
    imu = dev.imu()
    assert imu["accel_fs_g"] == 16.0 and imu["gyro_fs_dps"] == 2000.0
    # The registers hold the recording resampled at the last grid time,
    # scaled by the datasheet sensitivity.
    t_last = sym(dev, ctypes.c_uint32, "sk_last_sample_us").value
    k = math.floor(t_last * 833.0 / 1e6 + 1e-9)
    want = r.sample([k / 833.0])[0]
    raw = sym(dev, ctypes.c_int16 * 6, "sk_raw")
    gyro = [raw[i] * 0.070 for i in range(3)]
    accel = [raw[3 + i] * 0.488e-3 for i in range(3)]
    assert gyro == pytest.approx(list(want[3:]), abs=0.036)
    assert accel == pytest.approx(list(want[:3]), abs=0.245e-3)


def test_outputs_saturate_at_full_scale(model, sketch_lib):
    dev = make(model, sketch_lib, constant_recording([9.0, -9.0, 0.5, 3000.0, -3000.0, 10.0]))
    dev.setup()
    dev.run_until(0.15)  # past the gyroscope's turn-on (80 ms from its start at 20 ms)
    raw = list(sym(dev, ctypes.c_int16 * 6, "sk_raw"))
    assert raw[0:2] == [32767, -32768]          # gyro at 1000 dps full scale
    assert raw[2] == round(10.0 / 0.035)
    assert raw[3:5] == [32767, -32768]          # accel at 4 g
    assert raw[5] == round(0.5 / 0.122e-3)


def test_gyro_turn_on_samples_are_not_valid(model, sketch_lib):
    """The gyroscope's first samples after it leaves power-down (80 ms from
    CTRL2_G, hil/native/lsm6ds3.h) read 250 dps off on every axis; then the
    true rate."""
    dev = make(model, sketch_lib, constant_recording([0.0, 0.0, 1.0, 10.0, -20.0, 30.0]))
    dev.setup()
    dev.run_until(0.06)
    early = [v * 0.035 for v in list(sym(dev, ctypes.c_int16 * 6, "sk_raw"))[:3]]
    assert early == pytest.approx([260.0, 230.0, 280.0], abs=0.02)
    dev.run_until(0.2)
    late = [v * 0.035 for v in list(sym(dev, ctypes.c_int16 * 6, "sk_raw"))[:3]]
    assert late == pytest.approx([10.0, -20.0, 30.0], abs=0.02)


@pytest.mark.parametrize("skew", [0.05, -0.05])
def test_odr_clock_skew_changes_the_sample_interval(model, sketch_lib, skew):
    """A chip whose ODR oscillator runs 5 % fast (slow) delivers 5 % more
    (fewer) samples per second of the MCU's time."""
    dev = make(model, sketch_lib)
    dev.lib.hil_imu_set_odr_skew.argtypes = [ctypes.c_double]
    dev.lib.hil_imu_set_odr_skew(skew)
    dev.setup()
    dev.run_until(1.0)
    first = sym(dev, ctypes.c_uint32, "sk_samples").value
    dev.run_until(3.0)
    got = sym(dev, ctypes.c_uint32, "sk_samples").value - first
    assert got == pytest.approx(2 * 208 * (1 + skew), abs=1)
    assert dev.imu()["xl_overwritten"] == 0


def test_data_ready_line_and_flags(model, sketch_lib):
    dev = make(model, sketch_lib)
    dev.setup()
    dev.run_until(0.5)
    # The sketch samples INT1 before reading STATUS: every sample it read
    # was announced by the line, and reading cleared it.
    assert sym(dev, ctypes.c_uint32, "sk_int_samples").value == sym(dev, ctypes.c_uint32, "sk_samples").value
    assert dev.imu()["int1_level"] == 0


def test_imu_freeze_stops_new_samples(model, sketch_lib):
    dev = make(model, sketch_lib)
    dev.fault_imu_freeze(0.3)
    dev.setup()
    dev.run_until(1.0)
    assert sym(dev, ctypes.c_uint32, "sk_samples").value == math.floor(0.3 * 208) - 4  # none in the boot
    assert sym(dev, ctypes.c_uint32, "sk_last_sample_us").value <= 300000 + 25


def test_serial_echo_is_paced_by_the_baud_rate(model, sketch_lib):
    dev = make(model, sketch_lib)
    dev.setup()
    t0 = dev.now_us / 1e6  # setup() waited for the IMU's boot
    payload = bytes(range(256)) * 4
    dev.write(payload)
    dev.run_until(t0 + 0.05)
    got = dev.read()
    # 115200 baud = 11520 bytes/s: 576 byte times in 50 ms, minus the one
    # byte of reception before the first echo starts.
    assert 570 <= len(got) <= 576
    dev.run_until(t0 + 0.2)
    got += dev.read()
    assert got == payload
    stats = dev.serial_stats()
    assert stats["tx_overflows"] == 0 and stats["rx_overruns"] == 0 and stats["baud"] == 115200


def test_tx_ring_is_63_bytes_and_overflow_is_counted(model, sketch_lib):
    dev = make(model, sketch_lib)
    dev.setup()
    sym(dev, ctypes.c_uint16, "sk_blast").value = 100
    dev.run_until(dev.now_us / 1e6 + 0.001)
    stats = dev.serial_stats()
    assert stats["tx_ring_max"] == 63
    assert stats["tx_overflows"] == 100 - 63
    dev.run_until(0.1)
    assert dev.read() == b"x" * 63   # nothing blocked, nothing else lost


def test_constant_duty_drives_leg_to_the_stop_and_it_holds(model, sketch_lib):
    dev = make(model, sketch_lib)
    dev.setup()
    duty = sym(dev, ctypes.c_int16 * 2, "sk_duty")
    duty[0] = 150
    dev.run_until(0.1)
    # Near no-load speed after a few time constants: 360 deg/s at 6 V,
    # scaled by 150/255 x 7.4 V, less friction.
    speed = dev.leg(0)["rate_dps"]
    assert 220 < speed < 265
    dev.run_until(1.0)
    leg = dev.leg(0)
    assert 45.0 < leg["angle_deg"] < 45.6, "pressed slightly into the 45 deg stop"
    assert abs(leg["rate_dps"]) < 0.01
    assert leg["drive"] == "forward"
    # The sketch's ISR decoder saw every edge the encoder emitted.
    counts = sym(dev, ctypes.c_int32 * 2, "sk_counts")
    assert counts[0] == leg["counts"] == round(leg["angle_deg"] * 9818 / 360)
    assert sym(dev, ctypes.c_int32 * 2, "sk_illegal")[0] == 0
    assert dev.leg(1)["angle_deg"] == 0.0, "the other leg is braked and still"
    duty[0] = -255
    dev.run_until(2.0)
    assert -10.6 < dev.leg(0)["angle_deg"] < -10.0
    assert dev.leg(0)["min_seen_deg"] > -11.0


def test_a_timer_channel_left_on_overrides_a_port_write_on_a_driver_input(model, sketch_lib):
    """The firmware writes the driver's direction pins through OUTSET /
    OUTCLR (main.cpp's pin_write), without the core's turnOffPWM: on the
    chip a compare channel still enabled on such a pin keeps driving it, so
    the shim must show the channel there too, not the OUT bit."""
    dev = make(model, sketch_lib)
    dev.setup()
    sym(dev, ctypes.c_uint8, "sk_stop_mode").value = 3
    dev.run_until(0.1)
    assert dev.leg(0)["drive"] == "forward", "IN1 carries TCA0 WO2 at 200/256, IN2 low"


def test_pwm_pins_drive_from_their_timer_compare_channels(model, sketch_lib):
    """As the megaAVR core's analogWrite on the UNO WiFi Rev2 (pin 3 on TCB1,
    pin 9 on TCA0's WO0): 1..255 go to the pin's compare channel, 0 is a
    digital low with the channel off, and the motor sees the channel's
    compare / 256 (the variant's period 0xFF is 256 counts: 255 is 255/256)."""
    dev = make(model, sketch_lib)
    dev.setup()
    duty = sym(dev, ctypes.c_int16 * 2, "sk_duty")
    t = 0.05
    for value, expect in ((100, 100 / 256), (255, 255 / 256), (1, 1 / 256)):
        duty[0], duty[1] = value, -value
        t += 0.01
        dev.run_until(t)
        for leg, pin in ((0, 3), (1, 9)):
            assert dev.pin(pin)["pwm"] == value, (value, pin)
            assert abs(dev.leg(leg)["duty"]) == pytest.approx(expect), (value, pin)
    duty[0] = duty[1] = 0
    dev.run_until(t + 0.01)
    for pin in (3, 9):
        assert dev.pin(pin) == {"level": 0, "mode": 1, "pwm": -1}, pin


def test_standby_coasts_and_brake_stops_quickly(model, sketch_lib):
    def spin_down(mode):
        dev = make(model, sketch_lib)
        dev.setup()
        sym(dev, ctypes.c_int16 * 2, "sk_duty")[1] = 200
        dev.run_until(0.08)
        v0 = dev.leg(1)["rate_dps"]
        sym(dev, ctypes.c_uint8, "sk_stop_mode").value = mode
        dev.run_until(0.09)
        leg = dev.leg(1)
        return v0, leg
    v0, coast = spin_down(1)
    assert coast["drive"] == "standby" and coast["duty"] == 0.0 and coast["torque_nm"] == 0.0
    _, brake = spin_down(2)
    assert brake["drive"] == "brake"
    # Coasting only friction slows the leg; short brake adds back-EMF
    # torque (about a 20 ms time constant), so 10 ms later it is much slower.
    assert coast["rate_dps"] > 0.8 * v0
    assert brake["rate_dps"] < 0.7 * v0


def test_encoder_stuck_fault_stops_edges(model, sketch_lib):
    dev = make(model, sketch_lib)
    dev.fault_encoder_stuck("front", 0.05)
    dev.setup()
    sym(dev, ctypes.c_int16 * 2, "sk_duty")[0] = 150
    dev.run_until(0.5)
    leg = dev.leg(0)
    assert leg["angle_deg"] > 40, "the leg still moves"
    stuck = sym(dev, ctypes.c_int32 * 2, "sk_counts")[0]
    assert stuck == leg["counts"] < 0.5 * leg["angle_deg"] * 9818 / 360


def test_edges_pend_while_interrupts_are_disabled(model, sketch_lib):
    dev = make(model, sketch_lib)
    dev.setup()
    sym(dev, ctypes.c_int16 * 2, "sk_duty")[0] = 150
    sym(dev, ctypes.c_uint8, "sk_irq_off").value = 1
    dev.run_until(0.1)
    clock = dev.clock()
    assert clock["interrupts_enabled"] == 0 and clock["isr_deferred"] > 100
    counts = sym(dev, ctypes.c_int32 * 2, "sk_counts")
    assert counts[0] < 10, "no ISR ran while masked"
    sym(dev, ctypes.c_uint8, "sk_irq_off").value = 0
    dev.run_until(0.2)
    # One pending flag per pin: the edges merged, so the decoder lost track
    # (as a real AVR would) and resumes counting from there.
    assert counts[0] < dev.leg(0)["counts"]
    assert dev.clock()["interrupts_enabled"] == 1


def test_busy_wait_is_reported_not_hung(model, sketch_lib):
    dev = make(model, sketch_lib)
    dev.setup()
    sym(dev, ctypes.c_uint8, "sk_hang").value = 1
    with pytest.raises(HilError, match=r"loop\(\) did not return within 2.000 s"):
        dev.run_until(0.1)


def test_virtual_time_is_deterministic_and_chunk_independent(model, sketch_lib):
    def trace(chunks):
        dev = make(model, sketch_lib)
        dev.setup()
        sym(dev, ctypes.c_int16 * 2, "sk_duty")[0] = 120
        dev.write(b"ping")
        out = []
        for t in chunks:
            dev.run_until(t)
            out.append(dev.read())
        leg = dev.leg(0)
        return b"".join(out), leg["angle_deg"], leg["counts"], dev.clock()["loop_calls"], list(
            sym(dev, ctypes.c_int16 * 6, "sk_raw"))
    a = trace([0.3])
    b = trace([0.0123, 0.1, 0.25, 0.3])
    assert a == b
    assert a[0] == b"ping"


def test_two_devices_in_one_process_do_not_share_state(model, sketch_lib):
    a = make(model, sketch_lib)
    b = make(model, sketch_lib)
    a.setup()
    b.setup()
    sym(a, ctypes.c_int16 * 2, "sk_duty")[0] = 150
    a.run_until(0.2)
    b.run_until(0.2)
    assert a.leg(0)["angle_deg"] > 20 and b.leg(0)["angle_deg"] == 0.0

"""Validation in passes, ESPHome style: structure, wiring, gaits, model.

Each pass reports every problem it finds with a position in the YAML; a later
pass runs only over parts that survived the earlier ones, so one mistake is
reported once, where it was made.
"""
from __future__ import annotations

import math
import re

from . import board as boards
from . import geometry as geometry_mod
from . import guards
from . import parameters as parameters_mod
from . import tunables as tunables_mod
from .diag import Diagnostics
from .model import LEGS, Imu, Leg, ModeChange, Model, Param, Pid, State, Telemetry, Transition
from . import wifi as wifi_mod
from .protocol import EEPROM_MAX_PARAMS, TX_RING_BYTES, frame_bytes, messages
from .schema import MISSING, F, check_map, check_value, near, unknown_key
from . import yamlsrc
from .yamlsrc import LList, LMap

PIN = F("int", lo=0, hi=255)
MASSES_DEFAULT = {"chassis": 0.062, "front_legs": 0.062, "rear_legs": 0.056}
IMU_POSITION_DEFAULT = {"y": 0.0, "z": 0.0}

SCHEMA = {
    "robot": F("map", fields={
        "name": F("str", required=False, default="walk2roll"),
        "board": F("str", choices=tuple(boards.BOARDS)),
        "mass_kg": F("float", lo=0, hi=100, lo_open=True, unit="kg"),
        "length_m": F("float", lo=0, hi=10, lo_open=True, unit="m"),
        "battery_v": F("float", lo=0, hi=36, lo_open=True, unit="V"),
        "motor_stall_a": F("float", lo=0, hi=20, lo_open=True, unit="A"),
        "motors_per_leg": F("int", required=False, default=1, lo=1, hi=4),
        # Parts the physics twin places apart (paper, Section IV.A: empty
        # chassis 62 g, front legs 62 g, rear legs 56 g); the rest of mass_kg
        # (motors, board, batteries) is placed so the robot's CoM is
        # geometry.com_mm. Not firmware, so not in the spec hash.
        "masses_kg": F("map", required=False, default=dict(MASSES_DEFAULT), fields={
            part: F("float", required=False, default=kg, lo=0, hi=100, lo_open=True, unit="kg")
            for part, kg in MASSES_DEFAULT.items()}),
    }),
    "motor_driver": F("map", fields={
        "type": F("str", choices=("tb6612fng",)),
        "standby_pin": PIN,
        "duty_limit": F("float", lo=0, hi=1, lo_open=True),
        "idle": F("str", required=False, default="brake", choices=("brake", "coast")),
    }),
    "legs": F("map", fields={name: F("map", fields={
        "in1_pin": PIN, "in2_pin": PIN, "pwm_pin": PIN, "enc_a_pin": PIN, "enc_b_pin": PIN,
        "counts_per_rev": F("int", lo=4, hi=1_000_000),
        "direction": F("int", choices=(1, -1)),
        "range_deg": F("list"),
        "tolerance_deg": F("float", lo=0, hi=20, lo_open=True, unit="deg"),
        # Edges counted per quadrature cycle: 4 (both channels, both edges),
        # 2 (channel A, both edges) or 1 (A rising). Fewer edges, fewer
        # interrupts, coarser counts (counts_per_rev stays the 4x figure).
        # 1x drifts a count each time the shaft dithers across a rising A
        # edge (no interrupt on the falling edge undoes it): not for legs
        # that reverse or bounce at their stops.
        "encoder_decoding": F("int", required=False, default=4, choices=(4, 2, 1)),
    }) for name in LEGS}),
    "imu": F("map", fields={
        "chip": F("str", choices=tuple(boards.WHO_AM_I)),
        "cs_pin": PIN, "int_pin": PIN,
        "odr_hz": F("float", choices=tuple(boards.ODR_CODES), unit="Hz"),
        "accel_fs_g": F("int", choices=tuple(boards.ACCEL_FS), unit="g"),
        "gyro_fs_dps": F("int", choices=tuple(boards.GYRO_FS), unit="deg/s"),
        "timeout_s": F("float", lo=0.001, hi=1.0, unit="s"),
        # LSM6DS3 SPI runs up to 10 MHz (datasheet); the megaAVR divides 16 MHz by powers of 2
        "spi_hz": F("int", required=False, default=8_000_000, choices=(1_000_000, 2_000_000, 4_000_000, 8_000_000)),
        "mounting": F("map", fields={"forward": F("str"), "up": F("str"), "pitch": F("str")}),
        # Where the chip sits in the body frame of geometry (y forward, z up,
        # origin at the body-box centre); the twin's accelerometer reads the
        # specific force there. Default: the body centre.
        "position_mm": F("map", required=False, default=dict(IMU_POSITION_DEFAULT), fields={
            axis: F("float", required=False, default=v, lo=-1000, hi=1000, unit="mm")
            for axis, v in IMU_POSITION_DEFAULT.items()}),
    }),
    "estimator": F("map", fields={
        "tau_s": F("float", lo=0.001, hi=10, unit="s"),
        "rollback_rate_dps": F("float", lo=0, hi=2000, lo_open=True, unit="deg/s"),
    }),
    "pid": F("map", fields={name: F("map", fields={
        "kp": F("float", lo=0, hi=2), "ki": F("float", lo=0, hi=5), "kd": F("float", lo=0, hi=0.1),
        "output_limit": F("float", lo=0, hi=1, lo_open=True),
        "integral_limit": F("float", lo=0, hi=1),
        # The derivative acts on the leg's measured motion over this window
        # (w2r_pid.h). kd = 0.0055 duty per deg/s is ~100 PWM steps per
        # encoder count per 1 ms tick at the default decoding (13.6
        # counts/deg; ~51 at 4x): differenced over one tick, each count of a
        # creeping leg is a 40 % duty spike, a chatter. Over 4 ms a count
        # moves the duty by a quarter of that (~26 steps) while the rate lags
        # by 1.5 ms (half the window less half a tick), small against the
        # legs' ~20 ms motor time constant (hil/device.py). An 8 ms window
        # smoothed more but changed the twin's rolling: a heavier robot no
        # longer rolled slower (tests/test_twin_gait.py). 0.001 s = no filter.
        "d_window_s": F("float", required=False, default=0.004, lo=0.001, hi=0.032, unit="s"),
        # Within this many degrees of its target the leg is not driven (duty
        # 0, the driver's idle) and the integral is held (w2r_pid.h). Holding
        # a reached leg against the ground's load was ~19 % of a tuned
        # roll's eq. (4) energy (docs/design-analysis.md). 0 = off.
        "deadband_deg": F("float", required=False, default=0.0, lo=0, hi=20, unit="deg"),
    }) for name in LEGS}),
    "loops": F("map", fields={"inner_hz": F("int", lo=1000, hi=4000, unit="Hz")}),
    "safety": F("map", fields={
        "stall_s": F("float", lo=0.05, hi=10, unit="s"),
        # Effort with no motion below saturation: |duty| at or above
        # stall_effort (fraction of full PWM) for stall_effort_s while the
        # encoder stands still is a stall too (a dead encoder the PID pushes
        # against just under its clamp).
        "stall_effort": F("float", required=False, default=0.35, lo=0, hi=1, lo_open=True),
        "stall_effort_s": F("float", required=False, default=1.0, lo=0.05, hi=10, unit="s"),
        # Link watchdog: once a host has spoken, no frame from it for this
        # long stops the robot (fault link_lost). Absent: off, so a robot can
        # run untethered (modes.program). The monitor sends heartbeats at a
        # quarter of it; 0.1 s leaves those 25 ms, a few USB frames.
        "link_timeout_s": F("float", required=False, default=None, lo=0.1, hi=60, unit="s"),
    }),
    # The network and the command key, by `!secret NAME` (codegen/wifi.py
    # checks the section: its values never enter the model).
    "wifi": F("any", required=False, default=None),
    "telemetry": F("map", required=False, default=None, fields={
        "baud": F("int", required=False, default=115200,
                  choices=(9600, 19200, 38400, 57600, 115200, 230400, 250000, 500000, 1000000)),
        "rate_hz": F("float", required=False, default=100.0, lo=1, hi=500, unit="Hz"),
        # Counters kept for the person reading the telemetry (no guard reads
        # them); listing them says a counter nobody reads is meant.
        "counters": F("list", required=False, default=None),
    }),
    # initial: the mode requested at start-up, once homing has finished
    # (stop: wait for the host); program: the mode changes the robot makes
    # on its own after it, in order (see _program).
    "modes": F("map", fields={"initial": F("str", required=False, default="stop"), "stop_state": F("str"),
                              "program": F("list", required=False, default=None)}),
    # Homing against a hard stop at start-up / on `home` (see _homing). No
    # section: the encoder zero is wherever the legs were at reset.
    "homing": F("map", required=False, fields={
        "duty": F("float", lo=0, hi=1, lo_open=True),
        "direction": F("str", choices=("close", "open")),
        "still_s": F("float", lo=0.01, hi=5, unit="s"),
        "timeout_s": F("float", lo=0.1, hi=60, unit="s"),
        "at_start": F("bool", required=False, default=True),
        "stop_deg": F("map", fields={name: F("float", unit="deg") for name in LEGS}),
    }),
    "gaits": F("map", fields=None),    # checked by the gait pass
    "geometry": F("map", required=False, fields=None),  # w2r.codegen.geometry
    # Named guard constants and the run-time tunables (w2r.codegen.tunables).
    "constants": F("map", required=False, fields=None),
    "tunables": F("map", required=False, fields=None),
    # The twin's scenario set for `w2r-design tune` (not firmware, not in the
    # spec hash; w2r.codegen.tunables.read_scenarios).
    "scenarios": F("list", required=False, default=None),
    # The HIL's leg model (w2r-hil); not firmware, so not in the spec hash.
    # Unset keys take the defaults documented in hil/device.py PLANT_DEFAULTS.
    "plant": F("map", required=False, fields={
        "rated_v": F("float", required=False, lo=0, lo_open=True, unit="V"),
        "stall_torque_nm": F("float", required=False, lo=0, lo_open=True, unit="N m"),
        "no_load_rpm": F("float", required=False, lo=0, lo_open=True, unit="rpm"),
        "gear_ratio": F("float", required=False, lo=1, unit=""),
        "leg_inertia_kgm2": F("float", required=False, lo=0, lo_open=True, unit="kg m^2"),
        "rotor_inertia_kgm2": F("float", required=False, lo=0, unit="kg m^2"),
        "viscous_nms": F("float", required=False, lo=0, unit="N m s"),
        "friction_nm": F("float", required=False, lo=0, unit="N m"),
        "stop_stiffness_nm_per_rad": F("float", required=False, lo=0, lo_open=True, unit="N m/rad"),
        "stop_damping_nms": F("float", required=False, lo=0, unit="N m s"),
    }),
    # The twin's world and sensor figures that are the robot's, not the
    # experiment's (w2r-hil; not firmware, not in the spec hash). Unset keys
    # take hil/twin/mjcf.py's defaults; `--friction` overrides floor_friction.
    "twin": F("map", required=False, fields={
        "floor_friction": F("float", required=False, lo=0, hi=5, lo_open=True),
        "contact_timeconst_s": F("float", required=False, lo=0.0005, hi=0.1, unit="s"),
        "contact_dampratio": F("float", required=False, lo=0.1, hi=10),
        "imu_tilt_deg": F("float", required=False, lo=-20, hi=20, unit="deg"),
        "imu_accel_bias_g": F("float", required=False, lo=-0.5, hi=0.5, unit="g"),
        "imu_gyro_bias_dps": F("float", required=False, lo=-50, hi=50, unit="deg/s"),
        "imu_accel_delay_periods": F("float", required=False, lo=0, hi=5),
        "imu_gyro_delay_periods": F("float", required=False, lo=0, hi=5),
        "gear_backlash_deg": F("float", required=False, lo=0, hi=10, unit="deg"),
        "battery_internal_ohm": F("float", required=False, lo=0, hi=5, unit="ohm"),
    }),
    # Where each physical value comes from (w2r.codegen.parameters).
    "parameters": F("map", required=False, fields=None),
}

GAIT_FIELDS = {"upright": F("str"), "states": F("map", fields=None)}
STATE_FIELDS = {"targets": F("map", fields=None), "entry": F("list", required=False, default=None),
                "transitions": F("list", required=False, default=None)}
AXES = ("+x", "-x", "+y", "-y", "+z", "-z")
MODE_IDS = ("stop", "walk", "roll")

# Names become C++ identifiers (STATE_<NAME>, COUNTER_<NAME>, ctr_<name>)
# that avr-gcc 5.4 must accept: ASCII only, and distinct once upper-cased.
NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z", re.ASCII)
MAX_NAME = 32
# STATE_COUNT / COUNTER_COUNT end the enums, STATE_NAMES is the name table.
GENERATED_SUFFIXES = {"state": ("COUNT", "NAMES"), "counter": ("COUNT",)}
GUARD_WORDS = ("and", "or", "not", "true", "false", "abs")
# Table indices are uint8_t; state id 255 is kept free (tests assert < 255).
MAX_STATES = 254
MAX_TRANSITIONS = 255
MAX_ACTIONS = 255
# Below this fraction of the battery a leg cannot move: 10 % of 7.4 V is
# 0.74 V, under what small gearmotors need to break away (the HIL plant's
# default friction of 0.02 N m against 0.35 N m at 6 V is 6 %).
MIN_DRIVE = 0.10
# Homing's time-out covers the travel to the stop and the still time there:
# standing still may take at most half of it, leaving the other half for the
# travel (the 55 deg at the default 0.3 duty take under 0.5 s of the 3 s).
HOMING_STILL_SHARE = 0.5
# Longest derivative window the firmware keeps (w2r_pid.h: 32 ticks of
# per-tick differences capped at 1023 counts still sum inside int16).
PID_D_WINDOW_MAX = 32
# The IMU must be silent for two whole sample periods before it counts as
# gone, so one late data-ready edge never faults a healthy sensor.
TIMEOUT_PERIODS = 2


def _name_problem(name, kind: str):
    """Why a state or counter name cannot be used, or None."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        return f"{kind} name {name!r} must be an ASCII identifier (letters A-Z, a-z, digits, _; not starting with a digit)"
    if len(name) > MAX_NAME:
        return f"{kind} name '{name[:MAX_NAME]}...' is longer than {MAX_NAME} characters"
    if name.upper() in GENERATED_SUFFIXES[kind]:
        return f"{kind} name '{name}' would collide with the generated {kind.upper()}_{name.upper()}"
    return None


class _Pass:
    def __init__(self, diag: Diagnostics, doc: LMap):
        self.diag = diag
        self.doc = doc
        # Which constants the guards use, for tunables.finish's "not used by
        # any guard": a state left out for an error elsewhere (a target out
        # of range) still names its constants in its guards, and a guard
        # that did not compile (a misspelled name) hides its uses, so that
        # check would only echo the root cause.
        self.orphan_transitions: list = []
        self.guard_errors = 0

    def node(self, *path):
        n = self.doc
        for p in path:
            if not isinstance(n, LMap) or p not in n:
                return None
            n = n[p]
        return n

    def pos(self, *path):
        parent = self.node(*path[:-1])
        if isinstance(parent, LMap):
            return parent.pos(path[-1])
        return (1, 1)


def _structure(p: _Pass) -> dict:
    doc = p.doc
    if not isinstance(doc, LMap):
        p.diag.error((1, 1), "the spec must be a mapping of sections (robot, legs, imu, ...)")
        return {}
    clean = {}
    for key in doc:
        if key not in SCHEMA:
            unknown_key(p.diag, "", key, doc, SCHEMA)
    for name, spec in SCHEMA.items():
        if name not in doc:
            if spec.required:
                p.diag.error((1, 1), f"section '{name}' is required but missing")
            continue
        if spec.fields is None and spec.kind == "map":
            if not isinstance(doc[name], LMap):
                p.diag.error(doc.pos(name), f"{name} must be a mapping")
            continue
        v = check_value(p.diag, name, doc[name], spec, doc.pos(name))
        if v is not MISSING:
            clean[name] = v
    if "telemetry" not in doc:
        clean["telemetry"] = {"baud": 115200, "rate_hz": 100.0}
    return clean


def _legs(p: _Pass, clean: dict):
    legs = []
    for name in LEGS:
        c = clean.get("legs", {}).get(name)
        if not c or len(c) < len(SCHEMA["legs"].fields[name].fields):
            legs.append(None)
            continue
        rng = p.node("legs", name, "range_deg")
        where = f"legs.{name}.range_deg"
        if (not isinstance(rng, LList) or len(rng) != 2 or
                any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in rng)):
            p.diag.error(p.pos("legs", name, "range_deg"), f"{where} must be a list of two numbers [min, max] in degrees")
            legs.append(None)
            continue
        lo, hi = float(rng[0]), float(rng[1])
        if not (lo < 0 < hi) or lo < -90 or hi > 180:
            p.diag.error(p.pos("legs", name, "range_deg"),
                         f"{where} = [{lo:g}, {hi:g}] must satisfy -90 <= min < 0 < max <= 180 (0 is the closed leg)")
            legs.append(None)
            continue
        # the firmware counts encoder_decoding/4 of the 4x figure (Leg.counts_per_deg):
        # judged on the 4x figure alone, 180 at 2x passed and the twin stalled in R1
        dec = c["encoder_decoding"]
        cpd = c["counts_per_rev"] * dec / 4.0 / 360.0
        cpos = p.pos("legs", name, "counts_per_rev")
        if c["tolerance_deg"] * cpd < 1:
            p.diag.error(cpos, f"legs.{name}.counts_per_rev = {c['counts_per_rev']} at encoder_decoding {dec} "
                         f"gives {cpd:.3g} counts per degree: "
                         f"the {c['tolerance_deg']:g} deg tolerance band is narrower than one encoder count "
                         f"(needs at least {math.ceil(360 * 4 / dec / c['tolerance_deg'])} counts per revolution)")
            legs.append(None)
            continue
        if max(-lo, hi) * cpd > 32767:
            p.diag.error(cpos, f"legs.{name}.counts_per_rev = {c['counts_per_rev']}: a target of {max(-lo, hi):g} deg "
                         f"is {max(-lo, hi) * cpd:.0f} counts, more than the firmware's int16 targets hold (32767)")
            legs.append(None)
            continue
        legs.append(Leg(name, c["in1_pin"], c["in2_pin"], c["pwm_pin"], c["enc_a_pin"], c["enc_b_pin"],
                        c["counts_per_rev"], c["direction"], (lo, hi), c["tolerance_deg"], c["encoder_decoding"]))
    return legs


def _wiring(p: _Pass, clean: dict, legs) -> None:
    bname = clean.get("robot", {}).get("board")
    board = boards.BOARDS.get(bname)
    if board is None:
        return
    used: dict = {}

    def use(pin, path, what, pwm=False, internal=False):
        where = ".".join(path)
        pos = p.pos(*path)
        if not internal:
            if pin not in board.digital_pins:
                p.diag.error(pos, f"{where} = {pin}: {board.name} has no digital pin {pin} (0-{max(board.digital_pins)})")
                return
            if pin in board.reserved:
                p.diag.error(pos, f"{where} = {pin} is reserved for {board.reserved[pin]}")
                return
        if pwm and pin not in board.pwm_pins:
            p.diag.error(pos, f"{where} = {pin} has no PWM on {board.name}; use one of "
                         + ", ".join(map(str, sorted(board.pwm_pins))))
        if pin in used:
            first_path, first_pos = used[pin]
            p.diag.error(pos, f"pin {pin} is used twice: {where} and {first_path} (line {first_pos[0]})")
        else:
            used[pin] = (where, pos)

    drv = clean.get("motor_driver", {})
    if "standby_pin" in drv:
        use(drv["standby_pin"], ("motor_driver", "standby_pin"), "standby")
    for leg in legs:
        if leg is None:
            continue
        for f in ("in1_pin", "in2_pin", "pwm_pin", "enc_a_pin", "enc_b_pin"):
            use(getattr(leg, f), ("legs", leg.name, f), f, pwm=(f == "pwm_pin"))
    imu = clean.get("imu", {})
    for f, fixed in (("cs_pin", board.imu_cs_pin), ("int_pin", board.imu_int_pin)):
        if f in imu:
            if imu[f] != fixed:
                p.diag.error(p.pos("imu", f), f"imu.{f} = {imu[f]}: the on-board IMU's {f[:-4]} line is pin {fixed} on {board.name}")
            else:
                use(imu[f], ("imu", f), f, internal=True)


def _imu(p: _Pass, clean: dict):
    c = clean.get("imu", {})
    m = c.get("mounting")
    if not m or len(c) < len(SCHEMA["imu"].fields) or len(m) < 3 or len(c["position_mm"]) < 2:
        return None
    ok = True
    for k in ("forward", "up", "pitch"):
        if m[k] not in AXES:
            p.diag.error(p.pos("imu", "mounting", k), f"imu.mounting.{k} = '{m[k]}' must be one of {', '.join(AXES)}")
            ok = False
    if ok and len({m[k][1] for k in ("forward", "up", "pitch")}) != 3:
        p.diag.error(p.pos("imu", "mounting"), "imu.mounting: forward, up and pitch must be three different IMU axes")
        ok = False
    if ok:
        # The estimator takes theta_G from atan2(forward, up) and its rate
        # from the pitch gyro: the three must be a right-handed set, pitch =
        # forward x up, or the gyro integrates against the accelerometer.
        def vec(a):
            v = [0, 0, 0]
            v["xyz".index(a[1])] = 1 if a[0] == "+" else -1
            return v
        f, u = vec(m["forward"]), vec(m["up"])
        cross = [f[1] * u[2] - f[2] * u[1], f[2] * u[0] - f[0] * u[2], f[0] * u[1] - f[1] * u[0]]
        if cross != vec(m["pitch"]):
            want = ("+" if sum(cross) > 0 else "-") + "xyz"[[abs(x) for x in cross].index(1)]
            p.diag.error(p.pos("imu", "mounting", "pitch"),
                         f"imu.mounting is left-handed: forward ({m['forward']}) x up ({m['up']}) = {want}, "
                         f"so pitch must be {want}, not {m['pitch']} (the gyro would turn theta_G the wrong way)")
            ok = False
    if not ok:
        return None
    odr_code = boards.ODR_CODES[c["odr_hz"]]
    a_bits, a_sens = boards.ACCEL_FS[c["accel_fs_g"]]
    g_bits, g_sens = boards.GYRO_FS[c["gyro_fs_dps"]]
    odr = c["odr_hz"]
    if c["timeout_s"] < TIMEOUT_PERIODS / odr:
        p.diag.error(p.pos("imu", "timeout_s"), f"imu.timeout_s = {c['timeout_s']:g} s is shorter than {TIMEOUT_PERIODS} "
                     f"sample periods at imu.odr_hz = {odr:g} ({TIMEOUT_PERIODS / odr * 1000:.3g} ms): "
                     "a healthy IMU would be reported missing")
        return None
    if odr > 416:
        p.diag.warn(p.pos("imu", "odr_hz"), f"imu.odr_hz = {odr:g} runs the outer loop that often; above 416 Hz "
                    "the estimator and gait step take a large share of the AVR")
    return Imu(c["chip"], c["cs_pin"], c["int_pin"], c["spi_hz"], odr, c["accel_fs_g"], c["gyro_fs_dps"], c["timeout_s"],
               m["forward"], m["up"], m["pitch"], boards.WHO_AM_I[c["chip"]],
               (odr_code << 4) | a_bits, (odr_code << 4) | g_bits, a_sens, g_sens,
               (c["position_mm"]["y"], c["position_mm"]["z"]))


def _masses(p: _Pass, clean: dict) -> None:
    robot = clean.get("robot", {})
    parts = robot.get("masses_kg")
    if parts is None or len(parts) < len(MASSES_DEFAULT) or "mass_kg" not in robot:
        return
    total = sum(parts.values())
    if total > robot["mass_kg"]:
        # a block mapping's own position is its first entry: point at the key
        where = p.node("robot").keypos("masses_kg") if p.node("robot", "masses_kg") is not None else p.pos("robot", "mass_kg")
        p.diag.error(where, f"robot.masses_kg: chassis + front_legs + rear_legs = {total:g} kg exceeds "
                     f"robot.mass_kg = {robot['mass_kg']:g} kg (the rest of mass_kg is the motors, board and batteries)")


def _imu_position(p: _Pass, imu, geometry) -> None:
    if imu is None or geometry is None:
        return
    y, z = imu.position_mm
    w, h = geometry.body_width_mm, geometry.body_height_mm
    if abs(y) > w / 2 or abs(z) > h / 2:
        where = p.pos("imu", "position_mm") if p.node("imu", "position_mm") is not None else p.pos("imu")
        p.diag.error(where, f"imu.position_mm = ({y:g}, {z:g}) lies outside the {w:g} x {h:g} mm body box "
                     "(geometry.body_mm); the IMU is on the board inside the body")


# The driver's motor supply (VM) is robot.battery_v: outside its operating
# range the driver does not run the motors (undervoltage lockout below,
# damage above). Toshiba TB6612FNG datasheet: VM 2.5-13.5 V (15 V absolute).
DRIVER_VM = {"tb6612fng": (2.5, 13.5)}


def _pids(p: _Pass, clean: dict):
    out = []
    vbat = clean.get("robot", {}).get("battery_v")
    vm = DRIVER_VM.get(clean.get("motor_driver", {}).get("type"))
    if vbat is not None and vm and not vm[0] <= vbat <= vm[1]:
        p.diag.error(p.pos("robot", "battery_v"), f"robot.battery_v = {vbat:g} V is outside the "
                     f"{clean['motor_driver']['type']}'s motor supply range, {vm[0]:g}-{vm[1]:g} V (its datasheet's "
                     f"VM operating range): the battery feeds the driver, which would not drive the legs' motors")
    duty = clean.get("motor_driver", {}).get("duty_limit")
    if duty is not None and duty < MIN_DRIVE:
        p.diag.error(p.pos("motor_driver", "duty_limit"), f"motor_driver.duty_limit = {duty:g} is below {MIN_DRIVE:g} "
                     f"({duty * 255:.3g} of 255 PWM steps): the legs' motors could not overcome their gearbox friction")
    for name in LEGS:
        c = clean.get("pid", {}).get(name)
        if not c or len(c) < 7:
            out.append(None)
            continue
        bad = False
        if c["kp"] == 0 and c["ki"] == 0:
            p.diag.error(p.pos("pid", name), f"pid.{name}: kp and ki are both 0, so the {name} leg is never driven "
                         "toward its target (kd acts on the measured motion only)")
            bad = True
        if c["output_limit"] < MIN_DRIVE and not (duty is not None and duty < MIN_DRIVE):
            p.diag.error(p.pos("pid", name, "output_limit"), f"pid.{name}.output_limit = {c['output_limit']:g} is below "
                         f"{MIN_DRIVE:g}: at that duty the {name} leg's motors cannot overcome their gearbox friction")
            bad = True
        if duty is not None and MIN_DRIVE <= duty < c["output_limit"]:
            p.diag.error(p.pos("pid", name, "output_limit"),
                         f"pid.{name}.output_limit = {c['output_limit']:g} exceeds motor_driver.duty_limit = {duty:g}")
            bad = True
        inner = clean.get("loops", {}).get("inner_hz")
        if inner and round(c["d_window_s"] * inner) > PID_D_WINDOW_MAX:
            p.diag.error(p.pos("pid", name, "d_window_s"), f"pid.{name}.d_window_s = {c['d_window_s']:g} s is "
                         f"{round(c['d_window_s'] * inner)} ticks at loops.inner_hz = {inner}; the firmware keeps at "
                         f"most {PID_D_WINDOW_MAX} ticks of the leg's motion")
            bad = True
        if c["integral_limit"] > c["output_limit"]:
            p.diag.error(p.pos("pid", name, "integral_limit"),
                         f"pid.{name}.integral_limit = {c['integral_limit']:g} exceeds its output_limit = {c['output_limit']:g}")
            bad = True
        leg = clean.get("legs", {}).get(name) or {}
        tol = leg.get("tolerance_deg")
        if tol is not None and c["deadband_deg"] > tol:
            # A leg idling inside the band must count as reached (|error| <=
            # tolerance), or a state waiting for {name}_reached would wait
            # for ever with the motor off.
            p.diag.error(p.pos("pid", name, "deadband_deg"),
                         f"pid.{name}.deadband_deg = {c['deadband_deg']:g} exceeds legs.{name}.tolerance_deg = {tol:g}: "
                         f"a leg left idle inside the band would never count as reached")
            bad = True
        out.append(None if bad else Pid(c["kp"], c["ki"], c["kd"], c["output_limit"], c["integral_limit"],
                                        c["d_window_s"], c["deadband_deg"]))
    return out


def make_signals(legs, imu, counters, rollback_dps) -> dict:
    S = guards.Signal
    gyro = imu.gyro_fs_dps if imu else 2000
    sig = {
        "theta_G": S("theta_G", "num", "deg", 100, -180, 180, "s.theta_G", "body angle, wrapped to (-180, 180]"),
        "omega_G": S("omega_G", "num", "deg/s", 100, -gyro, gyro, "s.omega_G", "body rate, positive = rolling back"),
        "t_state": S("t_state", "num", "s", 1000, 0, math.inf, "s.t_state", "time in the current state"),
        "rolling_back": S("rolling_back", "bool", cxx="s.rolling_back",
                          doc=f"omega_G > estimator.rollback_rate_dps ({rollback_dps:g} deg/s)"),
        "mode": S("mode", "mode", cxx="s.mode", doc="the requested mode"),
    }
    for i, name in enumerate(LEGS):
        leg = legs[i] if legs else None
        lo, hi = (leg.range_deg if leg else (-180, 180))
        sig[f"{name}_deg"] = S(f"{name}_deg", "num", "deg", 100, lo, hi, f"s.leg_deg[{i}]", f"{name} leg angle")
        sig[f"{name}_reached"] = S(f"{name}_reached", "bool", cxx=f"s.reached[{i}]",
                                   doc=f"{name} leg within its tolerance of its target")
    for i, c in enumerate(counters):
        sig[c] = S(c, "num", "count", 1, -32768, 32767, f"s.counters[{i}]", f"counter {c}",
                   ("int16_t",) + guards.INT16)
    return sig


def _gaits(p: _Pass, clean: dict, legs, imu):
    """Gaits, states, targets, entry actions; guards are compiled later."""
    g = p.node("gaits")
    if not isinstance(g, LMap):
        return None
    for mode in MODE_IDS:
        if mode not in g:
            p.diag.error(g.pos_self, f"gaits.{mode} is required (the modes are {', '.join(MODE_IDS)})")
    for key in g:
        if key not in MODE_IDS:
            unknown_key(p.diag, "gaits", key, g, MODE_IDS)
    raw_states = []   # (mode, name, LMap)
    uprights = {}
    seen_state: dict = {}
    for mode in [m for m in g if m in MODE_IDS]:   # file order: errors land on the later copy
        gnode = g[mode]
        where = f"gaits.{mode}"
        if not isinstance(gnode, LMap):
            p.diag.error(g.pos(mode), f"{where} must be a mapping with 'upright' and 'states'")
            continue
        gc = check_map(p.diag, where, gnode, GAIT_FIELDS)
        states = gnode.get("states") if "states" in gc else None
        if not isinstance(states, LMap):
            continue
        if not states:
            p.diag.error(gnode.pos("states"), f"{where}.states is empty")
        for sname, snode in states.items():
            problem = _name_problem(sname, "state")
            if problem:
                p.diag.error(states.keypos(sname), problem)
                continue
            if sname in seen_state:
                p.diag.error(states.keypos(sname), f"state '{sname}' is defined twice (also in gaits.{seen_state[sname][0]}, line {seen_state[sname][1][0]})")
                continue
            twin = next((n for n in seen_state if n.upper() == sname.upper()), None)
            if twin:
                p.diag.error(states.keypos(sname), f"state '{sname}' differs from state '{twin}' (line "
                             f"{seen_state[twin][1][0]}) only in case; both would be STATE_{sname.upper()}")
                continue
            if len(seen_state) == MAX_STATES:
                p.diag.error(states.keypos(sname), f"state '{sname}' is one too many: a spec has at most "
                             f"{MAX_STATES} states (state ids are bytes)")
                return None
            seen_state[sname] = (mode, states.keypos(sname))
            if not isinstance(snode, LMap):
                p.diag.error(states.pos(sname), f"{where}.states.{sname} must be a mapping with targets and transitions")
                continue
            raw_states.append((mode, sname, snode, states.keypos(sname)))
        if "upright" in gc:
            uprights[mode] = (gc["upright"], gnode.pos("upright"))

    names = [s[1] for s in raw_states]
    for mode, (name, pos) in uprights.items():
        if name not in names:
            p.diag.error(pos, f"gaits.{mode}.upright: unknown state '{name}'{near(name, names)}")
        elif seen_state[name][0] != mode:
            p.diag.error(pos, f"gaits.{mode}.upright: state '{name}' belongs to gaits.{seen_state[name][0]}")

    counters = []
    for mode, sname, snode, _ in raw_states:
        for act in (snode.get("entry") or []):
            if isinstance(act, LMap) and len(act) == 1:
                (op, cname), = act.items()
                if op in ("inc", "reset") and cname not in counters and _counter_problem(cname, counters) is None:
                    counters.append(cname)
    return raw_states, uprights, names, counters


BUILTIN_SIGNALS = tuple(make_signals(None, None, [], 0.0))
# What a mode change of modes.program reads besides the counters.
PROGRAM_SIGNALS = ("t_mode",)
MAX_PROGRAM = 255   # the program's index is a byte


def program_signals(counters) -> dict:
    S = guards.Signal
    sig = {"t_mode": S("t_mode", "num", "s", 1000, 0, math.inf, "s.t_mode",
                       "time since the program's current mode was requested (for the first change: since "
                       "modes.initial took effect after start-up homing)")}
    for i, c in enumerate(counters):
        sig[c] = S(c, "num", "count", 1, -32768, 32767, f"s.counters[{i}]", f"counter {c}",
                   ("int16_t",) + guards.INT16)
    return sig


def _may_hold(node, mode_idx: int):
    """Whether a lowered gait guard can hold while mode `mode_idx` is
    requested: False (never), True (always) or None (depends on sensors)."""
    if isinstance(node, guards.Const):
        return node.value
    if isinstance(node, guards.Cmp):
        if isinstance(node.left, guards.Name) and node.left.name == "mode" and isinstance(node.right, guards.Num):
            eq = mode_idx == int(node.right.value)
            return eq if node.op == "==" else not eq
        return None
    if isinstance(node, guards.Not):
        v = _may_hold(node.arg, mode_idx)
        return None if v is None else not v
    if isinstance(node, guards.BoolOp):
        vals = [_may_hold(a, mode_idx) for a in node.args]
        if node.op == "and":
            return False if False in vals else (True if all(v is True for v in vals) else None)
        return True if True in vals else (False if all(v is False for v in vals) else None)
    return None


def _closure(start, mode: str, mode_names, by_name, stop_state) -> set:
    """The states the gait can reach from `start` while `mode` is requested
    (a stop request sends every state outside the stop gait to stop_state)."""
    idx = list(mode_names).index(mode)
    seen = set(start)
    todo = list(start)
    while todo:
        s = by_name[todo.pop()]
        if mode == "stop" and s.mode != "stop":
            nxt = [stop_state]
        else:
            nxt = [t.target for t in s.transitions if _may_hold(t.compiled.tree, idx) is not False]
        for n in nxt:
            if n not in seen:
                seen.add(n)
                todo.append(n)
    return seen


def _program(p: _Pass, clean: dict, states, counters, mode_names, uprights):
    """modes.program: an ordered list of mode changes {to: MODE, when: GUARD},
    each taken once, in order, when its guard (over the counters and t_mode)
    holds. Checked by following the gait: which states the robot can be in
    while each mode is requested, and so which counters can still change."""
    node = p.node("modes", "program")
    modes = clean.get("modes", {})
    if node is None:
        return ()
    if not isinstance(node, LList):
        return ()   # check_map reported the type
    by_name = {s.name: s for s in states}
    stop_state = modes.get("stop_state")
    init_mode = modes.get("initial", "stop")
    start = uprights.get("stop", (None,))[0]
    if stop_state not in by_name or init_mode not in mode_names or start not in by_name:
        return ()
    signals = program_signals(counters)
    gait_signals = set(BUILTIN_SIGNALS)
    incremented: dict = {}
    for s in states:
        for op, c in s.entry:
            if op == "inc":
                incremented.setdefault(c, []).append(s.name)
    reach = _closure({start}, init_mode, mode_names, by_name, stop_state)
    mode, since = init_mode, "modes.initial"
    dead = None
    out = []
    if len(node) > MAX_PROGRAM:
        p.diag.error(node.pos(MAX_PROGRAM), f"modes.program has {len(node)} changes; at most {MAX_PROGRAM} "
                     "(the firmware's index is a byte)")
        return ()
    if not node:
        p.diag.error(p.pos("modes", "program"), "modes.program is empty: list mode changes "
                     "[{to: MODE, when: GUARD}, ...] or leave the key out")
        return ()
    for i, item in enumerate(node):
        w = f"modes.program[{i}]"
        if not isinstance(item, LMap):
            p.diag.error(node.pos(i), f"{w} must be a mapping {{to: MODE, when: GUARD}}")
            dead = dead or f"{w} is not a mode change"
            continue
        c = check_map(p.diag, w, item, {"to": F("str"), "when": F("str")})
        if "to" not in c or "when" not in c:
            dead = dead or f"{w} is incomplete"
            continue
        to = c["to"]
        if to not in mode_names:
            p.diag.error(item.pos("to"), f"{w}.to: unknown mode '{to}'{near(to, mode_names)} "
                         f"(modes: {', '.join(mode_names)})")
            dead = dead or f"{w} names no mode"
            continue
        if dead is not None:
            p.diag.error(item.pos_self, f"{w} is unreachable: {dead}, so the program never gets here")
            continue
        gpos = item.pos("when")
        text = c["when"]
        try:
            tree = guards.parse(text)
        except guards.GuardError as exc:
            p.diag.error(_guard_pos(p, gpos, text, exc.offset), f"{w}.when: {exc.message}")
            dead = f"{w} has no valid guard"
            continue
        bad = None
        for n in sorted(_guard_nodes(tree), key=lambda n: n.offset):
            if n.name in signals or n.name in GUARD_WORDS:
                continue
            reads = "a mode change reads the counters (" + (", ".join(counters) or "none in this spec") + \
                    ") and t_mode"
            if n.name in gait_signals:
                bad = (n.offset, f"'{n.name}' is a signal of the gaits' guards; {reads}")
            else:
                bad = (n.offset, f"unknown counter '{n.name}'{near(n.name, list(signals))}: {reads}")
            break
        if bad is None:
            try:
                comp = guards.compile_guard(text, signals, [])
            except guards.GuardError as exc:
                bad = (exc.offset, exc.message)
        if bad is not None:
            p.diag.error(_guard_pos(p, gpos, text, bad[0]), f"{w}.when: {bad[1]}")
            dead = f"{w} has no valid guard"
            continue
        read = comp.signals_used
        stuck = False
        for cname in [x for x in counters if x in read]:
            if cname not in incremented:
                p.diag.error(gpos, f"{w}.when reads counter '{cname}', which no state's entry increments "
                             f"(only reset), so it stays 0")
                stuck = True
        if stuck:
            dead = f"{w} waits on a counter that never changes"
            continue
        if to == mode:
            p.diag.error(item.pos("to"), f"{w}.to: the mode is already {mode} here ({since}), so this change "
                         "changes nothing")
            dead = f"{w} changes nothing"
            continue
        never = guards.never_holds(comp.tree, signals)
        if never:
            p.diag.error(gpos, f"{w}.when can never hold: {never}")
            dead = f"{w} can never happen"
            continue
        frozen = [x for x in counters if x in read and not any(s in reach for s in incremented[x])]
        if frozen and "t_mode" not in read:
            cname = frozen[0]
            p.diag.error(gpos, f"{w}.when waits on counter '{cname}', but while the mode is {mode} ({since}) the "
                         f"gait cannot reach {', '.join(incremented[cname])}, the state(s) that increment it")
            dead = f"{w} waits on a counter that cannot change in mode {mode}"
            continue
        nxt = _closure(reach | ({stop_state} if to == "stop" else set()), to, mode_names, by_name, stop_state)
        if to != "stop" and not any(by_name[n].mode == to for n in nxt):
            p.diag.error(item.pos("to"), f"{w}.to: no state of gaits.{to} can be reached from where the gait "
                         f"is while the mode is {mode} ({since}): the change would never take effect")
            dead = f"{w} never takes effect"
            continue
        out.append(ModeChange(to, text, comp, gpos))
        reach, mode, since = nxt, to, w
    return tuple(out)


def _guard_nodes(node, out=None) -> list:
    """Every Name node of a parsed (not yet lowered) guard."""
    out = [] if out is None else out
    if isinstance(node, guards.Name):
        out.append(node)
    elif isinstance(node, (guards.Abs, guards.Not)):
        _guard_nodes(node.arg, out)
    elif isinstance(node, guards.Cmp):
        _guard_nodes(node.left, out)
        _guard_nodes(node.right, out)
    elif isinstance(node, guards.BoolOp):
        for arg in node.args:
            _guard_nodes(arg, out)
    return out


def _counter_problem(name, counters):
    """Why `name` cannot be a new counter beside `counters`, or None."""
    problem = _name_problem(name, "counter")
    if problem:
        return problem
    if name in counters:
        return None
    if name in BUILTIN_SIGNALS or name in PROGRAM_SIGNALS:
        return f"'{name}' is a signal name; a counter of that name would hide the signal in every guard"
    if name.startswith("ctr_"):
        return f"counter name '{name}' may not start with 'ctr_' (the prefix of the counters' telemetry fields)"
    if name in GUARD_WORDS or name in MODE_IDS:
        return f"'{name}' is a word of the guard language; a counter cannot be named so"
    clash = next((c for c in counters if c.upper() == name.upper()), None)
    if clash:
        return f"counter '{name}' differs from counter '{clash}' only in case; both would be COUNTER_{name.upper()}"
    return None


def _states(p: _Pass, raw_states, uprights, names, counters, legs, signals, mode_names, constants=None):
    states = []
    n_tr = n_act = 0
    for mode, sname, snode, spos in raw_states:
        where = f"gaits.{mode}.states.{sname}"
        check_map(p.diag, where, snode, STATE_FIELDS)  # unknown keys, types
        targets = []
        tnode = snode.get("targets")
        if isinstance(tnode, LMap):
            for key in tnode:
                if key not in LEGS:
                    unknown_key(p.diag, f"{where}.targets", key, tnode, LEGS)
            for i, leg_name in enumerate(LEGS):
                if leg_name not in tnode:
                    p.diag.error(tnode.pos_self, f"{where}.targets.{leg_name} is required (degrees or 'hold')")
                    targets.append(None)
                    continue
                v = tnode[leg_name]
                tpos = tnode.pos(leg_name)
                if v == "hold":
                    targets.append("hold")
                elif isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    p.diag.error(tpos, f"{where}.targets.{leg_name} must be an angle in degrees or 'hold', not {v!r}")
                    targets.append(None)
                else:
                    leg = legs[i]
                    if leg and not (leg.range_deg[0] <= v <= leg.range_deg[1]):
                        p.diag.error(tpos, f"{where}.targets.{leg_name} = {v:g} deg is outside the leg's mechanical range "
                                     f"[{leg.range_deg[0]:g}, {leg.range_deg[1]:g}] (legs.{leg_name}.range_deg)")
                        targets.append(None)
                    else:
                        targets.append(float(v))
        elif "targets" in snode:
            p.diag.error(snode.pos("targets"), f"{where}.targets must be a mapping: {{front: DEG, rear: DEG}}")
        entry = []
        enode = snode.get("entry")
        if isinstance(enode, LList):
            for i, act in enumerate(enode):
                if not (isinstance(act, LMap) and len(act) == 1):
                    p.diag.error(enode.pos(i), f"{where}.entry[{i}] must be one action: {{inc: COUNTER}} or {{reset: COUNTER}}")
                    continue
                (op, cname), = act.items()
                if op not in ("inc", "reset"):
                    p.diag.error(act.keypos(op), f"{where}.entry[{i}]: unknown action '{op}'{near(str(op), ['inc', 'reset'])}")
                elif cname not in counters:
                    p.diag.error(act.pos(op), f"{where}.entry[{i}]: "
                                 f"{_counter_problem(cname, counters) or f'counter {cname!r} cannot be used'}")
                else:
                    n_act += 1
                    if n_act == MAX_ACTIONS + 1:
                        p.diag.error(act.pos(op), f"{where}.entry[{i}] is one action too many: a spec has at most "
                                     f"{MAX_ACTIONS} entry actions (their indices are bytes)")
                    entry.append((op, cname))
        transitions = []
        trnode = snode.get("transitions")
        if isinstance(trnode, LList):
            for i, tr in enumerate(trnode):
                tw = f"{where}.transitions[{i}]"
                if not isinstance(tr, LMap):
                    p.diag.error(trnode.pos(i), f"{tw} must be a mapping {{to: STATE, when: GUARD}}")
                    continue
                tc = check_map(p.diag, tw, tr, {"to": F("str"), "when": F("str")})
                if "to" in tc and tc["to"] not in names:
                    p.diag.error(tr.pos("to"), f"{tw}.to: unknown state '{tc['to']}'{near(tc['to'], names)}")
                    continue
                if "when" not in tc or "to" not in tc:
                    continue
                gpos = tr.pos("when")
                try:
                    comp = guards.compile_guard(tc["when"], signals, list(mode_names), constants)
                except guards.GuardError as exc:
                    p.diag.error(_guard_pos(p, gpos, tc["when"], exc.offset), f"{tw}.when: {exc.message}")
                    p.guard_errors += 1
                    continue
                reason = guards.never_holds(comp.tree, signals)
                if reason:
                    p.diag.warn(gpos, f"{tw}.when can never hold: {reason}")
                always = guards.always_holds(comp.tree, signals)
                if always and tc["to"] == sname:
                    # {to: S1, when: "true"} in S1: entered again at every
                    # step, its t_state and entry actions restart (the twin
                    # rolled 0.099 m of 1.094)
                    p.diag.error(gpos, f"{tw}.when always holds ({always}) and leads back to {sname}: the state "
                                 f"is entered again at every step and never left")
                elif always and i + 1 < len(trnode):
                    # the first guard that holds is taken: the rest are dead
                    # (t_state >= 0 first in S1: 0.016 m rolled of 1.094)
                    p.diag.error(gpos, f"{tw}.when always holds ({always}), so the "
                                 f"{len(trnode) - i - 1} transition(s) after it in {where} are never taken "
                                 f"(the first guard that holds wins)")
                n_tr += 1
                if n_tr == MAX_TRANSITIONS + 1:
                    p.diag.error(tr.pos_self, f"{tw} is one transition too many: a spec has at most "
                                 f"{MAX_TRANSITIONS} transitions (their indices are bytes)")
                transitions.append(Transition(tc["to"], tc["when"], comp, gpos))
        if None in targets or len(targets) != 2:
            p.orphan_transitions.extend(transitions)
            continue
        states.append(State(sname, mode, tuple(None if t == "hold" else t for t in targets),
                            tuple(entry), tuple(transitions), spos))
    return states


def _guard_pos(p: _Pass, pos, text: str, offset: int):
    """Map an offset inside a guard string to a column in the YAML line."""
    line, col = pos
    if any(c in text[:offset] for c in "\r\n"):
        return pos   # the guard spans lines; its start is the honest place
    lines = p.diag.lines_of(pos)   # the guard may be in a base spec (extends:)
    if 1 <= line <= len(lines):
        src = lines[line - 1]
        idx = src.find(text, col - 1)
        if idx >= 0:
            return yamlsrc.at(pos, line, idx + 1 + offset)
        if col - 1 < len(src) and src[col - 1] in "\"'":
            return yamlsrc.at(pos, line, col + 1 + offset)
    return pos


def _model_checks(p: _Pass, states, uprights, clean, mode_names):
    by_name = {s.name: s for s in states}
    modes = clean.get("modes", {})
    stop = modes.get("stop_state")
    init_mode = modes.get("initial")
    ok = True
    if init_mode is not None and init_mode not in mode_names:
        p.diag.error(p.pos("modes", "initial"), f"modes.initial: unknown mode '{init_mode}'{near(init_mode, mode_names)}")
        ok = False
    if stop is not None:
        if stop not in by_name:
            p.diag.error(p.pos("modes", "stop_state"), f"modes.stop_state: unknown state '{stop}'{near(stop, list(by_name))}")
            ok = False
        elif by_name[stop].mode != "stop":
            p.diag.error(p.pos("modes", "stop_state"), f"modes.stop_state: '{stop}' is not a state of gaits.stop")
            ok = False
    # An upright that is missing or names no state was reported where it is
    # written; the checks below would only repeat it (with no name to show).
    valid_up = {m: n for m, (n, _) in uprights.items() if n in by_name and by_name[n].mode == m}
    if not ok or init_mode is None or stop is None or init_mode not in valid_up:
        return
    for s in states:
        where = f"gaits.{s.mode}.states.{s.name}"
        if not s.transitions:
            p.diag.error(s.pos, f"{where} has no way out: it needs at least one transition")
        for t in s.transitions:
            dst = by_name.get(t.target)
            if dst is None or dst.mode == s.mode:
                continue
            up_src = valid_up.get(s.mode)
            up_dst = valid_up.get(dst.mode)
            if dst.mode == "stop":
                continue  # stopping is always allowed
            if (s.mode != "stop" and up_src is None) or up_dst is None:
                continue  # that gait's upright is already an error
            if s.mode != "stop" and s.name != up_src:
                p.diag.error(t.pos, f"mode change {s.mode} -> {dst.mode} from '{s.name}' must leave from the upright "
                             f"state '{up_src}' (gaits.{s.mode}.upright)")
            elif t.target != up_dst:
                p.diag.error(t.pos, f"mode change {s.mode} -> {dst.mode} must enter the upright state '{up_dst}', "
                             f"not '{t.target}'")
    # reachability from the power-up state (the stop gait's upright: modes.initial
    # is requested from there); a stop request reaches stop_state from anywhere
    start = valid_up.get("stop")
    if start is None:
        return
    seen, todo = {start, stop}, [start, stop]
    while todo:
        cur = by_name.get(todo.pop())
        for t in (cur.transitions if cur else ()):
            if t.target not in seen:
                seen.add(t.target)
                todo.append(t.target)
    for s in states:
        if s.name not in seen:
            p.diag.error(s.pos, f"state '{s.name}' is unreachable from the initial state '{start}'")


def _safety(p: _Pass, clean: dict, pids) -> None:
    eff = clean.get("safety", {}).get("stall_effort")
    if eff is None:
        return
    for name, pid in zip(LEGS, pids):
        if pid is not None and eff >= pid.output_limit:
            where = p.pos("safety", "stall_effort") if p.node("safety", "stall_effort") is not None else p.pos("safety")
            p.diag.error(where, f"safety.stall_effort = {eff:g} must be below pid.{name}.output_limit = "
                         f"{pid.output_limit:g}: at the clamp the saturation watch (stall_s) already decides")
            return


def _homing(p: _Pass, clean: dict, legs):
    """Cross-field checks of the homing section; returns it, or None when it
    is absent or incomplete. (A bad one is reported, and a spec with an
    error builds no model, so what it returns then is never read.)"""
    h = clean.get("homing")
    if not h or len(h) < len(SCHEMA["homing"].fields) or len(h.get("stop_deg", {})) < len(LEGS):
        return None
    duty = clean.get("motor_driver", {}).get("duty_limit")
    if duty is not None and h["duty"] > duty:
        p.diag.error(p.pos("homing", "duty"), f"homing.duty = {h['duty']:g} exceeds motor_driver.duty_limit = {duty:g}")
    if h["duty"] < MIN_DRIVE:
        p.diag.error(p.pos("homing", "duty"), f"homing.duty = {h['duty']:g} is below {MIN_DRIVE:g}: at that duty "
                     f"the legs' motors cannot overcome their gearbox friction, so homing never reaches a stop")
    if h["still_s"] >= h["timeout_s"]:
        p.diag.error(p.pos("homing", "still_s"), f"homing.still_s = {h['still_s']:g} s must be shorter than "
                     f"homing.timeout_s = {h['timeout_s']:g} s (the leg must stand still before the time-out)")
    elif h["still_s"] > HOMING_STILL_SHARE * h["timeout_s"]:
        p.diag.error(p.pos("homing", "still_s"), f"homing.still_s = {h['still_s']:g} s is more than half of "
                     f"homing.timeout_s = {h['timeout_s']:g} s: the leg must first travel to its stop, then stand "
                     f"still that long, all within the time-out (2.99 of 3 s timed out)")
    for leg in legs:
        if leg is None:
            continue
        stop = h["stop_deg"][leg.name]
        lo, hi = leg.range_deg
        if not lo <= stop <= hi:
            p.diag.error(p.pos("homing", "stop_deg", leg.name),
                         f"homing.stop_deg.{leg.name} = {stop:g} lies outside legs.{leg.name}.range_deg "
                         f"[{lo:g}, {hi:g}]: the stop the leg homes against bounds its travel")
            continue
        # Homing drives the leg to the end of its travel in its direction:
        # that end is the stop. A stop_deg short of it sets the encoder's zero
        # that far off, and every target after it is off by as much (10 for
        # an open stop at 45: stall_front at 1.2 s in the twin).
        end, which = (hi, "[1]") if h["direction"] == "open" else (lo, "[0]")
        if abs(stop - end) > leg.tolerance_deg:
            p.diag.error(p.pos("homing", "stop_deg", leg.name),
                         f"homing.stop_deg.{leg.name} = {stop:g} is not the end of legs.{leg.name}.range_deg "
                         f"that homing drives to (direction {h['direction']}: range_deg{which} = {end:g}, within "
                         f"tolerance_deg {leg.tolerance_deg:g}): the leg stops there, and a zero set elsewhere "
                         f"puts every target off by the difference")
    return dict(h)


def _untethered_homing(p: _Pass, clean: dict, program) -> None:
    """A robot that starts moving on its own needs its legs homed first:
    walk and roll are refused until they are, and without homing.at_start
    nothing homes them before a host sends `home`."""
    h = clean.get("homing")
    if not h or h.get("at_start", True):
        return
    modes = clean.get("modes", {})
    if modes.get("initial", "stop") != "stop":
        p.diag.error(p.pos("modes", "initial"), f"modes.initial = {modes['initial']} needs homing.at_start: true "
                     "(walk and roll wait for homed legs, and nothing homes them before the host sends home)")
        return
    for change in program:
        if change.to != "stop":
            p.diag.error(change.pos, f"modes.program requests {change.to} on its own, which needs homing.at_start: "
                         "true (walk and roll wait for homed legs, and nothing homes them before the host sends home)")
            return


def _counter_use(p: _Pass, raw_states, states, counters, clean, program=()) -> None:
    """A counter nobody reads, or one read that nothing counts, is most often
    a typo (`inc: rols`): warn, naming where it is written."""
    read = set()
    for change in program:
        read |= change.compiled.signals_used
    for s in states:
        for t in s.transitions:
            read |= t.compiled.signals_used
    shown = [str(x) for x in (clean.get("telemetry") or {}).get("counters") or []]
    ops = {}
    for mode, sname, snode, _ in raw_states:
        for i, act in enumerate(snode.get("entry") or []):
            if isinstance(act, LMap) and len(act) == 1:
                (op, cname), = act.items()
                if op in ("inc", "reset") and cname in counters:
                    ops.setdefault(cname, {}).setdefault(op, act.pos(op))
    for c in counters:
        where = ops.get(c, {})
        others = [x for x in list(counters) + shown if x != c]
        if "inc" in where and c not in read and c not in shown:
            p.diag.warn(where["inc"], f"counter '{c}' is incremented but never read: no guard uses it and "
                        f"telemetry.counters does not list it{near(c, others)}")
        elif "inc" not in where and c in read:
            p.diag.warn(where.get("reset", (1, 1)), f"counter '{c}' is read by a guard but never incremented "
                        f"(only reset), so it stays 0{near(c, others)}")
    for i, c in enumerate(shown):
        if c not in counters:
            p.diag.warn(p.pos("telemetry", "counters"), f"telemetry.counters[{i}]: '{c}' is not a counter: no "
                        f"state's entry increments it{near(c, list(counters))}")


def _params(clean, pids, estimator):
    out = []
    for name, pid in zip(LEGS, pids):
        for f, hi, unit in (("kp", 2, "1/deg"), ("ki", 5, "1/(deg s)"), ("kd", 0.1, "s/deg"),
                            ("output_limit", clean["motor_driver"]["duty_limit"], "duty"), ("integral_limit", 1, "duty")):
            out.append(Param(f"pid.{name}.{f}", 0.0, float(hi), float(getattr(pid, f)), unit))
        # the device range-checks a set value against the same bound as the spec's
        out.append(Param(f"pid.{name}.deadband_deg", 0.0, float(clean["legs"][name]["tolerance_deg"]),
                         float(pid.deadband_deg), "deg"))
    out.append(Param("estimator.tau_s", 0.001, 10.0, float(estimator["tau_s"]), "s"))
    return tuple(out)


def validate(doc, diag: Diagnostics, path: str):
    """Run every pass; returns a Model, or None when there are errors."""
    p = _Pass(diag, doc)
    clean = _structure(p)
    if not isinstance(doc, LMap):
        return None
    legs = _legs(p, clean)
    _wiring(p, clean, legs)
    imu = _imu(p, clean)
    pids = _pids(p, clean)
    geometry = None
    if isinstance(doc.get("geometry"), LMap):
        geometry = geometry_mod.check(doc["geometry"], diag)
    _masses(p, clean)
    _imu_position(p, imu, geometry)
    est = clean.get("estimator", {})
    gyro_fs = clean.get("imu", {}).get("gyro_fs_dps")
    if gyro_fs is not None and est.get("rollback_rate_dps", 0) >= gyro_fs:
        diag.error(p.pos("estimator", "rollback_rate_dps"), f"estimator.rollback_rate_dps = {est['rollback_rate_dps']:g} "
                   f"deg/s is not below imu.gyro_fs_dps = {gyro_fs}: the gyroscope saturates first, so rolling_back "
                   "could never become true")
    gait = _gaits(p, clean, legs, imu)
    states = []
    uprights = {}
    counters = []
    mode_names = MODE_IDS
    try:
        fixed = _params(clean, pids, clean["estimator"])
    except (KeyError, AttributeError):
        fixed = None   # reported above; tunables naming parameters wait for a clean run
    tun_raw = tunables_mod.read(p)
    tunables, kparams, tplan = (), (), {"constants": {}, "target_slots": {}}
    program = ()
    if gait:
        raw_states, upr, names, counters = gait
        uprights = {m: v for m, v in upr.items()}
        rollback = clean.get("estimator", {}).get("rollback_rate_dps", 0.0)
        signals = make_signals(legs if None not in legs else None, imu, counters, rollback)
        consts = tunables_mod.read_constants(p, set(signals) | set(mode_names))
        tplan = tunables_mod.plan(p, tun_raw, consts, raw_states,
                                  [q.name for q in fixed] if fixed else None)
        n_errors = len(diag.errors)
        states = _states(p, raw_states, uprights, names, counters, legs, signals, mode_names, tplan["constants"])
        if fixed is not None:
            tunables, kparams = tunables_mod.finish(
                p, tun_raw, consts, states, legs, fixed,
                lambda t, off: _guard_pos(p, t.pos, t.when, off))
            if len(fixed) + len(kparams) > EEPROM_MAX_PARAMS:
                # the device keeps every run-time parameter in one EEPROM
                # slot (w2r_store.h); past it the firmware would not build
                first = [t for t in tunables if t.slot >= 0][EEPROM_MAX_PARAMS - len(fixed)]
                p.diag.error(first.range_pos, f"tunables.{first.name} is one run-time parameter too many: the "
                             f"firmware keeps at most {EEPROM_MAX_PARAMS} ({len(fixed)} fixed, so "
                             f"{EEPROM_MAX_PARAMS - len(fixed)} constants or targets), and this spec tunes "
                             f"{len(kparams)}; tune fewer")
        # model checks over a partial graph would only echo the errors above
        if len(states) == len(raw_states) and len(diag.errors) == n_errors:
            _model_checks(p, states, uprights, clean, mode_names)
            if len(diag.errors) == n_errors:
                program = _program(p, clean, states, counters, mode_names, uprights)
            _counter_use(p, raw_states, states, counters, clean, program)
    _untethered_homing(p, clean, program)
    homing = _homing(p, clean, legs)
    scenarios = tunables_mod.read_scenarios(p) if isinstance(p.node("scenarios"), LList) else ()
    provenance = parameters_mod.read(p, diag)
    _safety(p, clean, pids)
    wifi = wifi_mod.check(p, doc)
    tel = clean.get("telemetry") or {}
    if "baud" in tel and "rate_hz" in tel and gait:
        msgs = {m.name: m for m in messages(counters)}
        fb = frame_bytes(msgs["telemetry"])
        bps = fb * tel["rate_hz"] * 10
        if fb > TX_RING_BYTES:
            diag.error(p.pos("gaits"), f"the telemetry frame would be {fb} bytes with {len(counters)} counters; "
                       f"it must fit the {TX_RING_BYTES}-byte transmit ring: use fewer counters")
        elif bps > 0.6 * tel["baud"]:
            where = p.pos("telemetry", "rate_hz") if p.node("telemetry", "rate_hz") is not None else p.pos("telemetry")
            diag.error(where, f"telemetry.rate_hz = {tel['rate_hz']:g}: {fb}-byte frames need {bps:.0f} bit/s, more than "
                       f"60 % of {tel['baud']} baud; lower the rate or raise the baud")
    if diag.errors:
        return None
    uprights_clean = {m: n for m, (n, _) in uprights.items()}
    return Model(
        path=path, robot=clean["robot"], driver=clean["motor_driver"], legs=tuple(legs), imu=imu,
        estimator=clean["estimator"], pids=tuple(pids), inner_hz=clean["loops"]["inner_hz"],
        stall_s=clean["safety"]["stall_s"], telemetry=Telemetry(tel["baud"], tel["rate_hz"]),
        initial_mode=clean["modes"]["initial"], stop_state=clean["modes"]["stop_state"],
        mode_names=mode_names, uprights=uprights_clean, states=tuple(states), counters=tuple(counters),
        params=fixed + kparams, geometry=geometry, plant=dict(clean.get("plant") or {}),
        homing=homing, stall_effort=clean["safety"]["stall_effort"],
        stall_effort_s=clean["safety"]["stall_effort_s"],
        constants={n: c.value for n, c in tplan["constants"].items()}, tunables=tunables,
        target_slots=dict(tplan["target_slots"]), program=program,
        link_timeout_s=clean["safety"].get("link_timeout_s"), scenarios=scenarios,
        twin=dict(clean.get("twin") or {}), parameters=provenance, wifi=wifi)

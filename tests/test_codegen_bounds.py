"""Each field bound, default, choice and cross-field rule of the spec's
validation (codegen/validate.py) at its edge, through the real `w2r-codegen`
(in-process, tests/codegen_runs.py): a value just past a bound is one
sentence at its FILE:LINE:COL naming the field and the range, exit 2,
nothing written; a value exactly at it is accepted; a field left out
generates the same firmware as the documented default written out. The
cases are those bench/bench_mutation.py found no test for (issue 26,
docs/mutation.md); the range in each message is the user's contract, so a
bound moved by one is a failing case here."""
import re

import pytest

from codegen_runs import codegen
from test_codegen_invalid import R1_TRANSITIONS, pos_of
from w2r.codegen import load_spec

MODE_CHANGE_NOT_UPRIGHT = ('{to: C, when: "rear_reached or t_state > 0.4"}',
                           '{to: C, when: "rear_reached or t_state > 0.4"}\n          - {to: S1, when: "mode == roll"}')
STOP_STATE = "  stop_state: STOP          # a stop request from any state goes here at once\n"
TELEMETRY = ("telemetry:\n  baud: 115200\n  rate_hz: 100\n  # Counters for the person watching (no guard reads them); "
             "w2r-codegen warns\n  # about any other counter that is incremented but never read (a typo).\n"
             "  counters: [rolls, recoveries, steps]\n")


def program(*changes, initial=None):
    """Edits that give gait.yaml a modes.program (and modes.initial)."""
    body = "".join(f"    - {c}\n" for c in changes)
    edits = [(STOP_STATE, STOP_STATE + "  program:\n" + body)]
    if initial:
        edits.append(("  initial: stop ", f"  initial: {initial} "))
    return edits


def rename_state_c(name):
    """Walk state C renamed (its key and the transition into it)."""
    return lambda t: re.sub(r"\bC\b(?=:|, when)", name, t)


def line_of(text, marker):
    return pos_of(text, marker)[0]


def apply(text, edits):
    for e in edits:
        if callable(e):
            new = e(text)
        else:
            old, rep = e
            assert text.count(old) >= 1, f"{old!r} no longer matches gait.yaml"
            new = text.replace(old, rep, 1)
        assert new != text, f"edit {e!r} changes nothing"
        text = new
    return text


def run(tmp_path, text, name="gait.yaml"):
    spec = tmp_path / name
    spec.write_text(text, encoding="utf-8")
    out = tmp_path / "gen"
    return spec, out, codegen(str(spec), "-o", str(out))


def diagnostics(spec, stderr):
    """(line, col, text) of every error and warning printed, in order."""
    return [(int(m[1]), int(m[2]), m[3]) for m in
            (re.match(rf"{re.escape(str(spec))}:(\d+):(\d+): (.*)$", ln) for ln in stderr.splitlines()) if m]


def _transitions(n):
    """R1 with n transitions back to S1 (R1_TRANSITIONS' one repeated)."""
    head, tr = R1_TRANSITIONS.split("\n")
    return (R1_TRANSITIONS, "\n".join([head] + [tr] * n))


def _other_transitions(text):
    return text.split("\ngaits:\n")[1].split("\ngeometry:\n")[0].count("{to: ") - 1


def _cut(start, end, instead=""):
    """The text from start up to end replaced."""
    def f(t):
        i = t.index(start)
        j = t.index(end, i)
        return t[:i] + instead + t[j:]
    return f


def _comment_out(*lines):
    return [(ln, "#" + ln[1:]) for ln in lines]


# every field the schema does not require, left out (its default applies)
OPTIONAL_LEFT_OUT = [
    _cut("plant:\n", "\n# The twin's contact", "plant: {}\n"), _cut("twin:\n", "\nmodes:", "twin: {}\n"),
    _cut("  masses_kg:", "\nmotor_driver:"),
] + _comment_out("  name: walk2roll-prototype\n", "  motors_per_leg: 2 ", "  idle: brake ", "    encoder_decoding: 2     # A's",
                 "    encoder_decoding: 2\n", "  position_mm: {y: 0, z: 0}", "  stall_effort: 0.35\n",
                 "  stall_effort_s: 1.0\n", "  at_start: true\n", "  initial: stop ", "  baud: 115200\n", "  rate_hz: 100\n")


# (id, edits, [(marker or None, message fragment or text -> fragment)]): every
# fragment is in an error (or "warning: ...") at its marker ("a|b": at the bar)
# Field bounds, one error each and independent of each other, so all in one
# spec (one run): (id, edits, [(marker, fragment)]) as ERRORS. The range is
# named as the schema holds it (an open end is inf), both ends: a bound moved
# either way changes the sentence.
BOUNDS = [
    ("battery-zero", [("  battery_v: 7.4 ", "  battery_v: 0   ")], [("battery_v: |0", "robot.battery_v = 0 V is out of range (0, 36]")]),
    ("kd-high", [("kd: 0.0055, output_limit: 0.59, integral_limit: 0.2, deadband_deg: 0}\n  rear",
                  "kd: 0.2, output_limit: 0.59, integral_limit: 0.2, deadband_deg: 0}\n  rear")],
     [("kd: |0.2", "pid.front.kd = 0.2 is out of range [0, 0.1]")]),
    ("rollback-zero", [("  rollback_rate_dps: 40 ", "  rollback_rate_dps: 0  ")],
     [("rollback_rate_dps: |0", "estimator.rollback_rate_dps = 0 deg/s is out of range (0, 2000]")]),
    ("stall-effort-zero", [("  stall_effort: 0.35", "  stall_effort: 0   ")],
     [("stall_effort: |0", "safety.stall_effort = 0 is out of range (0, 1]")]),
    ("rate-over-500", [("  rate_hz: 100", "  rate_hz: 500.5")], [("rate_hz: |500.5", "telemetry.rate_hz = 500.5 Hz is out of range [1, 500]")]),
    ("no-load-rpm-zero", [("  no_load_rpm: 60", "  no_load_rpm: 0 ")], [("no_load_rpm: |0", "plant.no_load_rpm = 0 rpm is out of range (0, inf)")]),
    ("viscous-negative", [("  viscous_nms: 1.0e-3", "  viscous_nms: -0.5  ")],
     [("viscous_nms: |-0.5", "plant.viscous_nms = -0.5 N m s is out of range [0, inf)")]),
    ("leg-inertia-zero", [("  leg_inertia_kgm2: 3.0e-5", "  leg_inertia_kgm2: 0     ")],
     [("leg_inertia_kgm2: |0", "plant.leg_inertia_kgm2 = 0 kg m^2 is out of range (0, inf)")]),
    ("stop-stiffness-zero", [("  stop_stiffness_nm_per_rad: 100", "  stop_stiffness_nm_per_rad: 0  ")],
     [("stop_stiffness_nm_per_rad: |0", "plant.stop_stiffness_nm_per_rad = 0 N m/rad is out of range (0, inf)")]),
    ("contact-timeconst-low", [("  contact_timeconst_s: 0.005", "  contact_timeconst_s: 0.0004")],
     [("0.0004", "twin.contact_timeconst_s = 0.0004 s is out of range [0.0005, 0.1]")]),
    ("imu-tilt-high", [("  imu_tilt_deg: 0", "  imu_tilt_deg: 20.5")], [("imu_tilt_deg: |20.5", "twin.imu_tilt_deg = 20.5 deg is out of range [-20, 20]")]),
    ("pin-over-255", [("  standby_pin: 6", "  standby_pin: 256")], [("256", "motor_driver.standby_pin = 256 is out of range [0, 255]")]),
    ("dampratio-low", [("  contact_dampratio: 1.0", "  contact_dampratio: 0.05")],
     [("contact_dampratio: |0.05", "twin.contact_dampratio = 0.05 is out of range [0.1, 10]")]),
    ("imu-position-over-1000", [("  position_mm: {y: 0, z: 0}", "  position_mm: {y: 0, z: 1000.5}")],
     [("z: |1000.5", "imu.position_mm.z = 1000.5 mm is out of range [-1000, 1000]")]),
    ("range-below-minus-90", [("    range_deg: [-10, 45]    #", "    range_deg: [-90.5, 45]  #")],
     [("[-90.5", "legs.front.range_deg = [-90.5, 45] must satisfy -90 <= min < 0 < max <= 180")]),
    ("motors-per-leg-5", [("  motors_per_leg: 2 ", "  motors_per_leg: 5 ")], [("motors_per_leg: |5", "robot.motors_per_leg = 5 is out of range [1, 4]")]),
    ("gear-ratio-below-1", [("  gear_ratio: 350", "  gear_ratio: 0.5")], [("gear_ratio: |0.5", "plant.gear_ratio = 0.5 is out of range [1, inf)")]),
    # the rear leg's PID is checked after the front one's is refused
    ("rear-pid-never-driven", [("  rear:  {kp: 0.16, ki: 0.11,", "  rear:  {kp: 0, ki: 0,")],
     [("rear:  |{kp: 0, ki: 0,", "pid.rear: kp and ki are both 0")]),
    ("counts-per-rev-3", [("    counts_per_rev: 9818\n", "    counts_per_rev: 3\n")],
     [("counts_per_rev: |3\n", "legs.rear.counts_per_rev = 3 is out of range [4, 1000000]")]),
    ("stall-effort-time-low", [("  stall_effort_s: 1.0", "  stall_effort_s: 0.04")],
     [("stall_effort_s: |0.04", "safety.stall_effort_s = 0.04 s is out of range [0.05, 10]")]),
    ("stall-time-low", [("  stall_s: 0.5 ", "  stall_s: 0.04")], [("stall_s: |0.04", "safety.stall_s = 0.04 s is out of range [0.05, 10]")]),
    ("stop-damping-negative", [("  stop_damping_nms: 1.0", "  stop_damping_nms: -0.5")],
     [("stop_damping_nms: |-0.5", "plant.stop_damping_nms = -0.5 N m s is out of range [0, inf)")]),
    ("duty-limit-zero", [("  duty_limit: 0.59", "  duty_limit: 0   ")], [("duty_limit: |0   ", "motor_driver.duty_limit = 0 is out of range (0, 1]")]),
    ("ki-negative", [("  front: {kp: 0.16, ki: 0.11,", "  front: {kp: 0.16, ki: -0.5,")],
     [("ki: |-0.5", "pid.front.ki = -0.5 is out of range [0, 5]")]),
    ("link-timeout-low", [("\n\nhoming:\n", "\n  link_timeout_s: 0.05\n\nhoming:\n")],
     [("link_timeout_s: |0.05", "safety.link_timeout_s = 0.05 s is out of range [0.1, 60]")]),
    ("tolerance-over-20", [("    tolerance_deg: 2.0\n", "    tolerance_deg: 20.5\n")],
     [("tolerance_deg: |20.5", "legs.rear.tolerance_deg = 20.5 deg is out of range (0, 20]")]),
    ("twin-imu-accel-bias-g", [("  imu_accel_bias_g: 0\n", "  imu_accel_bias_g: 0.6\n")],
     [("imu_accel_bias_g: |0.6", "twin.imu_accel_bias_g = 0.6 g is out of range [-0.5, 0.5]")]),
    ("twin-imu-gyro-bias-dps", [("  imu_gyro_bias_dps: 0\n", "  imu_gyro_bias_dps: -51\n")],
     [("imu_gyro_bias_dps: |-51", "twin.imu_gyro_bias_dps = -51 deg/s is out of range [-50, 50]")]),
    ("twin-imu-accel-delay-periods", [("  imu_accel_delay_periods: 1.0\n", "  imu_accel_delay_periods: 5.5\n")],
     [("imu_accel_delay_periods: |5.5", "twin.imu_accel_delay_periods = 5.5 is out of range [0, 5]")]),
    ("twin-imu-gyro-delay-periods", [("  imu_gyro_delay_periods: 1.0\n", "  imu_gyro_delay_periods: -0.5\n")],
     [("imu_gyro_delay_periods: |-0.5", "twin.imu_gyro_delay_periods = -0.5 is out of range [0, 5]")]),
    ("twin-gear-backlash-deg", [("  gear_backlash_deg: 1.5\n", "  gear_backlash_deg: 10.5\n")],
     [("gear_backlash_deg: |10.5", "twin.gear_backlash_deg = 10.5 deg is out of range [0, 10]")]),
    ("twin-battery-internal-ohm", [("  battery_internal_ohm: 0.25\n", "  battery_internal_ohm: 5.5\n")],
     [("battery_internal_ohm: |5.5", "twin.battery_internal_ohm = 5.5 ohm is out of range [0, 5]")]),
    ("homing-duty-zero", [("  duty: 0.3 ", "  duty: 0   ")], [("duty: |0   ", "homing.duty = 0 is out of range (0, 1]")]),
    ("homing-timeout-low", [("  timeout_s: 3.0 ", "  timeout_s: 0.05")], [("timeout_s: |0.05           # 55", "homing.timeout_s = 0.05 s is out of range [0.1, 60]")]),
    ("floor-friction-high", [("  floor_friction: 0.5", "  floor_friction: 5.5")], [("5.5", "twin.floor_friction = 5.5 is out of range (0, 5]")]),
]


def test_every_bound_at_its_place_in_one_spec(tmp_path, default_spec_text):
    test_refused_at_its_place(tmp_path, default_spec_text, ("bounds", [e for c in BOUNDS for e in c[1]],
                                                            [x for c in BOUNDS for x in c[2]]))


ERRORS = [
    # (the IMU pass checks its mounting only once the section's fields are clean)
    ("mounting-not-an-axis", [("    up: +z", "    up: +w")], [("+w", "imu.mounting.up = '+w' must be one of +x, -x, +y, -y, +z, -z")]),
    # a required section left out: there is no line to point at but the first
    ("section-missing", [("loops:\n  inner_hz: 1000", "#oops:\n# inner_hz: 1000")],
     [("# walk2roll default", "section 'loops' is required but missing")]),
    ("gait-unknown-key", [("  walk:\n    # Section III.C", "  hop: {}\n  walk:\n    # Section III.C")],
     [("hop: {}", "gaits: unknown key 'hop'")]),
    ("state-case-twin", [rename_state_c("s1")],
     [("      |s1:", lambda t: f"state 's1' differs from state 'S1' (line {line_of(t, '      S1:')}) only in case")]),
    ("state-name-33", [rename_state_c("C" * 33)], [("      |" + "C" * 33 + ":", "is longer than 32 characters")]),
    ("pin-twice-names-the-first-line", [("    in1_pin: 7", "    in1_pin: 5")],
     [("5\n    in2_pin: 8", lambda t: "pin 5 is used twice: legs.rear.in1_pin and legs.front.in1_pin "
       f"(line {line_of(t, '    in1_pin: 5')})")]),
    ("duty-below-friction-in-steps", [("  duty_limit: 0.59", "  duty_limit: 0.02")],
     [("0.02", "motor_driver.duty_limit = 0.02 is below 0.1 (5.1 of 255 PWM steps)")]),
    # a duty limit of exactly MIN_DRIVE drives, so the PID's own limit above it is the error
    ("output-over-duty-at-min-drive", [("  duty_limit: 0.59", "  duty_limit: 0.1 ")],
     [("0.59, integral_limit: 0.2, deadband_deg: 0}\n  rear", "pid.front.output_limit = 0.59 exceeds motor_driver.duty_limit = 0.1")]),
    ("always-holding-self-loop", [(R1_TRANSITIONS, '        transitions:\n          - {to: R1, when: "t_state >= 0"}')],
     [('"t_state >= 0"', "and leads back to R1: the state is entered again at every step and never left")]),
    ("always-holding-shadows-the-rest", [('{to: S3, when: "t_state > 0.3 and (theta_G < -150 or theta_G > 170)"}',
                                          '{to: S3, when: "t_state >= 0"}')],
     [('"t_state >= 0"', "so the 1 transition(s) after it in gaits.roll.states.R2 are never taken")]),
    ("homing-both-stops-outside", [("stop_deg: {front: 45, rear: 45}", "stop_deg: {front: 55, rear: 50}")],
     [("front: |55", "homing.stop_deg.front = 55 lies outside"), ("rear: |50", "homing.stop_deg.rear = 50 lies outside")]),
    ("counter-named-t_mode", [("entry: [{inc: steps}]", "entry: [{inc: t_mode}]")],
     [("t_mode}]", "'t_mode' is a signal name; a counter of that name would hide the signal in every guard")]),
    ("constant-named-signal", [("  theta_S1: -155 ", "  theta_S1: -155\n  omega_G: 5 ")],
     [("omega_G: 5", "constant 'omega_G' would hide the guard word or signal 'omega_G'")]),
    ("constant-named-mode", [("  theta_S1: -155 ", "  theta_S1: -155\n  roll: 5 ")],
     [("roll: 5", "constant 'roll' would hide the guard word or signal 'roll'")]),
    # the first unknown name of a mode change's guard, not the last
    ("program-first-unknown-name", program('{to: roll, when: "stepz > 3 or rollz > 2"}'),
     [("stepz", "modes.program[0].when: unknown counter 'stepz'")]),
    # a guard on the spec's first line still gets its column
    ("guard-on-line-1", [(STOP_STATE, ""), ("  initial: stop ", "  #nitial: stop "),
                         lambda t: 'modes: {initial: stop, stop_state: STOP, program: [{to: roll, when: "t_mode > 1 or '
                                   'stepz > 3"}]}\n' + t.replace("modes:\n", "#odes:\n", 1)],
     [("stepz > 3", "modes.program[0].when: unknown counter 'stepz'")]),
    ("transitions-256", [lambda t: t.replace(*_transitions(256 - _other_transitions(t)), 1)],
     [(None, "is one transition too many: a spec has at most 255 transitions")]),
    ("program-256", program(*['{to: %s, when: "t_mode > 1"}' % ("roll", "stop")[i % 2] for i in range(256)]),
     [(None, "modes.program has 256 changes; at most 255")]),
    # a mode change after one whose guard is refused is reported as unreachable
    ("program-after-a-bad-guard", program('{to: roll, when: "stepz > 3"}', '{to: stop, when: "rolls > 2"}'),
     [("{to: stop", "modes.program[1] is unreachable: modes.program[0] has no valid guard")]),
    # a guard at column 1 (a flow mapping's continuation line) gets its column too
    ("guard-at-column-1", [(STOP_STATE, STOP_STATE + '  program: [{to: roll, when:\nt_mode > 1 or stepz > 3}]\n')],
     [("stepz > 3}]", "modes.program[0].when: unknown counter 'stepz'")]),
    ("battery-over-driver", [("  battery_v: 7.4 ", "  battery_v: 20  ")],
     [("battery_v: |20", "robot.battery_v = 20 V is outside the tb6612fng's motor supply range, 2.5-13.5 V")]),
    # the gaits after one that is not a mapping are still checked
    ("gait-not-a-mapping", [("  stop:\n    upright: STOP\n", "  stop: 5\n  stop_:\n    upright: STOP\n"), rename_state_c("1C")],
     [("stop: |5\n  stop_", "gaits.stop must be a mapping with 'upright' and 'states'"),
      ("      |1C:", "state name '1C' must be an ASCII identifier")]),
    # a tunable's range within what the device accepts for that parameter
    ("tunable-beyond-the-device", [("  pid.front.kp: [0.05, 0.5]", "  pid.front.kp: [0.05, 2.5]"),
                                   ("  pid.front.ki: [0, 0.3]", "  pid.front.ki: [0, 5.5]"),
                                   ("  pid.front.kd: [0, 0.02]", "  pid.front.kd: [0, 0.2] "),
                                   ("  pid.front.output_limit: [0.36, 0.59]", "  pid.front.output_limit: [0.36, 0.6] "),
                                   ("  pid.front.integral_limit: [0, 0.2]", "  pid.front.integral_limit: [0, 1.5]"),
                                   ("  pid.front.deadband_deg: [0, 1.9]", "  pid.front.deadband_deg: [0, 2.5]\n  estimator.tau_s: [0.0005, 0.5]")],
     [(f"{k}: |[", f"tunables.{k} = [{lo}, {hi}] goes beyond the parameter's range on the device [{dlo}, {dhi}]")
      for k, lo, hi, dlo, dhi in (("pid.front.kp", 0.05, 2.5, 0, 2), ("pid.front.ki", 0, 5.5, 0, 5), ("pid.front.kd", 0, 0.2, 0, 0.1),
                                  ("pid.front.output_limit", 0.36, 0.6, 0, 0.59), ("pid.front.integral_limit", 0, 1.5, 0, 1),
                                  ("pid.front.deadband_deg", 0, 2.5, 0, 2), ("estimator.tau_s", 0.0005, 0.5, 0.001, 10))]),
    ("untethered-program-needs-homing", [("  at_start: true", "  at_start: false")] + program('{to: walk, when: "t_mode > 1"}'),
     [('{to: walk, when: |"t_mode > 1"}', "modes.program requests walk on its own, which needs homing.at_start: true")]),
    ("target-unknown-key", [("targets: {front: 0, rear: -8}", "targets: {front: 0, rear: -8, mid: 3}")],
     [("mid: 3", "gaits.roll.states.R4.targets: unknown key 'mid'")]),
    ("range-of-three-numbers", [("    range_deg: [-10, 45]\n", "    range_deg: [-10, 45, 50]\n")],
     [("[-10, 45, 50]", "legs.rear.range_deg must be a list of two numbers [min, max] in degrees")]),
    ("scenario-not-a-text", [lambda t: t + "scenarios: [5]\n"], [("scenarios: [|5]\n", "scenarios[0] must be a text such as friction=0.6")]),
    # B -> C cannot hold while walking (both mode comparisons hold, so their
    # negation does not): C, where steps is counted, is out of the walk's reach
    ("program-waits-behind-a-guard-that-cannot-hold",
     [("        entry: [{inc: steps}]\n", ""),
      ("targets: {front: 22, rear: 0}       # front partly",
       "entry: [{inc: steps}]\n        targets: {front: 22, rear: 0}       # front partly"),
      ('{to: C, when: "rear_reached or t_state > 0.4"}', '{to: C, when: "not (mode == walk and mode != roll)"}')]
     + program('{to: stop, when: "steps > 2"}', initial="walk"),
     [('"steps > 2"', "modes.program[0].when waits on counter 'steps', but while the mode is walk (modes.initial) the "
       "gait cannot reach C, the state(s) that increment it")]),
    ("range-above-180", [("    range_deg: [-10, 45]\n", "    range_deg: [-10, 180.5]\n")],
     [("[-10, 180.5]", "legs.rear.range_deg = [-10, 180.5] must satisfy -90 <= min < 0 < max <= 180")]),
    ("mounting-not-a-text", [("    forward: +y", "    forward: 5 ")], [("forward: |5 ", "imu.mounting.forward must be a string")]),
    ("program-after-an-unknown-mode", program('{to: rol, when: "t_mode > 1"}', '{to: stop, when: "t_mode > 2"}'),
     [("{to: stop", "modes.program[1] is unreachable: modes.program[0] names no mode")]),
    # standing still may take half of the time-out, no more
    ("homing-still-over-half", [("  still_s: 0.15 ", "  still_s: 1.6  ")],
     [("still_s: |1.6", "homing.still_s = 1.6 s is more than half of homing.timeout_s = 3 s")]),
    # a change to the stop gait first in the list does not end the check of
    # the transitions after it
    ("mode-change-after-a-stop", [('{to: C, when: "rear_reached or t_state > 0.4"}',
                                   '{to: C, when: "rear_reached or t_state > 0.4"}\n          - {to: STOP, when: "t_state > 9"}'
                                   '\n          - {to: S1, when: "mode == roll"}')],
     [('{to: STOP, when: "t_state > 9"}\n          - {to: S1, when: |"mode == roll"}',
       "mode change walk -> roll from 'B' must leave from the upright state 'A' (gaits.walk.upright)")]),
    # a program step whose guard does not parse: its error, and the next
    # step's (unreachable behind it), both
    ("program-after-a-broken-guard", program('{to: roll, when: "t_mode >"}', '{to: walk, when: "t_mode > 2"}'),
     [('t_mode >|"}', "modes.program[0].when: the guard ended where a value was expected"),
      ('|{to: walk, when: "t_mode > 2"}', "modes.program[1] is unreachable: modes.program[0] has no valid guard, "
                                          "so the program never gets here")]),
    # and 5 s at most, whatever the time-out
    ("homing-still-over-5", [("  still_s: 0.15 ", "  still_s: 5.01 "), ("  timeout_s: 3.0 ", "  timeout_s: 20  ")],
     [("still_s: |5.01", "homing.still_s = 5.01 s is out of range [0.01, 5]")]),
    ("entry-of-two-actions", [("entry: [{inc: rolls}]", "entry: [{inc: rolls, reset: rolls}]")],
     [("{inc: rolls, reset", "gaits.roll.states.S3.entry[0] must be one action: {inc: COUNTER} or {reset: COUNTER}")]),
    ("entry-not-a-mapping", [("entry: [{inc: rolls}]", "entry: [5]")],
     [("[|5]", "gaits.roll.states.S3.entry[0] must be one action")]),
    # a broken front leg does not stop the rear's wiring check
    ("rear-wiring-after-a-broken-front-leg", [("    range_deg: [-10, 45]    #", "    range_deg: [10, 45]     #"),
                                              ("    pwm_pin: 9", "    pwm_pin: 2")],
     [("pwm_pin: |2", "legs.rear.pwm_pin = 2 has no PWM on uno_wifi_rev2")]),
    ("not-a-mapping", [lambda t: "- robot\n"], [("- robot", "the spec must be a mapping of sections (robot, legs, imu, ...)")]),
    # at encoder_decoding 2, 45 deg of 524288 counts per revolution are 32768 counts
    ("targets-one-count-over-int16", [("    counts_per_rev: 9818    #", "    counts_per_rev: 524288  #")],
     [("524288", "legs.front.counts_per_rev = 524288: a target of 45 deg is 32768 counts, more than the firmware's "
       "int16 targets hold (32767)")]),
    # the parts' default masses (paper IV.A: 62, 62 and 56 g) against the total
    ("default-masses-over-the-total", [_cut("  masses_kg:", "\nmotor_driver:"), ("  mass_kg: 0.373 ", "  mass_kg: 0.179 ")],
     [("mass_kg: |0.179", "robot.masses_kg: chassis + front_legs + rear_legs = 0.18 kg exceeds robot.mass_kg = 0.179 kg")]),
    # a refused IMU leaves the body rate the largest gyroscope range
    ("broken-imu-rate-guard", [("    pitch: +x ", "    pitch: -x "),
                               ('{to: S1, when: "t_state > 0.3"}', '{to: S1, when: "omega_G > 2000.5"}\n          - '
                                '{to: S1, when: "t_state > 0.3"}')],
     [('"omega_G > 2000.5"', "omega_G ranges over [-2000, 2000] deg/s")]),
    # stop_state HALT (not the stop gait's upright STOP) is where a stop
    # request lands, not where a robot that never moved waits: from STOP
    # nothing leads to the roll gait, so the change never takes effect
    ("program-from-the-upright-not-the-stop-state",
     [('          - {to: S1, when: "mode == roll"}\n\n  roll:',
       '\n      HALT:\n        targets: {front: hold, rear: hold}\n        transitions:\n'
       '          - {to: S1, when: "mode == roll"}\n          - {to: STOP, when: "t_state > 1"}\n\n  roll:')]
     + program('{to: roll, when: "t_mode > 1"}') + [("  stop_state: STOP ", "  stop_state: HALT ")],
     [("roll, when: \"t_mode", "modes.program[0].to: no state of gaits.roll can be reached from where the gait is while "
       "the mode is stop (modes.initial)")]),
    # the gyroscope saturates below the rollback rate: rolling_back could never hold
    ("rollback-above-the-gyro-range", [("  gyro_fs_dps: 1000", "  gyro_fs_dps: 125 "), ("  rollback_rate_dps: 40 ", "  rollback_rate_dps: 200")],
     [("rollback_rate_dps: |200", "estimator.rollback_rate_dps = 200 deg/s is not below imu.gyro_fs_dps = 125: the "
       "gyroscope saturates first, so rolling_back could never become true")]),
    # a byte on the wire is 10 bits (start, 8 data, stop)
    ("telemetry-bits-on-the-wire", [("  rate_hz: 100", "  rate_hz: 200")],
     [("rate_hz: |200", "telemetry.rate_hz = 200: 63-byte frames need 126000 bit/s, more than 60 % of 115200 baud")]),
    # a leg in error leaves its angle the whole circle: a guard beyond it still warns
    ("broken-leg-angle-guard", [("    range_deg: [-10, 45]    #", "    range_deg: [10, 45]     #"),
                                ('{to: S1, when: "t_state > 0.3"}', '{to: S1, when: "front_deg > 180.5"}\n          - '
                                 '{to: S1, when: "t_state > 0.3"}')],
     [('"front_deg > 180.5"', "front_deg ranges over [-180, 180] deg")]),

]


@pytest.mark.parametrize("case", ERRORS, ids=[c[0] for c in ERRORS])
def test_refused_at_its_place(tmp_path, default_spec_text, case):
    name, edits, expected = case
    text = apply(default_spec_text, edits)
    spec, out, r = run(tmp_path, text)
    assert r.returncode == 2 and not out.exists() and r.stdout == "", r.stderr[-3000:]
    got = diagnostics(spec, r.stderr)
    for marker, fragment in expected:
        fragment = fragment(text) if callable(fragment) else fragment
        at = pos_of(text, marker) if marker is not None else None
        assert any(fragment in m and (at is None or (ln, col) == at) for ln, col, m in got), \
            f"{fragment!r} at {at}:\n{r.stderr[-3000:]}"


# (id, edits, marker, message): accepted, with that warning at its place
WARNED = [
    # the firmware's guards compare within the IMU's range
    ("omega-beyond-gyro-range", [('{to: S1, when: "t_state > 0.3"}', '{to: S1, when: "omega_G < -1000.5"}\n          - '
                                  '{to: S1, when: "t_state > 0.3"}')],
     '"omega_G < -1000.5"', "omega_G ranges over [-1000, 1000] deg/s"),
]


@pytest.mark.parametrize("case", WARNED, ids=[c[0] for c in WARNED])
def test_accepted_with_a_warning(tmp_path, default_spec_text, case):
    name, edits, marker, fragment = case
    text = apply(default_spec_text, edits)
    spec, out, r = run(tmp_path, text)
    assert r.returncode == 0, r.stderr
    got = diagnostics(spec, r.stderr)
    assert any(m.startswith("warning: ") and fragment in m and (ln, col) == pos_of(text, marker) for ln, col, m in got), \
        r.stderr


# (id, edits, marker, message): that is the one error (a later check over
# what the first refused would only echo it)
ONE_ERROR = [
    ("stop-state-wrong-gait", [("  stop_state: STOP ", "  stop_state: S1   "), MODE_CHANGE_NOT_UPRIGHT],
     "S1   ", "modes.stop_state: 'S1' is not a state of gaits.stop"),
    ("stop-state-unknown", [("  stop_state: STOP ", "  stop_state: STOPP"), MODE_CHANGE_NOT_UPRIGHT],
     "STOPP", "modes.stop_state: unknown state 'STOPP'; did you mean 'STOP'?"),
    ("output-over-duty-limit", [("output_limit: 0.59, integral_limit: 0.2, deadband_deg: 0}\n  rear",
                                 "output_limit: 0.7, integral_limit: 0.2, deadband_deg: 0}\n  rear")],
     "0.7,", "pid.front.output_limit = 0.7 exceeds motor_driver.duty_limit = 0.59"),
    ("output-under-friction", [("output_limit: 0.59, integral_limit: 0.2, deadband_deg: 0}\n  rear",
                                "output_limit: 0.05, integral_limit: 0.02, deadband_deg: 0}\n  rear")],
     "0.05, integral", "pid.front.output_limit = 0.05 is below 0.1: at that duty the front leg's motors cannot "
     "overcome their gearbox friction"),
    ("pid-never-driven", [("  front: {kp: 0.16, ki: 0.11,", "  front: {kp: 0, ki: 0,")],
     "{kp: 0, ki: 0,", "pid.front: kp and ki are both 0, so the front leg is never driven toward its target (kd acts on "
     "the measured motion only)"),
    # a refused IMU is not placed in the body as well
    ("imu-left-handed-and-outside", [("    pitch: +x ", "    pitch: -x "), ("  position_mm: {y: 0, z: 0}", "  position_mm: {y: 0, z: 45}")],
     "-x ", "imu.mounting is left-handed: forward (+y) x up (+z) = +x, so pitch must be +x, not -x (the gyro would turn "
     "theta_G the wrong way)"),
    # no start state for the program to follow the gait from
    ("program-without-stop-upright", [("    upright: STOP\n", "    upright: STOPP\n")] +
     program('{to: roll, when: "t_mode > 1"}'), "STOPP\n", "gaits.stop.upright: unknown state 'STOPP'; did you mean 'STOP'?"),
]


@pytest.mark.parametrize("case", ONE_ERROR, ids=[c[0] for c in ONE_ERROR])
def test_one_root_error(tmp_path, default_spec_text, case):
    name, edits, marker, message = case
    text = apply(default_spec_text, edits)
    spec, out, r = run(tmp_path, text)
    assert r.returncode == 2 and not out.exists(), r.stderr
    errors = [d for d in diagnostics(spec, r.stderr) if not d[2].startswith("warning: ")]
    assert errors == [(*pos_of(text, marker), message)], r.stderr
    assert "1 error in" in r.stderr


# (id, edits): accepted, with no warning
VALID = [
    ("baud-250000", [("  baud: 115200", "  baud: 250000")]),
    ("homing-still-half-the-timeout", [("  still_s: 0.15 ", "  still_s: 1.5  ")]),
    ("homing-still-5", [("  still_s: 0.15 ", "  still_s: 5    "), ("  timeout_s: 3.0 ", "  timeout_s: 20  ")]),
    # homing toward the closed stops: stop_deg is range_deg[0], the range's own end
    ("homing-to-the-lower-end", [("  direction: open ", "  direction: close"),
                                 ("  stop_deg: {front: 45, rear: 45}", "  stop_deg: {front: -10, rear: -10}")]),
    # two negative axes: forward -y x up -z = +x
    ("mounting-two-negative-axes", [("    forward: +y", "    forward: -y"), ("    up: +z", "    up: -z")]),
    # forward +z x up +x = +y: the cross product's middle term
    ("mounting-forward-z-up-x", [("    forward: +y", "    forward: +z"), ("    up: +z", "    up: +x"),
                                 ("    pitch: +x", "    pitch: +y")]),
    ("state-name-32", [rename_state_c("C" * 32)]),
    ("optional-fields-left-out", OPTIONAL_LEFT_OUT),
    # a counter only the program reads is read: no "never read" warning
    ("counter-read-by-the-program-only", [("  counters: [rolls, recoveries, steps]", "  counters: [rolls, recoveries]")]
     + program('{to: roll, when: "steps > 3"}', initial="walk")),
    # rolls counts in S3, reached from STOP by a guard that holds for sure
    # while roll is requested and never while stop is ('mode == roll or
    # false'): the program's guard on rolls can hold
    ("program-past-an-or-guard", [('          - {to: S1, when: "mode == roll"}',
                                   '          - {to: S1, when: "mode == roll or false"}')]
     + program('{to: roll, when: "t_mode > 0.1"}', '{to: stop, when: "rolls > 3"}')),
    # a section of a kind other than a mapping (scenarios: a list): checked
    # as what it is, not as a mapping
    ("scenarios-a-list", [("\ngaits:\n", "\nscenarios:\n  - flat\n  - friction=0.6\n\ngaits:\n")]),
    ("default-masses-at-the-total", [_cut("  masses_kg:", "\nmotor_driver:"), ("  mass_kg: 0.373 ", "  mass_kg: 0.18  ")]),
    ("targets-at-int16", [("    counts_per_rev: 9818    #", "    counts_per_rev: 524272  #")]),
    ("battery-at-driver-maximum", [("  battery_v: 7.4 ", "  battery_v: 13.5"), ("    estimate: [6.8, 8.4]", "    estimate: [6.8, 13.5]")]),
    # forward +x x up +y = +z
    ("mounting-y-up", [("    forward: +y", "    forward: +x"), ("    up: +z", "    up: +y"), ("    pitch: +x ", "    pitch: +z ")]),
    ("optional-sections-left-out", [_cut("plant:\n", "\n# The twin's contact"), _cut("twin:\n", "\nmodes:"),
                                    _cut("homing:\n", "\ntelemetry:"), _cut("geometry:\n", "\n# Where every"),
                                    lambda t: t[:t.index("\nparameters:\n") + 1],
                                    _cut("telemetry:\n", "\n# The HIL's", "telemetry: {counters: [rolls, recoveries, steps]}\n")]),
    ("homing-stop-a-tolerance-short", [("stop_deg: {front: 45, rear: 45}", "stop_deg: {front: 43, rear: 45}")]),
    ("homing-at-start-by-default", [("  at_start: true\n", ""), ("  initial: stop ", "  initial: walk ")]),
    ("counter-guard-at-the-top", [(R1_TRANSITIONS, R1_TRANSITIONS.replace("- {", '- {to: S1, when: "recoveries > 32766"}\n          - {'))]),
    ("program-counter-at-the-top", program('{to: roll, when: "steps > 32766"}', initial="walk")),
    ("range-at-its-limits", [("    range_deg: [-10, 45]    #", "    range_deg: [-90, 180]   #"),
                             ("stop_deg: {front: 45, rear: 45}", "stop_deg: {front: 180, rear: 45}")]),
    ("battery-at-driver-minimum", [("  battery_v: 7.4 ", "  battery_v: 2.5 "), ("    estimate: [6.8, 8.4]", "    estimate: [2.5, 8.4]")]),
    # a counter's range includes values below zero (a guard on one is not dead)
    ("counter-guard-below-zero", [(R1_TRANSITIONS, R1_TRANSITIONS.replace("- {", '- {to: S1, when: "recoveries < -5"}\n          - {'))]),
    ("program-counter-below-zero", program('{to: roll, when: "steps < -5"}', initial="walk")),
    # the IMU may sit on the body box's wall
    ("imu-on-the-body-wall", [("  position_mm: {y: 0, z: 0}", "  position_mm: {y: 30, z: -30}"),
                              ("    estimate: [-15, 15]", "    estimate: [-30, 30]"),
                              ("    estimate: [-15, 15]", "    estimate: [-30, 30]")]),
    # forward +x x up +z = -y: every component of the cross product counts
    ("mounting-x-forward", [("    forward: +y", "    forward: +x"), ("    pitch: +x ", "    pitch: -y ")]),
    ("encoder-4x", [("    encoder_decoding: 2     # A's", "    encoder_decoding: 4     # A's")]),
    # the IMU's time-out may be exactly two sample periods (2 / 12.5 Hz)
    ("imu-timeout-two-periods", [("  odr_hz: 208 ", "  odr_hz: 12.5"), ("  timeout_s: 0.05 ", "  timeout_s: 0.16 ")]),
    ("program-255", program(*['{to: %s, when: "t_mode > 1"}' % ("roll", "stop")[i % 2] for i in range(255)])),
    # while rolling the gait reaches S3, where rolls is counted (a stop
    # request, not a roll one, sends every state to stop_state)
    ("program-stops-on-a-rolling-counter", program('{to: roll, when: "t_mode > 1"}', '{to: stop, when: "rolls > 2"}')),
    # B -> C is "rear_reached or t_state > 0.4": it may hold while walking, so C's counter can change
    ("program-walks-past-an-or-guard", [("        entry: [{inc: steps}]\n", ""),
                                        ("targets: {front: 22, rear: 0}       # front partly",
                                         "entry: [{inc: steps}]\n        targets: {front: 22, rear: 0}       # front partly")]
     + program('{to: stop, when: "steps > 2"}', initial="walk")),
]


@pytest.mark.parametrize("case", VALID, ids=[c[0] for c in VALID])
def test_accepted_at_the_edge(tmp_path, default_spec_text, case):
    name, edits = case
    spec, out, r = run(tmp_path, apply(default_spec_text, edits))
    assert r.returncode == 0 and r.stderr == "", r.stderr[-3000:]
    assert (out / "w2r_config.h").exists()


DEADBAND_TUNABLES = [("  pid.front.deadband_deg: [0, 1.9]\n", ""), ("  pid.rear.deadband_deg: [0, 1.9]\n", "")]
# (id, edits leaving a field out, edits writing its documented default):
# the same firmware (the spec hash covers every value the firmware sees)
DEFAULTS = [
    ("stall-effort", [("  stall_effort: 0.35\n", "")], []),
    ("baud", [("  baud: 115200\n", "")], []),
    ("deadband", [(", deadband_deg: 0}", "}"), (", deadband_deg: 0}", "}")] + DEADBAND_TUNABLES, DEADBAND_TUNABLES),
    ("telemetry", [(TELEMETRY, "")], [(TELEMETRY, "telemetry: {counters: [rolls, recoveries, steps]}\n")]),
]


@pytest.mark.parametrize("case", DEFAULTS, ids=[c[0] for c in DEFAULTS])
def test_a_field_left_out_is_its_default(tmp_path, default_spec_text, case):
    name, left_out, written = case
    files = []
    for i, edits in enumerate((left_out, written)):
        (tmp_path / str(i)).mkdir()
        spec, out, r = run(tmp_path / str(i), apply(default_spec_text, edits))
        assert r.returncode == 0, r.stderr
        files.append({p.name: p.read_bytes() for p in sorted(out.iterdir())})
    assert files[0] == files[1]


# Every legal value of each field with a fixed set of them (their messages
# list them: tests/test_codegen_invalid.py), spec k taking value k of each:
# (first line of the field in gait.yaml, or the line to write it after;
# its values)
CHOICES = [
    ("  baud: ", (9600, 19200, 38400, 57600, 115200, 230400, 250000, 500000, 1000000)),
    ("  int_pin: 31\n  spi_hz: ", (1_000_000, 2_000_000, 4_000_000, 8_000_000)),
    ("    encoder_decoding: ", (4, 2, 1)),
    ("    direction: ", (1, -1)),
    ("  idle: ", ("brake", "coast")),
]


@pytest.mark.parametrize("k", range(max(len(v) for _, v in CHOICES)))
def test_every_legal_choice_is_accepted(tmp_path, default_spec_text, k):
    text = default_spec_text.replace("  rate_hz: 100", "  rate_hz: 1  ", 1)   # 9600 baud carries 1 Hz
    text = text.replace("  int_pin: 31\n", "  int_pin: 31\n  spi_hz: 8000000\n", 1)
    for field, values in CHOICES:
        assert field in text, f"{field!r} no longer in gait.yaml"
        i = text.index(field) + len(field)
        j = text.index("\n", i)
        rest = text[i:j].split("#", 1)
        text = text[:i] + f"{values[k % len(values)]}" + (" " * 10 + "#" + rest[1] if len(rest) > 1 else "") + text[j:]
    spec, out, r = run(tmp_path, text)
    assert r.returncode == 0, r.stderr[-3000:]


def test_imu_registers_are_the_datasheets(tmp_path, default_spec_text):
    """LSM6DS3 datasheet, CTRL1_XL and CTRL2_G: the ODR code in bits 7:4
    (104 Hz: 0100), the full scale below it (16 g: FS_XL 01 in bits 3:2;
    125 dps: FS_125, bit 1)."""
    text = apply(default_spec_text, [("  odr_hz: 208 ", "  odr_hz: 104 "), ("  accel_fs_g: 4", "  accel_fs_g: 16"),
                                     ("  gyro_fs_dps: 1000", "  gyro_fs_dps: 125 ")])
    spec, out, r = run(tmp_path, text)
    assert r.returncode == 0, r.stderr
    config = (out / "w2r_config.h").read_text()
    assert "IMU_CTRL1_XL = 0x44;" in config and "IMU_CTRL2_G = 0x42;" in config, config


def test_the_twins_defaults(tmp_path, default_spec_text):
    """What the physics twin reads of a spec that leaves its fields out:
    the IMU at the body centre, the paper's part masses (IV.A), one motor
    per leg (the schema's comments)."""
    spec = tmp_path / "gait.yaml"
    spec.write_text(apply(default_spec_text, OPTIONAL_LEFT_OUT))
    model = load_spec(str(spec))
    assert model.imu.position_mm == (0.0, 0.0)
    assert model.robot["masses_kg"] == {"chassis": 0.062, "front_legs": 0.062, "rear_legs": 0.056}
    assert model.robot["motors_per_leg"] == 1 and model.robot["name"] == "walk2roll"


def test_255_transitions_pass_validation(tmp_path, default_spec_text):
    """The table's limit is validation's (w2r-codegen then refuses so many
    for the ATmega4809's flash, codegen/flashbudget.py: a check of its own)."""
    spec = tmp_path / "gait.yaml"
    spec.write_text(apply(default_spec_text, [lambda t: t.replace(*_transitions(255 - _other_transitions(t)), 1)]))
    assert sum(len(st.transitions) for st in load_spec(str(spec)).states) == 255


@pytest.mark.parametrize("total", [255, 256])
def test_entry_actions_up_to_255(tmp_path, default_spec_text, total):
    """A spec's entry actions are indexed by a byte: 255 pass validation,
    the 256th is one sentence at its place."""
    others = sum(len(st.entry) for st in load_spec(str(_write(tmp_path / "base", default_spec_text))).states)
    old = "        entry: [{inc: rolls}]\n"
    assert default_spec_text.count(old) == 1
    extra = total - others + 1      # S3's own action is among the others
    text = default_spec_text.replace(old, "        entry: [" + ", ".join(["{inc: rolls}"] * extra) + "]\n")
    if total == 255:
        assert sum(len(st.entry) for st in load_spec(str(_write(tmp_path / "ok", text))).states) == 255
        return
    spec, out, r = run(tmp_path, text)
    assert r.returncode == 2 and not out.exists(), r.stderr
    errors = [d for d in diagnostics(spec, r.stderr) if not d[2].startswith("warning: ")]
    # counted in the spec's order: the 256th is walk's A's, after roll's states
    assert [e[2] for e in errors] == ["gaits.walk.states.A.entry[0] is one action too many: a spec has at "
                                      "most 255 entry actions (their indices are bytes)"], r.stderr


def _write(d, text):
    d.mkdir()
    (d / "gait.yaml").write_text(text)
    return d / "gait.yaml"

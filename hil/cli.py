"""w2r-hil: the unmodified firmware behind a pseudo-terminal, or headless.

    w2r-hil serve --imu REC.csv [--gait gait.yaml] [--link PATH] [--speed X] [--loop]
    w2r-hil run   --imu REC.csv [--gait gait.yaml] [--mode roll|walk|stop] --csv OUT.csv
    w2r-hil run   --physics [--gait gait.yaml] --mode roll [--duration 10] --csv OUT.csv
                  [--friction MU] [--slope-deg D] [--step-mm H@X] [--film FILM.png]
    w2r-hil serve --physics [--gait gait.yaml] [--link PATH]
    w2r-hil run   --physics --mode roll --ensemble N [--workers K | --scheduler tcp://...] [--seed S]
                  --csv MEMBERS.csv [--figure BANDS.png]
    w2r-hil run   --physics --mode roll --sensitivity --csv SENS.csv
    w2r-hil params [--gait gait.yaml] [--markdown]

--physics replaces the recording by the closed-loop MuJoCo twin of the spec's
robot (w2r.hil.twin.mjcf): the same firmware drives its motors and its IMU
samples the simulated body. A physics run adds the ground-truth columns
(world_x_m ... power_w) to the CSV and prints a summary: distance, speed,
revolutions / walk cycles, energy and cost of transport.

Both take ``--fault imu-absent|imu-int-dead|imu-freeze@T|encoder-stuck:front@T|spi-hang@T|link-lost@T|wifi-drop@T|nina-hang@T``
(repeat for several; imu-int-dead: the IMU's INT1 never reaches PC7, so the
firmware must fall back to polling STATUS_REG; spi-hang: from T on no SPI
transfer completes, so only the firmware's watchdog can stop the motors;
link-lost: from T on the host's bytes never reach the device, which only a
spec's safety.link_timeout_s notices), ``--serial-noise RATE`` (each byte on
the link, either way, is corrupted or dropped with probability RATE; seeded,
so runs repeat) and ``--bod off|1.8v|2.6v|4.3v`` (the board's brown-out fuse;
default off, as on a board whose fuses were never written).
``--osc-error PCT`` gives the board's oscillator error: the firmware's
clock and USART, and the calibration byte SIGROW.OSC16ERR5V it reads.

Exit codes: 0 done, 1 the emulation itself failed (build error, firmware
hang), 2 a bad argument, spec or recording (one sentence on stderr, no
output file left behind).
"""

import argparse
import atexit
import gc
import math
import os
import re
import sys

from w2r.codegen.asciinum import number

from . import build as hilbuild
from .errors import UsageError
from .recording import MODES, RecordingError, load

PROG = "w2r-hil"


# A run of an hour of virtual time is 360,000 telemetry rows (~60 MB of CSV)
# and minutes of emulation; anything longer is a typo or a runaway script.
MAX_RUN_S = 3600.0


def _number(text, what):
    try:
        v = number(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a number (%s)" % (text, what)) from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError("%s is not a finite number (%s)" % (text, what))
    return v


def _seconds(text):
    """A --duration: virtual seconds, positive and at most MAX_RUN_S."""
    v = _number(text, "virtual seconds")
    if not 0 < v <= MAX_RUN_S:
        raise argparse.ArgumentTypeError("%s s is outside (0, %g] (virtual seconds; %g is an hour of robot time)"
                                         % (text, MAX_RUN_S, MAX_RUN_S))
    return v


def _at(text):
    """The time after '@' in --fault and --mode (checked against the run's end later)."""
    v = _number(text, "seconds after power-up")
    if v > MAX_RUN_S:
        raise argparse.ArgumentTypeError("@%s is past any run (at most %g s)" % (text, MAX_RUN_S))
    return v


def _fault(text):
    """Parse one --fault value into (kind, leg, t_s)."""
    if text in ("imu-absent", "imu-int-dead"):
        return (text, None, None)
    m = re.match(r"^imu-freeze@([0-9]+(?:\.[0-9]*)?)$", text)
    if m:
        return ("imu-freeze", None, _at(m.group(1)))
    m = re.match(r"^encoder-stuck:(front|rear)@([0-9]+(?:\.[0-9]*)?)$", text)
    if m:
        return ("encoder-stuck", m.group(1), _at(m.group(2)))
    m = re.match(r"^(spi-hang|link-lost|wifi-drop|nina-hang)@([0-9]+(?:\.[0-9]*)?)$", text)
    if m:
        return (m.group(1), None, _at(m.group(2)))
    raise argparse.ArgumentTypeError(
        "%r is not a fault (use imu-absent, imu-int-dead, imu-freeze@SECONDS, encoder-stuck:front|rear@SECONDS, "
        "spi-hang@SECONDS, link-lost@SECONDS, wifi-drop@SECONDS or nina-hang@SECONDS)" % text)


def _wifi(text):
    ip, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or int(port) > 65535 or not ip.startswith("127."):
        raise argparse.ArgumentTypeError("%r is not a loopback IP:PORT (e.g. 127.0.0.1:4210)" % text)
    return (ip, int(port))


def _ap(text):
    ssid, sep, env = text.rpartition(":")
    if not sep or not ssid or not env:
        raise argparse.ArgumentTypeError("%r is not SSID:ENV (the passphrase in the environment variable ENV)"
                                         % text)
    if env not in os.environ:
        raise argparse.ArgumentTypeError("--wifi-ap %s: the environment has no %s (the access point's "
                                         "passphrase)" % (text, env))
    return ssid, os.environ[env]


def _port(text):
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise argparse.ArgumentTypeError("%r is not a UDP port (1-65535)" % text)
    return int(text)


def _bod(text):
    """A --bod level: FUSE.BODCFG for it (codegen.protocol's level table)."""
    if text.lower() == "off":
        # argparse converts the string default through here on every run:
        # off needs no table, and a warm run imports no protocol model
        return 0
    from w2r.codegen.protocol import BOD_LEVELS, bod_fuse
    names = ["off"] + [v.lower() for _, v in BOD_LEVELS]
    if text.lower() not in names:
        raise argparse.ArgumentTypeError("%r is not a BOD level (use %s)" % (text, ", ".join(names)))
    return bod_fuse(text)


def _rate(text):
    v = _number(text, "a probability per byte")
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError("%s is outside 0..1 (a probability per byte)" % text)
    return v


# What SIGROW.OSC16ERR5V (a signed byte of 1/1024) can hold, in per cent
# (the native model's OSC_ERROR_MAX).
OSC_ERROR_MAX_PCT = 12.0


def _osc_error(text):
    v = _number(text, "per cent")
    if not -OSC_ERROR_MAX_PCT <= v <= OSC_ERROR_MAX_PCT:
        raise argparse.ArgumentTypeError("%s %% is outside -%g..%g (per cent; SIGROW.OSC16ERR5V holds the "
                                         "error as a signed byte of 1/1024)" % (text, OSC_ERROR_MAX_PCT,
                                                                               OSC_ERROR_MAX_PCT))
    return v


def _speed(text):
    v = _number(text, "virtual seconds per wall second")
    if not v > 0:
        raise argparse.ArgumentTypeError("the speed must be positive, not %s" % text)
    return v


def _segment(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a segment number (1, 2, ...)" % text) from None
    if v < 1:
        raise argparse.ArgumentTypeError("segments count from 1, not %s" % text)
    return v


def _mode(text):
    m = re.match(r"^(stop|walk|roll)(?:@([0-9]+(?:\.[0-9]*)?))?$", text)
    if not m:
        raise argparse.ArgumentTypeError("%r is not a mode (use %s, optionally @SECONDS)"
                                         % (text, "|".join(MODES)))
    return (_at(m.group(2) or "0"), m.group(1))


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        # one line, like every other user error of the tool (no usage dump)
        self.exit(2, "%s: %s\n" % (self.prog, message))


def _setting(text):
    m = re.match(r"^([A-Za-z_][A-Za-z_0-9.]*)=(.+)$", text)
    if not m:
        raise argparse.ArgumentTypeError("%r is not NAME=VALUE (a parameter of the spec and a number)" % text)
    try:
        v = number(m.group(2))
    except ValueError:
        raise argparse.ArgumentTypeError("%r: %r is not a number" % (text, m.group(2))) from None
    return (m.group(1), v)


def _positive(text):
    try:
        v = number(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a number" % text) from None
    if not (v > 0 and v < float("inf")):
        raise argparse.ArgumentTypeError("%s must be a positive number" % text)
    return v


def _slope(text):
    try:
        v = number(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a number" % text) from None
    if not -30.0 <= v <= 30.0:
        raise argparse.ArgumentTypeError("%s is outside -30..30 degrees" % text)
    return v


def _step(text):
    """'H@X': a step H mm high, X m ahead -> (H, X)."""
    m = re.match(r"^(-?[0-9]+(?:\.[0-9]*)?)@([0-9]+(?:\.[0-9]*)?)$", text)
    if not m or not 0 < float(m.group(1)) <= 100:
        raise argparse.ArgumentTypeError("%r is not a step (use HEIGHT_MM@X_M, height 0..100 mm, e.g. 10@0.5)"
                                         % text)
    return (float(m.group(1)), float(m.group(2)))


def _noise_scale(text):
    try:
        v = number(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a number" % text) from None
    if not 0.0 <= v <= 100.0:
        raise argparse.ArgumentTypeError("%s is outside 0..100 (a multiple of the datasheet noise)" % text)
    return v


def _image(text):
    if os.path.splitext(text)[1].lower() not in (".png", ".svg", ".pdf", ".gif", ".mp4"):
        raise argparse.ArgumentTypeError("%r: the film is a .gif or .mp4 (animated) or a .png, .svg or .pdf "
                                         "strip" % text)
    return text


def _film_speed(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a number" % text) from None
    if not 0.01 <= v <= 100.0:
        raise argparse.ArgumentTypeError("%s is outside 0.01..100 (robot s per film s)" % text)
    return v


def _film_every(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a number" % text) from None
    if not 0.001 <= v <= 3600.0:
        raise argparse.ArgumentTypeError("%s is outside 0.001..3600 s" % text)
    return v


def _check_film(args):
    film = args.film or ""
    animated = os.path.splitext(film)[1].lower() in (".gif", ".mp4")
    if args.film_speed is not None and not animated:
        raise UsageError("--film-speed is for an animated --film (.gif or .mp4)")
    if args.film_every is not None and (animated or not film):
        raise UsageError("--film-every is for a strip --film (.png, .svg or .pdf)")
    if film.lower().endswith(".mp4"):
        import shutil
        if shutil.which("ffmpeg") is None:
            raise UsageError("--film %s: an .mp4 needs ffmpeg, which is not installed here; a .gif needs "
                             "nothing more" % film)
    for opt in ("film", "mcap"):
        path = getattr(args, opt, None)
        if path:
            d = os.path.dirname(os.path.abspath(path))
            if not os.path.isdir(d):
                raise UsageError("--%s %s: directory %s does not exist" % (opt, path, d))


def _leg_start(text):
    """--leg-start front=20,rear=-5 -> {"front": 20.0, "rear": -5.0} (degrees)."""
    out = {}
    for part in text.split(","):
        m = re.match(r"^\s*(front|rear)\s*=\s*(-?[0-9]+(?:\.[0-9]*)?)\s*$", part)
        if not m:
            raise argparse.ArgumentTypeError(
                "%r is not a leg start (use front=DEG,rear=DEG, e.g. front=20,rear=-5)" % text)
        out[m.group(1)] = float(m.group(2))
    return out


def parser():
    from w2r.codegen.cli_common import add_version
    ap = _Parser(prog=PROG, description=__doc__.split("\n\n")[0])
    add_version(ap, PROG, lambda: str(hilbuild.default_spec()))
    sub = ap.add_subparsers(dest="verb", required=True, parser_class=_Parser)

    def common(p):
        src = p.add_mutually_exclusive_group(required=True)
        src.add_argument("--imu", metavar="REC.csv", help="IMU recording to replay")
        src.add_argument("--physics", action="store_true",
                         help="close the loop: the MuJoCo twin of the spec's robot instead of a recording")
        p.add_argument("--friction", type=_positive, metavar="MU",
                       help="--physics: floor friction coefficient (unitless, > 0; default: the model's, "
                            "see hil/README.md)")
        p.add_argument("--slope-deg", type=_slope, metavar="D",
                       help="--physics: floor slope in deg, -30..30, + = uphill ahead (default 0: level)")
        p.add_argument("--step-mm", dest="step", type=_step, metavar="H@X",
                       help="--physics: a step obstacle H mm high, X m ahead, in mm@m, e.g. 10@0.5 "
                            "(default: none)")
        p.add_argument("--loop-cost", choices=("mean", "max", "off"), metavar="MODE",
                       help="--physics: loop() takes virtual time, each controller section its AVR cycles at "
                            "16 MHz as bench/bench_avr_cycles.py measured them (hil/avr_loop_cycles.json): "
                            "mean, max (the longest path seen) or off (no compute time; default mean)")
        p.add_argument("--imu-noise", type=_noise_scale, metavar="SCALE",
                       help="--physics: IMU white noise in multiples of the LSM6DS3 datasheet's "
                            "(unitless, 0..100; default 1, 0: none)")
        p.add_argument("--gait", metavar="SPEC.yaml", help="gait spec (default: the repository's gait.yaml)")
        p.add_argument("--loop", action="store_true", help="repeat the recording instead of ending with it")
        p.add_argument("--segment", type=_segment, metavar="N",
                       help="of a monitor log spanning device restarts, the segment to replay "
                            "(a count from 1 = the first; default: the longest)")
        p.add_argument("--fault", action="append", type=_fault, default=[], metavar="FAULT",
                       help="imu-absent | imu-int-dead | imu-freeze@T | encoder-stuck:front|rear@T | spi-hang@T | "
                            "link-lost@T | wifi-drop@T | nina-hang@T (the last two: the NINA-W102 model, see "
                            "docs/wifi.md), T in s after power-up (repeatable; default: no fault)")
        p.add_argument("--bod", type=_bod, default="off", metavar="LEVEL",
                       help="the board's brown-out detection fuse: off, 1.8v, 2.6v or 4.3v, enabled while "
                            "active (default off: a board whose fuses were never written)")
        p.add_argument("--serial-noise", type=_rate, default=0.0, metavar="RATE",
                       help="probability per byte of corrupting or dropping it on the link "
                            "(unitless, 0..1; default %(default)g)")
        p.add_argument("--osc-error", type=_osc_error, default=0.0, metavar="PCT",
                       help="this board's 16 MHz oscillator error in %%, + = fast (-12..12; default %(default)g): "
                            "the firmware's clock and its USART run on it and SIGROW.OSC16ERR5V holds the factory's "
                            "measurement, which the firmware corrects its baud rate with; the link garbles "
                            "bytes while the rates differ by more than a UART tolerates (about 2.3 %%)")
        p.add_argument("--seed", type=int, default=1,
                       help="seed of the serial noise (unitless; default %(default)s)")
        p.add_argument("--leg-start", type=_leg_start, default={}, metavar="front=DEG,rear=DEG",
                       help="leg angles at power-up in deg (the encoders read 0 there; homing finds the "
                            "stops; default: 0 for both)")
        p.add_argument("--sanitize", action="store_true",
                       help="use the AddressSanitizer + UBSan build (slower)")
        # The shim self-test sketch instead of the firmware (tests of the pty
        # plumbing; the sketch echoes what it receives).
        p.add_argument("--self-test-sketch", action="store_true", help=argparse.SUPPRESS)
        return src

    s = sub.add_parser("serve", help="serve the emulated robot on a pseudo-terminal, in (scaled) real time")
    from .stand import POSES, WIRING, parse_wiring
    common(s).add_argument(
        "--hand", metavar="FILE",
        help="the robot on a stand (bring-up): the body held still at the pose FILE names (%s; an absent file: "
             "upright), moved at 90 deg/s to a new one when FILE changes, the legs free" % ", ".join(POSES))
    s.add_argument("--wiring", type=parse_wiring, default=[], metavar="FAULT,...",
                   help="wiring faults of a first power-on: %s (default: none, wired as the spec says)"
                        % ", ".join(WIRING))
    s.add_argument("--eeprom", metavar="PATH",
                   help="the ATmega4809's 256-byte EEPROM kept in PATH: loaded at start (an absent file: erased), "
                        "written back as the firmware writes it; stopping and serving again is a power cycle "
                        "(default: erased at start, lost at stop)")
    s.add_argument("--link", metavar="PATH", help="also make PATH a symlink to the device (default: none)")
    s.add_argument("--wifi", type=_wifi, metavar="IP:PORT",
                   help="the NINA-W102 model's UDP socket on this loopback address: the robot is then "
                        "reachable as udp://IP:PORT too (PORT 0: any free one, printed; default: no network)")
    s.add_argument("--wifi-ap", type=_ap, default=None, metavar="SSID:ENV",
                   help="the access point the robot may join: its SSID, and the name of an environment "
                        "variable holding its passphrase (not on the command line; default: the firmware's "
                        "build defaults, walk2roll / walk2roll-twin)")
    s.add_argument("--wifi-announce", type=_port, default=4211, metavar="PORT",
                   help="where on IP the robot's once-a-second announce (a broadcast on a real network, "
                        "heard by `w2r-host ports`) lands, a UDP port number (unitless; default %(default)s, the firmware's announce port)")
    s.add_argument("--speed", type=_speed, default=1.0, metavar="X",
                   help="robot time per wall time, in s per s (default %(default)g: real time)")

    r = sub.add_parser("run", help="run headless, as fast as possible, and write the telemetry log")
    common(r)
    r.add_argument("--mode", action="append", type=_mode, default=[], metavar="MODE[@T]",
                   help="mode request(s) to send, T in s after power-up (repeatable; default: the recording's "
                        "'# modes:' line or its req_mode column)")
    r.add_argument("--csv", required=True, metavar="OUT.csv", help="telemetry log to write")
    r.add_argument("--mcap", metavar="OUT.mcap",
                   help="the log as MCAP too: /telemetry, /twin/truth (--physics), /events, /faults, JSON with "
                        "schemas, the spec and its hash as metadata (Foxglove, PlotJuggler; default: none)")
    r.add_argument("--duration", type=_seconds, metavar="S",
                   help="robot time to run, in s, at most %g (default: the recording's length, 10 with "
                        "--physics; required with --loop)" % MAX_RUN_S)
    r.add_argument("--quiet", action="store_true", help="do not print the transitions")
    r.add_argument("--set", action="append", type=_setting, default=[], metavar="NAME=VALUE",
                   help="set a parameter (e.g. a tunable) over the link at power-up, as w2r-host set does, "
                        "VALUE in the parameter's unit; refused values stop the run (repeatable; default: "
                        "the spec's values)")
    r.add_argument("--film", type=_image, metavar="FILM.gif|FILM.png",
                   help="--physics: .gif (or .mp4 where ffmpeg is installed) plays the run with the robot's "
                        "outline, state and time at --film-speed; .png/.svg/.pdf is a strip of frames one "
                        "period of the motion apart (a revolution rolling, a cycle walking) (default: none)")
    r.add_argument("--film-speed", type=_film_speed, default=None, metavar="X",
                   help="--film .gif/.mp4: robot seconds per second of film, unitless (default 1: real time)")
    r.add_argument("--film-every", type=_film_every, default=None, metavar="S",
                   help="--film strip: seconds of robot time between its frames, in s (default: the motion's own period, "
                        "else the run in 8 even steps)")
    r.add_argument("--timestep-ms", type=_timestep, metavar="MS",
                   help="--physics: the physics time step in ms, 0.01..2.5 (default 1)")
    ens = r.add_argument_group("ensembles (--physics; w2r.hil.studies.ensemble)")
    ens.add_argument("--ensemble", type=_members, metavar="N",
                     help="run N members, each drawing the spec's estimated parameters from their intervals, "
                          "an IMU noise seed and a start pitch (and, with --step-mm H@X, the step's position); "
                          "report the success rate and each figure's median and 5-95 %% band; --csv gets one "
                          "row per member, --seed seeds the draws (a count, 1..1000; default: one run, no ensemble)")
    ens.add_argument("--sensitivity", action="store_true",
                     help="instead of an ensemble: the nominal spec, then each estimated parameter at either "
                          "end of its interval with the rest nominal")
    ens.add_argument("--nominal", action="store_true",
                     help="--ensemble: keep the spec's values; draw only the noise seeds, start pitches and "
                          "step positions")
    ens.add_argument("--attribute", action="store_true",
                     help="--ensemble: also fit each figure of the successful members on their draws and name the "
                          "estimates that move it most, with the fit's figure at the spec's own values "
                          "(needs 2 successful members per drawn estimate, plus 2)")
    ens.add_argument("--workers", type=int, metavar="K",
                     help="number of local worker processes (default: the machine's cores; 1 runs in this process)")
    ens.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                     help="run the members on this Dask scheduler's workers (default: none, local workers)")
    ens.add_argument("--figure", type=_figure, metavar="BANDS.png",
                     help="the members' figures as strip plots with median and band (default: none)")

    pr = sub.add_parser("params", help="list the robot's physical parameters with their sources or intervals")
    pr.add_argument("--gait", metavar="SPEC.yaml", help="gait spec (default: the repository's gait.yaml)")
    pr.add_argument("--markdown", action="store_true", help="a Markdown table (as docs/twin.md quotes it)")
    return ap


def _check_stand(args):
    """--hand / --wiring / --eeprom: what they can be combined with."""
    imu_faults = [w for w in args.wiring if w.startswith("imu-")]
    if imu_faults and not args.hand:
        raise UsageError("--wiring %s turns the board on the body: it needs the stand's IMU world, --hand FILE"
                         % ",".join(imu_faults))
    if args.hand and (args.loop or args.segment):
        raise UsageError("--loop and --segment belong to --imu REC.csv, not to --hand")
    if args.eeprom and os.path.exists(args.eeprom):
        size = os.path.getsize(args.eeprom)
        if size not in (256, 256 + 64):   # 320: with the USERROW the firmware wrote
            raise UsageError("--eeprom %s: %d bytes, but the ATmega4809's EEPROM is 256 (not an image "
                             "this command wrote)" % (args.eeprom, size))


def _figure(text):
    if os.path.splitext(text)[1].lower() not in (".png", ".svg", ".pdf"):
        raise argparse.ArgumentTypeError("%r: the figure is a .png, .svg or .pdf file" % text)
    return text


def _timestep(text):
    v = _number(text, "milliseconds")
    if not 0.01 <= v <= 2.5:
        raise argparse.ArgumentTypeError("%s ms is outside 0.01..2.5 (the physics time step)" % text)
    return v


def _members(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError("%r is not a whole number of members" % text) from None
    if not 1 <= v <= 1000:
        raise argparse.ArgumentTypeError("%s is outside 1..1000 members" % text)
    return v


def _reexec_sanitized(argv):
    """The ASan runtime must be preloaded: rerun this command under it."""
    env = hilbuild.sanitizer_env()
    env["W2R_HIL_SANITIZED"] = "1"
    os.execvpe(sys.executable, [sys.executable, "-m", "w2r.hil.cli"] + list(argv), env)


def _say_source(recording):
    """Which part of a monitor log is replayed, and where its mode requests
    come from when it is not a `# modes:` line (stderr: stdout is the run's)."""
    from .recording import describe_cut, describe_segments
    for note in (describe_cut(recording), describe_segments(recording)):
        if note:
            print("%s: %s" % (PROG, note), file=sys.stderr)
    if recording.modes_from == "req_mode":
        print("%s: %s: mode requests from its req_mode column: %s"
              % (PROG, recording.path, " ".join("%s@%g" % (m, t) for t, m in recording.modes)),
              file=sys.stderr)


def _check_times(args, recording):
    """A fault or mode request after the run's end would never happen."""
    if args.verb == "run":
        if args.duration is not None:
            end, why = args.duration, "--duration"
        elif args.physics:
            from .session import PHYSICS_DURATION_S
            end, why = PHYSICS_DURATION_S, "the --physics default duration"
        else:
            end, why = recording.duration_s, "the recording's length"
    elif args.loop or args.physics or getattr(args, "hand", None):
        return
    else:
        end, why = recording.duration_s, "the recording's length"
    timed = [("--fault %s%s@%g" % (k, ":" + leg if leg else "", t), t) for k, leg, t in args.fault if t is not None]
    timed += [("--mode %s@%g" % (m, t), t) for t, m in getattr(args, "mode", [])]
    for what, t in timed:
        if t > end:
            raise UsageError("%s is past the end of the run at %.3f s (%s)" % (what, end, why))


def _check_outputs(args):
    """--csv and --film pass the output-path rule (codegen/outpath.py)
    before the recording is read or the firmware built: a missing folder
    or a device there is said at once, not after the whole simulation."""
    from w2r.codegen.outpath import OutputError, check
    for opt in ("csv", "film"):
        path = getattr(args, opt, None)
        if path:
            try:
                check(path)
            except OutputError as e:
                raise UsageError("--%s %s: %s" % (opt, path, e.strerror)) from None
    if args.film and os.path.realpath(args.film) == os.path.realpath(args.csv):
        raise UsageError("--film %s is the --csv file too: give them two names" % args.film)


def _check_length(args, recording, model):
    """A replay as long as its recording: within the hour a run may last,
    and at least one telemetry period (else the log is a header alone)."""
    span = recording.duration_s
    if args.duration is None and span > MAX_RUN_S:
        raise UsageError("%s spans %.6g s (t_s %.6g .. %.6g), more than the %g s a run may last: "
                         "pass --duration S to replay its start"
                         % (recording.path, span, recording.t_first, recording.t_last, MAX_RUN_S))
    period = 1.0 / model.telemetry.rate_hz
    run_s = args.duration if args.duration is not None else span
    if run_s < period and not args.loop:
        raise UsageError("%s spans %.3g s, less than one telemetry period (%g s at %g Hz): the log would "
                         "hold no row" % (recording.path, run_s, period, model.telemetry.rate_hz))


# The collector's state as main() found it (start-up runs with it off;
# _collect() puts it back before the emulation).
_gc = {"enabled": True, "froze": False}


def main(argv=None):
    # Start-up (the generator's modules, the unpickled model, the parser)
    # allocates only what lives until exit, so a collection there finds no
    # garbage; ~25 of them ran in each `run --physics`.
    _gc.update(enabled=gc.isenabled(), froze=False)
    gc.disable()
    try:
        from w2r.codegen.cli_common import guard
        return guard(PROG, _main, argv)
    finally:
        if _gc["froze"]:   # for a caller that goes on after main() returns
            gc.unfreeze()
        if _gc["enabled"]:
            gc.enable()


def _collect():
    """The collector back on for the emulation, which makes garbage; what
    start-up made is frozen first, so its collections do not walk it again."""
    if not gc.get_freeze_count():
        gc.freeze()
        _gc["froze"] = True
    if _gc["enabled"]:
        gc.enable()


@atexit.register
def _no_collection_at_exit():
    # Interpreter shutdown runs full collections over every tracked object
    # still held (modules, the model, argparse: ~17,000), ~15 ms after the
    # command has written, renamed and closed all it had to. Frozen objects
    # are skipped by them; whatever nothing refers to is still freed by
    # reference counting, and atexit handlers, weakref.finalize callbacks
    # and the flushing of stdout/stderr do not depend on the collector.
    gc.freeze()


def _study(args):
    """run --physics --ensemble N / --sensitivity (w2r.hil.studies.ensemble)."""
    from w2r.codegen.cli_common import OutputError
    from w2r.codegen.design.spec import UserError

    from . import session
    from .studies import ensemble
    try:
        if not args.physics:
            raise UsageError("--ensemble and --sensitivity run the physics twin: add --physics")
        if args.ensemble and args.sensitivity:
            raise UsageError("--ensemble N and --sensitivity are two studies: give one")
        if args.nominal and not args.ensemble:
            raise UsageError("--nominal belongs to --ensemble N")
        if args.attribute and (not args.ensemble or args.nominal):
            raise UsageError("--attribute fits the draws of an --ensemble N (without --nominal, nothing is drawn)")
        for name in ("fault", "set", "film", "leg_start"):
            if getattr(args, name):
                raise UsageError("--%s is not varied by an ensemble (give it to a single run)"
                                 % name.replace("_", "-"))
        if args.imu_noise is not None or args.serial_noise:
            raise UsageError("an ensemble draws its own IMU noise seeds; --imu-noise and --serial-noise "
                             "are for single runs")
        _, spec_path = session.load_model(args.gait, view=True)
        _check_times(args, None)
        _collect()
        return ensemble.run_cli(args, spec_path, None)
    except (UsageError, session.SpecError, UserError) as e:
        print("%s: %s" % (PROG, e), file=sys.stderr)
        return 2
    except OutputError as e:
        print("%s: %s" % (PROG, e), file=sys.stderr)
        return 2
    except (hilbuild.BuildError, session.EmulationError) as e:
        print("%s: %s" % (PROG, e), file=sys.stderr)
        return 1


def _main(argv=None):
    from w2r.codegen.cli_common import completion
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = parser()
    completion(ap)
    args = ap.parse_args(argv)
    if args.verb == "params":
        from .params import run_cli as params_cli
        return params_cli(args)
    if args.sanitize and not os.environ.get("W2R_HIL_SANITIZED"):
        try:
            _reexec_sanitized(argv)
        except hilbuild.BuildError as e:
            print("%s: %s" % (PROG, e), file=sys.stderr)
            return 1
    from . import session
    try:
        if args.verb == "run" and (args.ensemble or args.sensitivity):
            return _study(args)
        if args.verb == "run" and (args.workers is not None or args.scheduler or args.figure or args.nominal
                                   or args.attribute):
            raise UsageError("--workers, --scheduler, --figure, --nominal and --attribute belong to --ensemble N or "
                             "--sensitivity")
        if not args.physics:
            for name in ("friction", "slope_deg", "step", "imu_noise", "loop_cost") + (
                    ("film", "film_speed", "film_every") if args.verb == "run" else ()):
                if getattr(args, name) is not None:
                    raise UsageError("--%s needs --physics" % {"step": "step-mm"}.get(name, name).replace("_", "-"))
        if args.verb == "run":
            _check_outputs(args)
        if args.verb == "serve":
            _check_stand(args)
        # a run's samples stream from the file as it replays (memory flat in
        # its length); a loop needs the whole lap at once
        recording = None if (args.physics or getattr(args, "hand", None)) else \
            load(args.imu, segment=args.segment, stream=args.verb == "run" and not args.loop)
        if recording is not None:
            _say_source(recording)
        model, spec_path = session.load_model(args.gait, view=True)
        if args.verb == "run":
            _check_film(args)
            if args.loop and args.duration is None:
                raise UsageError("run --loop needs --duration (a looping recording never ends)")
        _check_times(args, recording)
        if args.verb == "run" and recording is not None:
            _check_length(args, recording, model)
        _collect()
        if args.verb == "run":
            return session.run(args, recording, model, spec_path)
        from . import serve
        return serve.serve(args, recording, model, spec_path)
    except (RecordingError, UsageError, session.SpecError) as e:
        print("%s: %s" % (PROG, e), file=sys.stderr)
        return 2
    except (hilbuild.BuildError, session.EmulationError) as e:
        print("%s: %s" % (PROG, e), file=sys.stderr)
        return 1
    except BrokenPipeError:
        # `w2r-hil run ... | head`: the CSV is written; the reader left
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    # `python -m w2r.hil.cli`: run the imported module, so that session.py's
    # `from .cli import UsageError` is the class main() catches
    from w2r.hil.cli import main as _main
    sys.exit(_main())

"""The emulated device and ``w2r-hil run`` (headless, virtual time only);
``serve`` (a pseudo-terminal paced to the wall clock) is hil/serve.py.

Both wrap one :class:`Emulator`: the firmware library built for the spec,
the recording (or, with ``--physics``, the MuJoCo twin built from the spec by
w2r.hil.twin.mjcf.build_mjcf), faults, and optional noise on the serial link.
"""

import array
import bisect
import collections
import operator
import os
import random
import sys

from . import build as hilbuild
from .device import LEGS, TRUTH_COLUMNS, TRUTH_FIELDS, TWIN_DOUBLES, Device, HilError, Physics, config_from_spec
from .errors import UsageError

CHUNK_US = 100000       # virtual time between link polls in `run` (the output does not depend
                        # on it: requests are sent at their own times; fewer polls, less
                        # Python per virtual second)
BRIDGE_BYTES = 512      # host bytes the USB-serial bridge holds before the host must wait
                        # (about 44 ms of wire time at 115200 baud; the mEDBG's exact figure
                        # is not published: a bound of this order is what matters)
QUIET_CHUNK_US = 5000000  # and once `run` has nothing left to send (about 500 telemetry rows, 32 kB)
SERVE_CHUNK_US = 2000   # and in `serve` (keeps the pty latency ~2 ms x speed)
PARAM_WAIT_US = 100000  # how long `run` waits for one --set value's readback (w2r-host set's
                        # default wait is longer, but a virtual device answers in a few ms)


class SpecError(Exception):
    """The spec does not load: its diagnostics (one line per error)."""


class EmulationError(Exception):
    """The emulation failed: firmware hang, build or protocol trouble."""


def load_model(path=None, view=False):
    """(model, path) of a spec (default: the repository's gait.yaml), or
    SpecError. view=True: the plain-data SpecView a run reads (hil.specview;
    a warm cache imports none of the generator's model), else the
    validated w2r.codegen model."""
    path = path or str(hilbuild.default_spec())
    if not os.path.isfile(path):
        raise SpecError("%s: no such spec file" % path)
    try:
        if view:
            from .specview import load_view
            return load_view(path), path
        return hilbuild.load_model(path), path
    except Exception as e:
        from w2r.codegen import SpecInvalid
        if isinstance(e, SpecInvalid):
            raise SpecError(str(e).strip()) from None
        raise


class Noise:
    """Per-byte corruption / loss on one direction of the link (seeded)."""

    def __init__(self, rate, seed):
        self.rate = rate
        self.rng = random.Random(seed)
        self.dropped = self.corrupted = 0

    def __call__(self, data):
        if not self.rate or not data:
            return data
        out = bytearray()
        rnd = self.rng.random
        for b in data:
            if rnd() < self.rate:
                if rnd() < 0.5:
                    self.dropped += 1
                    continue
                b ^= self.rng.randint(1, 255)
                self.corrupted += 1
            out.append(b)
        return bytes(out)


class Emulator:
    """Firmware + models for one recording and spec, with faults and noise."""

    def __init__(self, recording, model, spec_path, loop=False, faults=(), noise=0.0, seed=1,
                 sanitize=False, sketch=False, physics=None, leg_start=None, osc_error_pct=0.0, bod=0,
                 wifi=None, wiring=(), lib=None):
        """lib: the library build() gave for this spec and variant, when a
        caller running many sessions of one spec file found it once."""
        from .specview import SpecView
        from .stand import apply_wiring, dead_encoders
        self.model = model
        self.spec_path = str(spec_path)
        if isinstance(model, SpecView):
            self.layout = model.layout
        else:
            from w2r.codegen.protocol import layout_dict
            self.layout = layout_dict(model)
        initial = check_leg_start(model, leg_start or {})
        if lib is None:
            lib = hilbuild.build("asan" if sanitize else "normal", sketch=sketch, spec=spec_path, model=model)
        try:
            cfg = config_from_spec(model, loop=loop, initial_deg=initial, osc_error=osc_error_pct / 100.0)
            apply_wiring(cfg, wiring)
            self.dev = Device(recording, cfg, str(lib),
                              physics=physics, model=model)
        except HilError as e:
            raise EmulationError(str(e)) from None
        self.physics = physics
        self.dev.set_bod(bod)
        if wifi is not None:
            try:
                self.dev.wifi_open(*wifi[:2])
                if len(wifi) > 2:
                    self.dev.wifi_announce(wifi[2])
                if len(wifi) > 3 and wifi[3]:
                    self.dev.wifi_ap(*wifi[3])
            except HilError as e:
                raise EmulationError(str(e)) from None
        for leg in dead_encoders(wiring):
            self.dev.fault_encoder_stuck(leg, 0.0)
        for kind, leg, t in faults:
            if kind == "imu-absent":
                self.dev.fault_imu_absent(0xFF)
            elif kind == "imu-int-dead":
                self.dev.fault_imu_int_dead()
            elif kind == "imu-freeze":
                self.dev.fault_imu_freeze(t)
            elif kind == "encoder-stuck":
                self.dev.fault_encoder_stuck(leg, t)
            elif kind == "spi-hang":
                self.dev.fault_spi_hang(t)
            elif kind == "link-lost":
                self.dev.fault_link_lost(t)
            elif kind == "wifi-drop":
                self.dev.fault_wifi_drop(t)
            elif kind == "nina-hang":
                self.dev.fault_nina_hang(t)
        # Separate streams per direction: what one side sends never shifts
        # the noise the other side sees.
        self.down = Noise(noise, seed)
        self.up = Noise(noise, seed + 1000003)
        self.end_s = None if (loop or physics is not None) else self.dev.end_s

    def setup(self):
        try:
            self.dev.setup()
        except HilError as e:
            raise EmulationError(str(e)) from None

    def advance(self, t_us):
        """Run to t_us; returns the device's bytes (after link noise)."""
        try:
            data = self.dev.run_read(t_us)
        except HilError as e:
            raise EmulationError(str(e)) from None
        return self.up(data)

    def send(self, data):
        self.dev.write(self.down(data))

    def mode_frame(self, encoder, mode):
        return encoder.encode("set_mode", list(self.layout["modes"]).index(mode))

    def leg_ranges(self):
        return {name: (self.dev.leg(i)["min_seen_deg"], self.dev.leg(i)["max_seen_deg"])
                for i, name in enumerate(LEGS)}


def check_leg_start(model, leg_start):
    """Leg angles at power-up per leg (default 0), each inside its mechanical range."""
    out = []
    for leg in model.legs:
        deg = float(leg_start.get(leg.name, 0.0))
        lo, hi = leg.range_deg
        if not lo <= deg <= hi:
            raise UsageError("--leg-start %s=%g is outside legs.%s.range_deg [%g, %g] of the spec (a leg cannot "
                             "start beyond its stops)" % (leg.name, deg, leg.name, lo, hi))
        out.append(deg)
    return tuple(out)


def twin_physics(model, args, history):
    """The twin for a spec and the command line's world options (its MJCF
    from the cache, twin.mjcf.cached_mjcf: byte for byte what build_mjcf
    gives)."""
    from .twin.mjcf import World, cached_mjcf, twin_figures
    fig = twin_figures(model)
    kw = {"friction": args.friction if args.friction is not None else fig["floor_friction"]}
    if getattr(args, "timestep_ms", None) is not None:
        kw["timestep_s"] = args.timestep_ms / 1000.0
    if args.slope_deg is not None:
        kw["slope_deg"] = args.slope_deg
    if args.step is not None:
        kw["step_mm"], kw["step_x_m"] = args.step
    try:
        xml, meta = cached_mjcf(model, World(**kw))
    except ValueError as e:
        raise UsageError(str(e)) from None
    noise = 1.0 if args.imu_noise is None else args.imu_noise
    from . import loopcost
    try:
        cost = loopcost.table(getattr(args, "loop_cost", None) or "mean")
    except loopcost.LoopCostError as e:
        raise UsageError(str(e)) from None
    return Physics(xml, meta, noise_scale=noise, seed=args.seed, history=history,
                   imu_tilt_deg=fig["imu_tilt_deg"], figures=fig, loop_cost=cost)


def _wifi_args(args):
    """--wifi IP:PORT and --wifi-announce PORT as the emulator takes them."""
    wifi = getattr(args, "wifi", None)
    if wifi is None:
        return None
    return tuple(wifi) + (getattr(args, "wifi_announce", 4211), getattr(args, "wifi_ap", None))


def make_emulator(args, recording, model, spec_path, history=False):
    physics = twin_physics(model, args, history) if getattr(args, "physics", False) else None
    return Emulator(recording, model, spec_path, loop=args.loop, faults=args.fault,
                    noise=args.serial_noise, seed=args.seed, sanitize=args.sanitize,
                    sketch=args.self_test_sketch, physics=physics, leg_start=getattr(args, "leg_start", None),
                    osc_error_pct=getattr(args, "osc_error", 0.0), bod=getattr(args, "bod", 0),
                    wifi=_wifi_args(args), wiring=getattr(args, "wiring", ()))


# ---------------------------------------------------------------- run


class Replay:
    """What a headless replay produced: telemetry rows (CSV lines; or, when
    streamed to a sink, only their count), state transitions (t_s, from,
    to), the identify frame, link statistics."""

    def __init__(self, columns, meta=None):
        self.columns = columns
        self.meta = dict(meta or {})   # where the log came from (w2r.host.logmeta)
        self.params = []       # (name, status, value now in force) per readback
        self.lines = []
        self.rows = 0
        self.transitions = []
        self.identify = None
        self.link = None
        self.homed_s = None     # when telemetry first said both legs homed
        self.log = None         # a physics run's SummaryColumns (the twin summary's input)
        self.faults = []        # (t_s, fault, state it struck in) where telemetry's fault changes to one
        # device restarts (its t_s began again) before each fault / transition
        self.fault_restarts = []
        self.transition_restarts = []
        self.restarts = 0

    def header(self):
        from w2r.host.logmeta import csv_lines
        lead = "".join(line + "\n" for line in csv_lines(self.meta)) if self.meta else ""
        return lead + ",".join(self.columns) + "\n"

    def csv_text(self):
        return self.header() + "".join(line + "\n" for line in self.lines)


def param_ids(layout, settings):
    """[(id, name, value)] for (name, value) settings; UsageError names an
    unknown parameter."""
    by_name = {p["name"]: p for p in layout["params"]}
    out = []
    for name, value in settings:
        if name not in by_name:
            from difflib import get_close_matches
            guess = get_close_matches(name, list(by_name), n=1, cutoff=0.5)
            raise UsageError("--set %s: the spec has no parameter %r%s" % (
                name, name, "; did you mean %r?" % guess[0] if guess else ""))
        out.append((by_name[name]["id"], name, value))
    return out


def _marks(end_us, pending):
    """Poll instants: the fixed grid, each request's time and the end, in
    order (a generator: a long run holds none of them in memory)."""
    extra = sorted(set(t for t, _ in pending if 0 < t < end_us))
    k = 0
    for mark in range(CHUNK_US, end_us, CHUNK_US):
        while k < len(extra) and extra[k] <= mark:
            if extra[k] < mark:
                yield extra[k]
            k += 1
        yield mark
    yield from extra[k:]
    yield end_us


def replay(emu, schedule, duration_s, sink=None, params=(), on_mark=None):
    """Run emu from power-up for duration_s of virtual time, sending each
    (t_s, mode) request of schedule at its time; decode what comes back.
    params: (id, name, value) set over the link at power-up, before any
    mode request, with the same set_param frames as `w2r-host set`.

    sink: a text file the telemetry rows are written to as they arrive
    (after the header, which the caller writes); without one they are kept
    in the result's ``lines``. on_mark(t_us): called at each poll instant
    (a progress bar's robot time)."""
    from w2r.host.framing import Encoder, FrameDecoder
    from w2r.host.rows import RowMaker
    layout = emu.layout
    decoder = FrameDecoder(layout, directions=("device",))
    rows = RowMaker(layout)
    encoder = Encoder(layout)
    states = list(layout["states"])
    twin = emu.physics is not None
    from w2r.host import logmeta
    result = Replay(list(rows.columns) + (list(TRUTH_COLUMNS) if twin else []),
                    logmeta.for_run(layout, emu.spec_path, (getattr(emu.model, "robot", None) or {}).get("name", "")))
    end_us = int(round(duration_s * 1e6))
    emu.setup()
    if sink is not None:
        sink.write(result.header())
    # The firmware refuses walk / roll until its legs are homed: a request
    # scheduled earlier waits for the first telemetry frame that says so.
    tel_fields = [f[0] for f in layout["messages"]["telemetry"]["fields"]]
    homed = {"ok": "homed" not in tel_fields}
    # The twin's ground truth, once per ms of world time, in time order,
    # as the native buffer gives it (device.twin_truth); a row takes the
    # latest state at or before its device time t_ms (a timestep that does
    # not divide 1 ms leaves gaps). Rows come in time order too, so a state
    # is passed once and only the one a row may still take is kept:
    # constant memory on long runs. The states' t_s are whole ms (to 1e-12),
    # so "at or before t_ms" is t_s <= (t_ms + 0.5) / 1000, found by bisection.
    truth = collections.deque()   # [t_s array, values array, first state not yet passed]
    cur = [None]
    width = TWIN_DOUBLES
    nfields = len(TRUTH_FIELDS)
    no_truth = ",".join([""] * len(TRUTH_FIELDS))
    t_ms_at = rows.idx["t_ms"]
    homed_at = rows.idx.get("homed")
    iter_unpack = rows.struct.iter_unpack
    row_lines = rows.lines
    if twin:
        result.log = SummaryColumns(result.columns)
        collect = result.log.add
    fault_at, state_at = rows.idx["fault"], rows.idx["state"]
    fault_of = operator.itemgetter(fault_at)
    fault_names = list(layout["faults"])
    last = {"fault": 0, "state": 0, "t": -1}
    all_homed = (1 << len(LEGS)) - 1
    # Telemetry frames come out of the decoder in bulk (their SEQs and
    # payloads, FrameDecoder.feed's split), are unpacked in one call and
    # formatted in one (RowMaker.lines): no Python object or call per frame
    # besides its row. Every other frame is a Frame, in order.
    tel_id = layout["messages"]["telemetry"]["id"]

    def truth_at(t_ms):
        x = (t_ms + 0.5) / 1000.0
        while truth:
            chunk = truth[0]
            ts, values, lo = chunk
            i = bisect.bisect_right(ts, x, lo)
            if i > lo:
                k = (i - 1) * width + 1
                cur[0] = tuple(values[k:k + nfields])
            if i < len(ts):
                chunk[2] = i
                break
            truth.popleft()
        return cur[0]

    def telemetry(seqs, payloads):
        """The frames' values, and what they tell the run (homed, faults)."""
        values = list(iter_unpack(b"".join(payloads)))
        if not homed["ok"]:
            for v in values:
                if v[homed_at] & 0x7F == all_homed:
                    homed["ok"] = True
                    result.homed_s = v[t_ms_at] / 1000.0
                    break
        faults = list(map(fault_of, values))
        ts = [v[t_ms_at] for v in values]
        restarted = bool(ts) and (ts[0] <= last["t"] or any(b <= a for a, b in zip(ts, ts[1:])))
        if restarted or faults.count(last["fault"]) != len(faults):
            for v in values:
                if v[t_ms_at] <= last["t"]:
                    # a reset (the watchdog's): the state before it is not where this row's fault struck
                    result.restarts += 1
                    last["state"] = v[state_at]
                last["t"] = v[t_ms_at]
                if v[fault_at] != last["fault"]:
                    if v[fault_at]:
                        # the state it struck in: this row may already show the stop
                        result.faults.append((v[t_ms_at] / 1000.0, _name(fault_names, v[fault_at]),
                                              _name(states, last["state"])))
                        result.fault_restarts.append(result.restarts)
                    last["fault"] = v[fault_at]
                last["state"] = v[state_at]
        else:
            last["state"] = values[-1][state_at]
            last["t"] = values[-1][t_ms_at]
        return values

    def emit(seqs, values):
        """The frames' rows, to the sink or the result."""
        batch = row_lines(seqs, values)
        if twin:
            for k, v in enumerate(values):
                s = truth_at(v[t_ms_at])
                batch[k] += "," + (TRUTH_FMT % s if s is not None else no_truth)
            collect(batch)
        result.rows += len(batch)
        if sink is None:
            result.lines += batch
        else:
            batch.append("")
            sink.write("\n".join(batch))

    # A long streamed replay formats and writes its rows on a second thread
    # (_Writer), while this one is in the emulation, which runs without the
    # GIL: the two halves of the work overlap on a machine with two cores.
    # One writer, in order: the same bytes. (The twin's rows take its ground
    # truth as they are made, so a twin run stays on one thread.)
    writer = _Writer(emit) if sink is not None and not twin and duration_s >= THREADED_MIN_S else None
    done = False

    def take(data):
        if twin:
            got = emu.dev.twin_truth()
            if got is not None:
                truth.append([got[0], got[1], 0])
        seqs, payloads = [], []
        frames = decoder.feed(data, split=(tel_id, seqs, payloads))
        if seqs:
            values = telemetry(seqs, payloads)
            if writer is None:
                emit(seqs, values)
            else:
                writer.put(seqs, values)
        for frame in frames:
            if frame.name == "event":
                v = decoder.values(frame)
                # Events come apart from the telemetry (a read may hold a
                # restart and events from both sides of it): a time that goes
                # back among the events themselves is their restart.
                t = v["t_ms"] / 1000.0
                n = result.transition_restarts[-1] if result.transitions else 0
                if result.transitions and t <= result.transitions[-1][0]:
                    n += 1
                result.transitions.append((t, _name(states, v["from_state"]), _name(states, v["to_state"])))
                result.transition_restarts.append(min(n, result.restarts))
            elif frame.name == "identify":
                # The last one: the firmware sends it again when its IMU pacing changes.
                result.identify = decoder.values(frame)
            elif frame.name == "param":
                v = decoder.values(frame)
                names = {p["id"]: p["name"] for p in layout["params"]}
                status = layout["ack_status"][v["status"]][0] if v["status"] < len(layout["ack_status"]) else "?"
                result.params.append((names.get(v["param"], "?"), status, v["value"]))

    try:
        # Poll on a fixed grid and send each mode request at its own time, so
        # the byte stream depends on nothing but the inputs.
        pending = sorted((int(round(t * 1e6)), m) for t, m in schedule)
        # A spec with a link watchdog stops a robot whose host goes quiet: this
        # run is the host, so it sends heartbeats as `w2r-host monitor` does.
        beats = []
        if layout.get("link_timeout_s"):
            # imported here: host.monitor pulls in the serial link and its client
            from w2r.host.monitor import heartbeat_period
            every = int(round(heartbeat_period(layout) * 1e6))
            beats = list(range(every, end_us, every))
        t_now = 0
        # The firmware answers each set_param with a readback and drops a frame
        # its transmit buffer has no room for, as the board does: so, like
        # `w2r-host set`, send one value and wait for its readback before the
        # next (polled every SERVE_CHUNK_US; a value never read back is left for
        # check_params to report after PARAM_WAIT_US).
        for pid, _, value in params:
            emu.send(encoder.encode("set_param", pid, value))
            want, waited = len(result.params) + 1, 0
            while len(result.params) < want and waited < PARAM_WAIT_US and t_now < end_us:
                t_next = min(t_now + SERVE_CHUNK_US, end_us)
                take(emu.advance(t_next))
                waited += t_next - t_now
                t_now = t_next
        k = 0
        for mark in _marks(end_us, pending + [(t, None) for t in beats]):
            if mark <= t_now:
                continue
            while k < len(beats) and beats[k] <= t_now:
                emu.send(encoder.encode("heartbeat"))
                k += 1
            while pending and pending[0][0] <= t_now and homed["ok"]:
                emu.send(emu.mode_frame(encoder, pending.pop(0)[1]))
            if not pending and k == len(beats):
                # Nothing left to send: when the link is read changes nothing
                # (the device's output waits, unbounded, for the host), so it is
                # read less often: fewer foreign calls and bigger batches.
                mark = max(mark, min(end_us, t_now + QUIET_CHUNK_US))
            take(emu.advance(mark))
            t_now = mark
            if on_mark is not None:
                on_mark(mark)
        done = True
    finally:
        if writer is not None:
            writer.close(failing=not done)
    result.link = decoder.stats
    return result


THREADED_MIN_S = 60.0   # robot seconds from which a streamed replay writes on a second thread


class _Writer:
    """Calls fn(*item) for each put(item), in order, on one thread of its
    own. close() waits for the rest and raises what fn raised (put raises
    it too, as soon as it is known); close(failing=True), after an
    exception in the caller, drops what is left: nothing is written once
    the run failed."""

    def __init__(self, fn):
        import queue
        import threading
        self.fn, self.error, self.dropping = fn, None, False
        # Bounded: a few batches ahead at most (memory stays flat).
        self.q = queue.Queue(maxsize=4)
        self.thread = threading.Thread(target=self._run, name="w2r-hil rows", daemon=True)
        self.thread.start()

    def _run(self):
        while True:
            item = self.q.get()
            if item is None:
                return
            if self.error is None and not self.dropping:
                try:
                    self.fn(*item)
                except BaseException as e:  # handed to the caller's thread
                    self.error = e

    def put(self, *item):
        if self.error is not None:
            raise self.error
        self.q.put(item)

    def close(self, failing=False):
        """failing: the caller is unwinding an exception of its own."""
        if failing:
            self.dropping = True
        self.q.put(None)
        self.thread.join()
        if self.error is not None and not failing:
            raise self.error


# Ground truth in the CSV: 10 um, 0.001 deg, 0.1 mW (fixed decimals: the same
# run gives the same bytes).
TRUTH_FMT = ",".join(["%.5f", "%.5f", "%.3f", "%.5f", "%.5f", "%.5f", "%.5f", "%.4f"])
PHYSICS_DURATION_S = 10.0


def run(args, recording, model, spec_path, out=None):
    out = out or sys.stdout
    physics = getattr(args, "physics", False)
    emu = make_emulator(args, recording, model, spec_path, history=physics)
    if physics:
        schedule = sorted(args.mode)
        duration = args.duration if args.duration is not None else PHYSICS_DURATION_S
    else:
        schedule = sorted(args.mode) if args.mode else list(recording.modes)
        duration = args.duration if args.duration is not None else recording.duration_s
        # The library has copied the samples; the command is done with them.
        recording.release()
    settings = param_ids(emu.layout, getattr(args, "set", []))
    with AtomicCsv(args.csv) as sink:
        # Rows stream to a temporary file beside the target, renamed into
        # place only when the run succeeded: constant memory on long logs,
        # and still the whole file or nothing.
        from w2r.codegen.progress import progress
        with progress("w2r-hil run", total=duration, unit="s robot time", fmt="{:.1f}") as advance:
            result = replay(emu, schedule, duration, sink=sink, params=settings,
                            on_mark=lambda t_us: advance(to=t_us / 1e6))
        check_params(result, settings)
        if not result.rows:
            # A header-only log is no run (analyze refuses it, the summary
            # crashed on it): said here, and nothing is written.
            noise = getattr(args, "serial_noise", 0.0)
            raise EmulationError(
                "no telemetry frame reached the host intact in %.3f s (%d CRC errors, %d bytes skipped)%s; "
                "nothing written" % (duration, result.link.crc_errors, result.link.skipped,
                                     ": --serial-noise %g corrupts or drops that share of the bytes, and a "
                                     "telemetry frame survives it with probability %.2g"
                                     % (noise, (1 - noise) ** _telemetry_bytes(emu.layout)) if noise else ""))
        ident = result.identify
        if ident is not None and ident.get("spec_hash") != model.spec_hash:
            raise EmulationError("the firmware announced spec hash %08x, the spec is %08x (stale build?)"
                                 % (ident.get("spec_hash"), model.spec_hash))
    if getattr(args, "mcap", None):
        _write_mcap(args, result, model, spec_path)
    injected = injected_faults(args.fault)
    if not args.quiet:
        for line in transition_lines(result, injected):
            print(line, file=out)
        stats = emu.dev.serial_stats()
        osc = getattr(args, "osc_error", 0.0)
        if osc:
            host = emu.dev.config.baud
            print("oscillator %+g %% (SIGROW.OSC16ERR5V %+d): the device's USART at %d baud, the host's at %d "
                  "(%+.2f %%)" % (osc, int(round(osc / 100.0 * 1024)), stats["baud"], host,
                                  (stats["baud"] / host - 1) * 100), file=out)
        wd = emu.dev.watchdog()
        if wd["resets"]:
            print("watchdog: %d reset%s, the last at %.3f s (period %.1f ms)"
                  % (wd["resets"], "" if wd["resets"] == 1 else "s", wd["last_reset_us"] / 1e6,
                     wd["period_us"] / 1e3 if wd["period_us"] else 0.0), file=out)
        if ident is not None:
            print(device_line(emu.layout, ident), file=out)
        print("%s: %d telemetry rows in %s, %d transitions, %.3f s virtual; faults: %s; link: %d crc errors, "
              "%d frames lost, %d bytes skipped; TX ring overflows %d; legs %s"
              % ("w2r-hil run", result.rows, args.csv, len(result.transitions), duration,
                 fault_summary(result, injected),
                 result.link.crc_errors, result.link.lost, result.link.skipped, stats["tx_overflows"],
                 ", ".join("%s %.1f..%.1f deg" % (k, lo, hi) for k, (lo, hi) in emu.leg_ranges().items())),
              file=out)
    if physics:
        summary = twin_summary(args.csv, model, spec_path, emu.dev.twin_state(), log=result.log, meta=result.meta)
        if not args.quiet:
            print(summary, file=out)
        warned, first_t, first = emu.dev.twin_warnings()
        if warned:
            # MuJoCo's own words, here rather than on stdout and in a
            # MUJOCO_LOG.TXT in the user's folder
            print("w2r-hil run: MuJoCo warned %d time%s, the first at %.3f s: %s"
                  % (warned, "" if warned == 1 else "s", first_t, first), file=sys.stderr)
        if args.film:
            from w2r.host.errors import HostError

            from w2r.codegen.progress import status

            from .film import render_film
            try:
                with status("drawing the film %s" % os.path.basename(args.film)):
                    said = render_film(args.csv, model, args.film, speed=getattr(args, "film_speed", None),
                                       every_s=getattr(args, "film_every", None))
            except HostError as e:
                raise UsageError(str(e)) from None
            if not args.quiet:
                print("film: %s (%s)" % (args.film, said.text), file=out)
    return 0


def device_line(layout, ident):
    """What the firmware's last identify frame says of the board, as the
    monitor shows it: 'device: reset power_on, bod off, imu int1'."""
    from w2r.host.framing import bod_text, imu_pacing_text, params_source_text, reset_cause_text
    return "device: reset %s, bod %s, %s, %s" % (reset_cause_text(layout, ident["reset_cause"]),
                                                 bod_text(layout, ident["bod"]),
                                                 imu_pacing_text(layout, ident["imu_pacing"]),
                                                 params_source_text(layout, ident.get("params", 0)))


def injected_faults(faults):
    """(t_s, name, as given on the command line) of each --fault, in time
    order; imu-absent holds from power-up (t_s None)."""
    out = []
    for kind, leg, t in faults:
        name = kind + (":" + leg if leg else "")
        out.append((t, name, name + ("" if t is None else "@%g" % t)))
    return sorted(out, key=lambda f: (f[0] or 0.0, f[1]))


def transition_lines(result, injected):
    """The run's transitions with the faults among them, in time order: each
    --fault where it was injected, each fault the firmware reported where
    its telemetry first shows it."""
    items = [(t or 0.0, 0, "%9.3f s  fault %s injected (--fault %s%s)"
              % (t or 0.0, name, given, "" if t is not None else ", from power-up"))
             for t, name, given in injected]
    # After a device restart its clock begins again: those lines come after
    # the ones before it, and say which start their time counts from.
    items = [(0, t, k, text) for t, k, text in items]

    def since(n):
        return "" if not n else "; device time since restart %d" % n
    items += [(n, t, 1, "%9.3f s  %-4s -> %s%s" % (t, a, b, " (device time since restart %d)" % n if n else ""))
              for (t, a, b), n in zip(result.transitions, _padded(result.transition_restarts, result.transitions))]
    items += [(n, t, 2, "%9.3f s  fault %s reported by the firmware (in %s%s)" % (t, name, state, since(n)))
              for (t, name, state), n in zip(result.faults, _padded(result.fault_restarts, result.faults))]
    return [text for _, _, _, text in sorted(items, key=lambda i: (i[0], i[1], i[2]))]


def _padded(restarts, items):
    return list(restarts) + [0] * (len(items) - len(restarts))


def fault_summary(result, injected):
    """The summary's faults: what was injected, and what the firmware reported."""
    parts = []
    if injected:
        parts.append("injected " + ", ".join("%s %s" % (name, "from power-up" if t is None else "at %.3f s" % t)
                                             for t, name, _ in injected))
    if result.faults:
        parts.append("reported " + ", ".join(
            "%s at %.3f s (in %s%s)" % (name, t, state, "; device time since restart %d" % n if n else "")
            for (t, name, state), n in zip(result.faults, _padded(result.fault_restarts, result.faults))))
    return "; ".join(parts) if parts else "none"


def _write_mcap(args, result, model, spec_path):
    """--mcap: the CSV just written, with the firmware's transitions, as MCAP."""
    from w2r.host import mcaplog
    from w2r.host.errors import HostError
    with open(args.csv, encoding="utf-8", newline="") as f:
        lines = [line.rstrip("\n") for line in f if not line.startswith("#")]
    try:
        mcaplog.write_csv_log(args.mcap, lines[0].split(","), lines[1:], result.meta,
                              mcaplog.spec_texts(spec_path, model), result.transitions)
    except HostError as e:
        raise EmulationError(str(e)) from None


def _telemetry_bytes(layout) -> int:
    """A telemetry frame's length on the wire (header, payload, CRC)."""
    from w2r.host.framing import OVERHEAD, messages
    return OVERHEAD + messages(layout)["telemetry"].size


class SummaryColumns:
    """The columns of a physics run's log that w2r-host analyze reads,
    collected from the CSV lines as they stream: parsed as host.logfile.load
    parses the written file (numbers by float(), the rest as text), so the
    summary is the one `w2r-host analyze out.csv` gives, without reading the
    file back. Numbers are kept as float64 arrays, names once each."""

    # Every column analyze.analyze (and plot.fault_onsets) may look at.
    NEEDED = ("t_s", "mode", "state", "body_deg", "front_duty", "rear_duty", "unwrapped_deg", "turns",
              "fault", "world_x_m", "world_pitch_deg", "power_w")

    def __init__(self, header):
        from w2r.host.logfile import NUMERIC
        self.header = list(header)
        self.want = [(i, name, name in NUMERIC) for i, name in enumerate(header) if name in self.NEEDED]
        self.cols = {name: (array.array("d") if num else []) for _, name, num in self.want}
        self.last = None
        self.n = 0
        self.bad = False
        for col in ("recoveries", "ctr_recoveries"):
            if col in self.header:
                self.recoveries_at = self.header.index(col)
                break
        else:
            self.recoveries_at = None

    def add(self, lines):
        if self.bad or not lines:
            return
        try:
            cells = list(zip(*(line.split(",") for line in lines)))
            for i, name, num in self.want:
                if num:
                    self.cols[name].extend(map(float, cells[i]))
                else:
                    self.cols[name].extend(map(sys.intern, map(str.strip, cells[i])))
        except (ValueError, IndexError):
            # A cell that is not a number (a row without ground truth): the
            # summary reads the file back and words it as analyze does.
            self.bad = True
            return
        self.n += len(lines)
        self.last = lines[-1]

    def log(self, path, meta=None):
        """A host.logfile.Log of the collected columns (lines numbered as in the file)."""
        from w2r.host.logfile import Log
        from w2r.host.logmeta import LINES
        first = 2 + (LINES if meta else 0)
        return Log(path, self.header, self.cols, range(first, first + self.n), header_line=first - 1, meta=meta)

    def recoveries(self):
        if self.recoveries_at is None or self.last is None:
            return None
        return int(float(self.last.split(",")[self.recoveries_at]))


def twin_summary(csv_path, model, spec_path, state, log=None, meta=None):
    """The physics run's figures, from its log through w2r-host analyze's
    one implementation (distance from world_x_m, CoT from power_w and by
    eq. (4)-(5)), plus the twin's exactly integrated motor energy.

    log: the SummaryColumns the run collected (else the CSV is read back)."""
    from w2r.host import analyze
    if log is not None and not log.bad:
        r = analyze.analyze_run(log.log(csv_path, meta), model, spec_name=spec_path)
        recoveries = log.recoveries()
    else:
        from w2r.host import logfile
        r = analyze.analyze_run(logfile.load(csv_path), model, spec_name=spec_path)
        recoveries = _last_counter(csv_path, "recoveries")
    cot_p = r.get("cost_of_transport_from_power")
    cot_4 = r.get("cost_of_transport")
    per_rev = r.get("s_per_revolution")
    per_cycle = r.get("s_per_walk_cycle")
    return "\n".join([
        "twin: from %.3f s (the first row in walk or roll mode, after homing): distance %.3f m in %.2f s: "
        "%.3f m/s, %.2f body lengths/s"
        % (r["measured_from_s"], r.get("distance_m", 0.0), r["duration_s"], r.get("speed_m_s", 0.0),
           r.get("body_lengths_per_s", 0.0)),
        "twin: %.2f revolutions%s, %d walk cycles%s, %s"
        % (r["revolutions"], " (%.2f s each)" % per_rev if per_rev else "", r["walk_cycles"],
           " (%.2f s each)" % per_cycle if per_cycle else "", "no recoveries counter in this spec" if recoveries is None else "%d recoveries" % recoveries),
        "twin: CoT %s by eq. (5) (energy %.2f J by eq. (4), duty x stall current: the one to quote, the paper's "
        "measure and the tuner's); %s from the motors' power (%.2f J, the whole run %.2f J in the twin: a "
        "cross-check, not the paper's)"
        % ("%.2f" % cot_4 if cot_4 is not None else "-", r["energy_total_j"],
           "%.2f" % cot_p if cot_p is not None else "-", r.get("energy_from_power_j", 0.0), state["energy_j"]),
    ])


def _last_counter(csv_path, name):
    import csv
    with open(csv_path, encoding="utf-8", newline="") as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    if not rows:
        return None
    for col in (name, "ctr_" + name):
        if col in rows[-1]:
            return int(float(rows[-1][col]))
    return None


def check_params(result, settings):
    """Every setting read back as accepted, or EmulationError / UsageError."""
    got = {n: (st, v) for n, st, v in result.params}
    for _, name, value in settings:
        if name not in got:
            raise EmulationError("--set %s: the device never read the value back" % name)
        st, now = got[name]
        if st == "out_of_range":
            raise UsageError("--set %s=%g: the device refused it as out of range; it stays %g" % (name, value, now))
        if st != "ok":
            raise EmulationError("--set %s=%g: the device answered %s" % (name, value, st))


def _name(table, i):
    return table[i] if 0 <= i < len(table) else "?%d" % i


class AtomicCsv:
    """A text file written through a temporary beside it and renamed into
    place when the block ends without an exception; otherwise removed
    (the output-path rule, codegen/outpath.py)."""

    def __init__(self, path):
        from w2r.codegen.outpath import OutputError, Temporary
        self.path = path
        try:
            self.t = Temporary(path)
            self.f = open(self.t.tmp, "w", encoding="utf-8", newline="\n", buffering=1 << 20)
        except OutputError as e:
            raise EmulationError(str(e)) from None
        except OSError as e:
            self.t.discard()
            raise EmulationError("cannot write %s: %s" % (path, e.strerror)) from None

    def write(self, text):
        try:
            self.f.write(text)
        except OSError as e:
            raise EmulationError("cannot write %s: %s" % (self.path, e.strerror)) from None

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        from w2r.codegen.cli_common import no_interrupt
        from w2r.codegen.outpath import OutputError
        try:
            self.f.close()
            if kind is None:
                with no_interrupt():
                    self.t.commit()
                return False
        except OutputError as e:
            raise EmulationError(str(e)) from None
        except OSError as e:
            self.t.discard()
            raise EmulationError("cannot write %s: %s" % (self.path, e.strerror)) from None
        finally:
            if kind is not None:
                self.t.discard()
        return False

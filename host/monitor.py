"""`w2r-host monitor`: live view, plain lines, CSV log, raw capture, and
reconnection when the device goes away and comes back."""
from __future__ import annotations

import collections
import os
import select
import signal
import sys
import time

from . import rawlog
from .client import Client, status_text
from .errors import HostError
from .framing import FrameDecoder, format_frame, unpack
from .link import LinkLost
from .rows import CsvLog, columns
from .session import Session
from .view import render


class Rates:
    """frames/s and bytes/s over a sliding window of host time."""

    def __init__(self, window: float = 2.0):
        self.window = window
        self.samples = collections.deque()

    def add(self, t: float, frames: int, nbytes: int) -> None:
        self.samples.append((t, frames, nbytes))
        while self.samples and t - self.samples[0][0] > self.window:
            self.samples.popleft()

    def rates(self):
        if len(self.samples) < 2:
            return 0.0, 0.0
        (t0, f0, b0), (t1, f1, b1) = self.samples[0], self.samples[-1]
        dt = t1 - t0
        return ((f1 - f0) / dt, (b1 - b0) / dt) if dt > 0 else (0.0, 0.0)


def heartbeat_period(layout) -> float:
    """Seconds between heartbeats: a quarter of the device's link timeout
    (safety.link_timeout_s, from the layout of the spec it was built from,
    which the identify frame's hash ties to it), so three may go missing
    before the robot stops; one a second when the watchdog is off."""
    timeout = layout.get("link_timeout_s")
    return timeout / 4.0 if timeout else 1.0


# ---------------------------------------------------------------- live out
class UdpOut:
    """--udp-out HOST:PORT: each telemetry frame as one JSON object in one
    datagram, its device time in ``timestamp`` (s), the other fields named
    as the CSV's columns: what PlotJuggler's "UDP Server" source with the
    JSON protocol takes. The socket never blocks: a datagram the kernel
    has no room for is counted as dropped, and the view goes on."""

    def __init__(self, target, cols):
        import socket

        from .mcaplog import Json
        host, port = target
        try:
            info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
        except (socket.gaierror, UnicodeError) as exc:
            raise HostError(f"--udp-out {host}:{port}: cannot resolve {host!r} ({exc})") from None
        self.where = f"{host}:{port}"
        self.addr = info[4]
        self.sock = socket.socket(info[0], socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.json = Json(list(cols), list(cols))
        self.t_ix = list(cols).index("t_s")
        self.sent = 0
        self.dropped = 0

    def send(self, row) -> None:
        try:
            self.sock.sendto(self.json(row, f'"timestamp":{row[self.t_ix]},'), self.addr)
            self.sent += 1
        except OSError:   # a full buffer (BlockingIOError), no route: live data, not a log
            self.dropped += 1

    def summary(self) -> str:
        return f"{self.sent} frames sent to udp {self.where}" + (f" ({self.dropped} dropped)" if self.dropped else "")

    def close(self) -> None:
        self.sock.close()


# ---------------------------------------------------------------- the loop
class Event:
    """An entry of the event line that a device answer may complete
    ("set pid.front.kp 0.2" -> "set pid.front.kp 0.2: pid.front.kp = 0.2")."""

    def __init__(self, text: str, pid=None):
        self.text = text
        self.pid = pid
        self.result = None
        self.block = False

    def answer(self, result: str) -> None:
        if self.result is None or self.block:
            self.result = result if not self.block else "done"

    def __str__(self) -> str:
        return self.text if self.result is None else f"{self.text}: {self.result}"


class Monitor:
    def __init__(self, port, baud, layout, model, spec_path, csv_path=None, raw_path=None,
                 duration=None, plain=False, out=None, err=None, identify_timeout=4.0,
                 reconnect=True, leg_ranges=None, link=None, mcap_path=None, udp_out=None):
        self.port = port
        self.baud = baud
        self.layout = layout
        self.spec_path = spec_path
        self.csv_path = csv_path
        self.raw_path = raw_path
        self.mcap_path = mcap_path
        self.mcap = None
        self._mcap_fh = None
        self.udp = UdpOut(udp_out, columns(layout)) if udp_out else None
        self.duration = duration
        self.plain = plain
        self.out = out or sys.stdout
        self.err = err or sys.stderr
        self.identify_timeout = identify_timeout
        self.reconnect = reconnect
        self.leg_ranges = dict(leg_ranges or {})
        self._given_link = link     # already open (the host asked the device for its hash)
        if model is not None:
            for leg in model.legs:
                self.leg_ranges[leg.name] = tuple(float(x) for x in leg.range_deg)
        self.session = Session(layout, port=port, spec_path=spec_path,
                               on_row=self._row, on_frame=self._frame)
        self.rates = Rates()
        self.csv = None
        self.raw = None
        self._raw_pending = []   # raw records before the first verification
        self.rows_written = 0
        from .strip import Trace
        self.trace = Trace()          # the last seconds, for the view's strip chart
        self.events = collections.deque(maxlen=4)
        self.deferred = []      # reports held back while the live view is on screen
        self.notices = collections.deque(maxlen=5)
        self.link = None
        self.link_state = "opening"
        self.lost_at = None
        self.keys_enabled = False
        self.status = ""
        self.stop = False
        self.interrupted = False
        self.client = None
        self.live = None
        self.relay = None        # the RelayServer while this monitor owns the port
        self.via = None          # "through the monitor pid N" while it is a viewer
        self.command = None      # the command line's text while one is typed
        self.candidates = []
        self.param_block = {}    # param id -> text, for `get` of them all
        self.pending = {}        # ("ack", type, seq) | ("param", id) -> the Event it answers
        self.silence_s = min(0.8, max(0.5, 4.0 / float(layout.get("telemetry_hz") or 100)))
        self.last_rx = None      # when the last good frame arrived
        self._frames_seen = 0
        self._lost_said = -1
        self._rx_base = None     # rx_errors at this monitor's first telemetry
        self._rx_last = None
        self.not_homed = 0       # not_homed acks seen since then (homing, not errors)
        self.first_open = True
        self._silent = False

    # output ---------------------------------------------------------------
    def lost_text(self) -> str:
        lost_for = time.monotonic() - (self.lost_at or time.monotonic())
        return f"link lost, reconnecting ({lost_for:.0f} s)"

    def rejected(self, tel) -> int:
        """Commands the device refused since this monitor started, less the
        walk/roll requests it refused only because the legs were homing."""
        return max(0, tel["rx_errors"] - (self._rx_base or 0) - self.not_homed)

    def _count_rejections(self) -> None:
        n = self.session.telemetry["rx_errors"]
        if self._rx_base is None or (self._rx_last is not None and n < self._rx_last):
            self._rx_base, self.not_homed = n, 0     # the first frame, or the device restarted
        self._rx_last = n

    def _answered(self, ev) -> None:
        """--plain: the answer to a command another w2r-host sent through here."""
        if self.plain and ev.pid != os.getpid() and not ev.block:
            print(f"cmd {ev}", file=self.out, flush=True)

    def _event(self, text: str):
        ev = Event(text)
        self.events.append(ev)
        return ev

    def _say(self, line: str) -> None:
        if self.plain:
            print(line, file=self.out, flush=True)
        else:
            self.notices.append(line)
        if not self.plain and self.live is None:
            print(line, file=self.err, flush=True)

    def _files(self) -> None:
        """Create the output files once the device is verified (a refused
        device leaves none behind), writing what was held until then."""
        if not self.session.verified:
            return
        if (self.csv is None and self.csv_path) or (self.mcap is None and self.mcap_path):
            from . import logmeta
            meta = logmeta.for_run(self.layout, self.spec_path, logmeta.robot_of(self.spec_path),
                                   (self.session.identity or {}).get("fw_version"))
        if self.csv is None and self.csv_path:
            self.csv = CsvLog(self.csv_path, columns(self.layout), meta)
        if self.mcap is None and self.mcap_path:
            from . import mcaplog
            try:
                self._mcap_fh = open(self.mcap_path, "wb")
            except OSError as exc:
                raise HostError(f"cannot write MCAP {self.mcap_path}: {exc.strerror}") from None
            self.mcap = mcaplog.McapLog(self._mcap_fh, columns(self.layout), meta,
                                        mcaplog.spec_texts(self.spec_path))
        if self.raw is None and self.raw_path:
            from .logmeta import robot_of
            self.raw = rawlog.RawWriter(self.raw_path, {
                "layout": self.layout, "port": self.port, "baud": self.baud,
                "spec": self.spec_path, "robot": robot_of(self.spec_path), "created": time.time()})
            for r in self._raw_pending:
                self.raw.record(*r)
            self._raw_pending = []

    def _row(self, row, frame) -> None:
        self._count_rejections()
        self._files()
        if self.csv is not None:
            self.csv.write(row)
        if self.mcap is not None:
            self.mcap.row(row)
        if self.udp is not None:
            self.udp.send(row)
        self.trace.add(self.session.telemetry)
        self.rows_written += 1

    def _frame(self, frame) -> None:
        # identify too: it says what the board runs with (reset cause, brown-out
        # detection, the IMU's pacing), and comes again when the pacing changes.
        if frame.name in ("telemetry", "event", "identify", "wifi") and self.plain:
            print(format_frame(frame, self.layout), file=self.out, flush=True)
        if frame.name == "event":
            v = unpack(frame, self.layout)
            st = self.layout["states"]
            nm = lambda i: st[i] if 0 <= i < len(st) else f"?{i}"  # noqa: E731
            self.events.append(f"{v['t_ms'] / 1000:.2f}s {nm(v['from_state'])}→{nm(v['to_state'])}")
            self._files()
            if self.mcap is not None:
                self.mcap.transition(v["t_ms"] / 1000, nm(v["from_state"]), nm(v["to_state"]))
        elif frame.name == "ack":
            v = unpack(frame, self.layout)
            name = status_text(self.layout, v["status"])[0]
            if name == "not_homed":
                if self.not_homed == 0:
                    self._say("not homed yet: walk and roll wait until the legs are homed")
                self.not_homed += 1
            ev = self.pending.pop(("ack", v["cmd_type"], v["cmd_seq"]), None)
            if ev is not None:
                ev.answer("ok" if v["status"] == 0 else ("not homed yet" if name == "not_homed" else name))
                self._answered(ev)
                if ev is self._mine:
                    self.status = str(ev)
        elif frame.name == "param":
            v = unpack(frame, self.layout)
            p = next((q for q in self.layout["params"] if q["id"] == v["param"]), None)
            ev = self.pending.pop(("param", v["param"]), None)
            if p is not None and ev is not None:
                from .cmdline import fmt_value
                text = fmt_value(p, v["value"])
                if v["status"] != 0:
                    text = f"{status_text(self.layout, v['status'])[0]}, {text}"
                if ev.block:
                    self.param_block[p["id"]] = text
                ev.answer(text)
                self._answered(ev)
                if ev is self._mine:
                    self.status = str(ev)

    def _raw(self, kind, data: bytes) -> None:
        if not self.raw_path:
            return
        rec = (kind, time.time(), data)
        if self.raw is None:
            self._raw_pending.append(rec)
        else:
            self.raw.record(*rec)

    # link -----------------------------------------------------------------
    def _open(self, first: bool) -> bool:
        """Open the port: through the monitor that owns it (this one is then
        a viewer), else the port itself (this one then serves the others)."""
        from .relay import RelayLink, direct, open_link
        try:
            if first and self._given_link is not None:
                self.link, self._given_link = self._given_link, None
            elif self.relay is not None:
                # the owner reconnects to the port; its socket stays for the others
                self.link = direct(self.port, self.baud)
            else:
                self.link = open_link(self.port, self.baud, {"verb": "monitor"})
        except HostError:
            if first:
                raise
            return False
        if isinstance(self.link, RelayLink):
            self.via = f"through the monitor (pid {self.link.owner.get('pid')}) that has {self.port} open"
        else:
            self.via = None
            if self.relay is not None and self.relay.path != self._socket_path():
                # PORT names another device node now (the HIL's new pty, a
                # new ttyACM): the others look for the socket of that one
                self.relay.close()
                self.relay = None
            if self.relay is None:
                self._serve()
        self.session.link_up()
        self.client = Client(self.link, self.session, raw=self._rx)
        self._raw(rawlog.UP, self.port.encode())
        self.link_state = "opening" if first else self.link_state
        self.linked_at = time.monotonic()
        self.next_ident = 0.0
        self.last_rx = None
        self._silent = False
        return True

    def _socket_path(self):
        from .relay import socket_path
        try:
            return socket_path(self.port)
        except HostError:
            return None

    def _serve(self) -> None:
        from .relay import RelayServer
        try:
            self.relay = RelayServer(self.port, on_hello=self._hello, on_frame_from=self._relayed,
                                     on_leave=self._left)
        except HostError as exc:
            # Without its socket the monitor still works; only the others
            # cannot reach the device meanwhile.
            self._say(f"note: {exc}; other w2r-host commands cannot reach the device while this runs")
            return
        self.relay.link_state = lambda: (self.link_state if self.link_state != "opening" else "up",
                                         time.monotonic() - (self.lost_at or time.monotonic()))

    def _rx(self, data: bytes) -> None:
        self._raw(rawlog.RX, data)
        if self.relay is not None:
            self.relay.broadcast(data)

    def _hello(self, who: dict) -> None:
        verb = who.get("verb", "?")
        text = "viewer joined" if verb == "monitor" else f"{verb} {who.get('args', '')}".strip()
        self.events.append(Event(text, pid=who.get("pid")))
        if self.plain:
            print(f"cmd {text} (w2r-host pid {who.get('pid')})", file=self.out, flush=True)

    def _left(self, who: dict) -> None:
        if who.get("verb") == "monitor":
            self._event("viewer left")

    def _relayed(self, who: dict, data: bytes) -> None:
        """A frame another w2r-host sent through this monitor: its answer
        completes that command's event."""
        if who.get("verb") == "monitor":
            return
        dec = FrameDecoder(self.layout, directions=("host",))
        for f in dec.feed(data):
            if f.name in ("heartbeat", "identify_req"):
                continue
            ev = next((e for e in reversed(self.events) if isinstance(e, Event) and e.pid == who.get("pid")
                       and e.result is None), None)
            if ev is None:
                continue
            self._track(f.name, f.type, f.seq, f.payload, ev)

    def _track(self, name, typ, seq, payload, ev) -> None:
        if name in ("get_param", "set_param"):
            self.pending[("param", payload[0])] = ev
        else:
            self.pending[("ack", typ, seq)] = ev
        if len(self.pending) > 256:     # answers that never came must not pile up
            self.pending.pop(next(iter(self.pending)))

    def _lost(self, why: str) -> None:
        """The link is gone (why: in our words); the port is closed and
        reopened until the device is back."""
        self._raw(rawlog.DOWN, why.encode())
        self.link.close()
        self.link = None
        self._down(why)

    def _down(self, why: str) -> None:
        if self.link_state == "lost":
            return
        self.link_state = "lost"
        self.lost_at = time.monotonic()
        self._lost_said = -1
        report = f"link lost on {self.port}: {why}\n{self.session.dump()}"
        if self.live is None:
            print(report, file=self.err, flush=True)
        else:
            # Printing would scroll over the live view: it goes to stderr when
            # the view closes; the view's title says "link lost, reconnecting".
            self.deferred.append(report)
        self._say(f"link lost: {why}")

    def _up(self) -> None:
        if self.link_state == "lost":
            for n in [n for n in self.notices if n.startswith("link lost")]:
                self.notices.remove(n)
            self._say(f"link up: reconnected to {self.port}")
        self.link_state = "up"
        self.lost_at = None

    def _silence(self, now: float) -> None:
        """No frame for silence_s while the port stays open: the device
        stopped sending (browned out, reset, emulator paused). Frames coming
        back are a reconnection: verify who sends them again."""
        st = self.session.decoder.stats
        if st.frames != self._frames_seen:
            self._frames_seen = st.frames
            self.last_rx = now
            if self.link_state == "lost" and self._silent:
                self._silent = False
                self.session.link_up()
                self.next_ident = 0.0
                self.linked_at = now
            return
        if self.link_state == "up" and self.last_rx is not None and now - self.last_rx > self.silence_s:
            self._silent = True
            self._down(f"no frame from {self.port} for {self.silence_s:g} s (the device stopped sending)")

    def _tick_lost(self, now: float) -> None:
        """--plain: the lost state, once a second, as the view shows it."""
        if self.plain and self.link_state == "lost":
            n = int(now - self.lost_at)
            if n != self._lost_said:
                self._lost_said = n
                print(self.lost_text(), file=self.out, flush=True)

    def _write(self, data: bytes) -> None:
        if self.link is not None:
            try:
                self.link.write(data)
            except LinkLost as exc:
                self._lost(str(exc))

    def _send_frames(self, label, frames, answers):
        """Send a command of the command line or a key; its answer lands in
        the status line (and, for get of all, the parameter block)."""
        ev = Event(label, pid=os.getpid())
        ev.block = isinstance(answers, list) and len(answers) > 1
        if ev.block:
            self.param_block = {}
        if self.link is None or self.link_state == "lost":
            self.status = f"{label}: not sent, the link is lost"
            return
        self._mine = ev
        self.status = f"{label} ..."
        for msg, *args in frames:
            try:
                typ, seq = self.client.send(msg, *args)
            except LinkLost as exc:
                self._lost(str(exc))
                return
            except ValueError:
                return
            self._track(msg, typ, seq, bytes([args[0]]) if msg in ("get_param", "set_param") else b"", ev)
        self.events.append(ev)

    def _send_key(self, key: str) -> None:
        from .cmdline import complete, parse
        if self.command is not None:
            names = [p["name"] for p in self.layout["params"]]
            if key in ("\r", "\n"):
                line, self.command, self.candidates = self.command, None, []
                try:
                    cmd = parse(line, self.layout)
                except HostError as exc:
                    self.status = str(exc)
                    return
                if cmd is None:
                    return
                if cmd[0] == "quit":
                    self.stop = True
                    return
                self._send_frames(*cmd)
            elif key == "\t":
                self.command, self.candidates = complete(self.command, names)
            elif key in ("\x7f", "\b"):
                self.command = self.command[:-1]
            elif key == "\x1b":
                self.command, self.candidates = None, []
            elif key.isprintable():
                self.command += key
                self.candidates = []
            return
        if key == ":":
            self.command, self.candidates = "", []
            return
        key = key.lower()
        cmds = {"w": "walk", "r": "roll", "s": "stop", "c": "clear-fault"}
        if key == "q":
            self.stop = True
            return
        if key in cmds:
            from .cmdline import parse
            self._send_frames(*parse(cmds[key], self.layout))

    def snapshot(self, path: str) -> None:
        """The current view as SVG (or plain text), like a screenshot."""
        import shutil

        from rich.console import Console
        # as wide as the terminal the view was on (COLUMNS), 80 at least
        size = shutil.get_terminal_size((112, 24))
        width = max(80, size.columns)
        con = Console(record=True, width=width, file=open(os.devnull, "w"), force_terminal=True)
        con.print(render(self, width, size.lines))
        from w2r.codegen.outpath import OutputError, write_with
        try:
            if path.lower().endswith(".svg"):
                write_with(path, lambda tmp: con.save_svg(tmp, title=f"w2r-host monitor {self.port}"))
            else:
                write_with(path, con.save_text)
        except OutputError as exc:
            raise HostError(f"cannot write snapshot {path}: {exc.strerror}") from None

    def run(self) -> int:
        self.live = None
        self._mine = None
        self._open(first=True)
        start = time.monotonic()
        last_hb = 0.0
        hb_every = heartbeat_period(self.layout)
        last_view = 0.0
        last_check = 0.0
        next_try = 0.0
        old_term = None
        live = None
        if not self.plain:
            from rich.console import Console
            from rich.live import Live
            console = Console(file=self.out)
            self.console = console
            live = Live(render(self, console.size.width, console.size.height), console=console, refresh_per_second=8,
                        transient=False, auto_refresh=False)
            live.start()
            self.live = live
            if sys.stdin.isatty() and self.out.isatty():
                import termios
                import tty
                old_term = termios.tcgetattr(sys.stdin.fileno())
                tty.setcbreak(sys.stdin.fileno())
                self.keys_enabled = True
        prev = {}

        def on_signal(signum, frame_):
            # Ctrl-C is how a monitor session usually ends: the log keeps every
            # complete row (flushed per row), the summary line says it.
            self.stop = True
            if signum == signal.SIGINT:
                self.interrupted = True
        for sig in (signal.SIGINT, signal.SIGTERM):
            prev[sig] = signal.signal(sig, on_signal)
        try:
            while not self.stop:
                now = time.monotonic()
                if self.duration is not None and now - start >= self.duration:
                    break
                if self.link is None and now >= next_try:
                    next_try = now + 0.2
                    if self.reconnect:
                        self._open(first=False)
                    else:
                        break
                if self.link is not None:
                    try:
                        self.client.pump()
                        self._files()
                        if self.session.verified and self.link_state == "opening":
                            self.link_state = "up"
                        if not self.session.verified and now >= self.next_ident:
                            if now - self.linked_at > self.identify_timeout and self.first_open:
                                raise HostError(
                                    f"no identify answer from {self.port} within {self.identify_timeout:g} s at "
                                    f"{self.baud} baud: is walk2roll firmware running there "
                                    f"(and the baud rate right)?", code=1)
                            self.client.send("identify_req")
                            self.next_ident = now + 0.5
                        if self.session.verified:
                            self.first_open = False
                            if self.link_state == "lost" and self.last_rx is not None \
                                    and self.last_rx > self.lost_at:
                                self._up()
                        if self.session.verified and self.link_state == "up" and now - last_hb >= hb_every:
                            # With safety.link_timeout_s the robot stops when the
                            # host goes quiet: say we are here. (Not while silent:
                            # a device that does not read would fill the port.)
                            self.client.send("heartbeat")
                            last_hb = now
                        if now - last_check >= 0.25:
                            last_check = now
                            if self.link.replaced():
                                raise LinkLost(f"{self.port} vanished or now points at another device")
                    except LinkLost as exc:
                        self._lost(str(exc))
                else:
                    time.sleep(0.02)
                if self.relay is not None:
                    self.relay.poll(self._write)
                self._silence(now)
                self._tick_lost(now)
                st = self.session.decoder.stats
                self.rates.add(now, st.frames, st.bytes)
                if live is not None and now - last_view >= 0.125:
                    last_view = now
                    live.update(render(self, console.size.width, console.size.height), refresh=True)
                while self.keys_enabled and select.select([sys.stdin], [], [], 0)[0]:
                    ch = os.read(sys.stdin.fileno(), 1)
                    if not ch:
                        self.keys_enabled = False
                        break
                    self._send_key(ch.decode(errors="replace"))
        finally:
            for sig, h in prev.items():
                signal.signal(sig, h)
            if old_term is not None:
                import termios
                termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, old_term)
            if live is not None:
                if not self.session.verified and self.session.identity is not None:
                    live.transient = True   # refused device: leave no view behind
                else:
                    live.update(render(self, console.size.width, console.size.height), refresh=True)
                live.stop()
                self.live = None
                for report in self.deferred:
                    print(report, file=self.err, flush=True)
            if self.relay is not None:
                self.relay.close()
            if self.link is not None:
                self.link.close()
            self._files()
            if self.csv is not None:
                self.csv.close()
            if self.mcap is not None:
                self.mcap.close()
                self._mcap_fh.close()
            if self.udp is not None:
                self.udp.close()
            if self.raw is not None:
                self.raw.close()
        st = self.session.decoder.stats
        where = " to " + " and ".join(p for p, f in ((self.csv_path, self.csv), (self.mcap_path, self.mcap))
                                      if p and f is not None)
        where = "" if where == " to " else where
        if self.udp is not None:
            where += f"; {self.udp.summary()}"
        how = "interrupted; " if self.interrupted else ""
        print(f"monitor: {how}{self.rows_written} telemetry rows{where}; {st.frames} frames, {st.crc_errors} CRC errors, "
              f"{st.lost} lost, {self.session.dropped_on_device()} dropped on device, "
              f"{max(0, self.session.links - 1)} reconnects", file=self.err, flush=True)
        if hasattr(self.link, "stats_line"):  # over WiFi (host/wifi.py)
            print(f"wifi link: {self.link.stats_line(st.frames, st.lost)}", file=self.err, flush=True)
        return 130 if self.interrupted else 0


def decode_raw(raw_path: str, csv_path: str, out=None, mcap_path=None) -> int:
    """Rebuild the CSV and/or MCAP from a raw capture with the monitor's own
    logic. Memory stays flat however long the capture: rows and events
    stream into an unnamed spool file beside the output, since the log's
    record (which names the firmware the capture's identify frame gave)
    opens both files; each output is then copied from the spool."""
    import tempfile

    from w2r.codegen.cli_common import Outputs
    from w2r.codegen.outpath import OutputError, check

    from . import logmeta, mcaplog
    cap = rawlog.read(raw_path)
    layout = cap.meta["layout"]
    cols = columns(layout)
    states = layout["states"]
    nm = lambda i: states[i] if 0 <= i < len(states) else f"?{i}"  # noqa: E731
    first = csv_path or mcap_path
    try:
        # unlinked from the start: a kill leaves nothing behind
        spool = tempfile.TemporaryFile("w+", encoding="utf-8", newline="",
                                       dir=os.path.dirname(check(first)) or ".")
    except OSError as exc:
        raise HostError(f"cannot write {first}: {exc.strerror}") from None
    n_rows = [0]

    def row(r, _frame):
        spool.write("R," + ",".join(r) + "\n")
        n_rows[0] += 1

    def frame(f):
        if f.name == "event" and mcap_path:
            v = unpack(f, layout)
            # state names are identifiers or ?N: no tab or line end in them
            spool.write(f"E\t{v['t_ms'] / 1000!r}\t{nm(v['from_state'])}\t{nm(v['to_state'])}\n")
    spec_path = cap.meta.get("spec", "gait.yaml")
    with spool:
        try:
            sess = Session(layout, port=cap.meta.get("port", ""), spec_path=spec_path, on_row=row, on_frame=frame)
            for kind, _t, data in cap.records:
                if kind == rawlog.UP:
                    sess.link_up()
                elif kind == rawlog.RX:
                    sess.feed(data)
        except OSError as exc:
            raise HostError(f"cannot write {first}: {exc.strerror} (the spool beside it)") from None
        robot = cap.meta["robot"] if "robot" in cap.meta else logmeta.robot_of(spec_path)
        meta = logmeta.for_run(layout, spec_path, robot, (sess.identity or {}).get("fw_version"))

        def write_csv(tmp):
            spool.seek(0)
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                fh.write("".join(line + "\n" for line in logmeta.csv_lines(meta)) + ",".join(cols) + "\n")
                for line in spool:
                    if line[0] == "R":
                        fh.write(line[2:])

        def write_mcap(tmp):
            spool.seek(0)
            with open(tmp, "wb") as fh:
                log = mcaplog.McapLog(fh, cols, meta, mcaplog.spec_texts(spec_path))
                for line in spool:
                    if line[0] == "R":
                        log.row(line[2:-1].split(","))
                    else:
                        _, t, a, b = line[:-1].split("\t")
                        log.transition(float(t), a, b)
                log.close()
        # Written whole or not at all (a failure or Ctrl-C leaves no half file).
        try:
            with Outputs() as outs:
                if csv_path:
                    outs.draw(csv_path, write_csv)
                if mcap_path:
                    outs.draw(mcap_path, write_mcap)
                outs.commit()
        except OutputError as exc:
            raise HostError(f"cannot write {exc.path}: {exc.strerror}") from None
    rows = range(n_rows[0])
    st = sess.decoder.stats
    where = " and ".join(p for p in (csv_path, mcap_path) if p)
    msg = (f"decode: {len(rows)} telemetry rows to {where}; {st.frames} frames, {st.crc_errors} CRC errors, "
           f"{st.lost} lost")
    if cap.truncated:
        msg += f"; the capture's last record was cut off ({cap.truncated} bytes, the monitor was stopped mid-write)"
    if cap.skipped:
        # data lost inside the file, not at its end: the CSV holds every
        # record that held up, and the exit status says it is incomplete
        lost = sum(n for _, n in cap.skipped)
        places = ", ".join(f"byte {o}" for o, _ in cap.skipped[:3]) + (", ..." if len(cap.skipped) > 3 else "")
        msg += (f"; the capture is damaged: {lost} bytes skipped in {len(cap.skipped)} "
                f"place{'s' if len(cap.skipped) != 1 else ''} ({places}), the records there are lost")
    lost = sess.unverified + len(sess._held)
    if lost:
        # an UP record (a reconnect) with no identify after it: the frames
        # that follow cannot be checked against the layout, so they are not
        # rows, and the log is incomplete
        msg += (f"; {lost} frame{'s' if lost != 1 else ''} came on a link no identify frame verified "
                f"(after an UP record with no identify following it) and {'are' if lost != 1 else 'is'} "
                f"not in the CSV")
    print(msg, file=out or sys.stderr)
    return 1 if cap.skipped or lost else 0


__all__ = ["Monitor", "render", "decode_raw"]

"""`w2r-hil serve`: the emulated device on a pseudo-terminal (and, with
--wifi, the NINA-W102 model's UDP socket), paced to the wall clock until
SIGINT or SIGTERM; the host's bytes go to the firmware's USART as they
come, the firmware's out as it writes them. The device is session's
Emulator, as `run` has it."""
from __future__ import annotations

import errno
import os
import select
import signal
import sys
import termios
import time
import tty

from .errors import UsageError
from .session import BRIDGE_BYTES, SERVE_CHUNK_US, make_emulator


class _Stop(Exception):
    """SIGTERM or SIGINT ended `serve` (args[0]: the signal)."""


def open_pty():
    """(master fd, slave fd, slave path) with the slave in raw mode, so bytes
    pass unchanged even to a program that never configures the tty."""
    master, slave = os.openpty()
    tty.setraw(slave, termios.TCSANOW)
    os.set_blocking(master, False)
    return master, slave, os.ttyname(slave)


# How often (wall time) serve looks at the --hand file and writes the --eeprom image.
STAND_POLL_S = 0.1
# The hands' recording runs this far ahead; it is rebuilt at every move.
HANDS_HORIZON_S = 24 * 3600.0


class _EepromFile:
    """--eeprom PATH: the device's EEPROM image, loaded at start and written
    back (atomically) whenever the firmware has written bytes since."""

    # The USERROW (the WiFi network stored over USB) follows the EEPROM's
    # 256 bytes in the image once it holds anything: 320 bytes then.
    def __init__(self, path, dev):
        self.path, self.dev = path, dev
        if os.path.exists(path):
            with open(path, "rb") as f:
                data = f.read()
            dev.load_eeprom(data[:dev.EEPROM_BYTES])
            if len(data) > dev.EEPROM_BYTES:
                dev.load_userrow(data[dev.EEPROM_BYTES:])
        self.written = dev.eeprom_writes()

    def sync(self):
        now = self.dev.eeprom_writes()
        if now != self.written:
            self.written = now
            tmp = self.path + ".tmp"
            row = self.dev.userrow()
            with open(tmp, "wb") as f:
                f.write(self.dev.eeprom() + (row if row != b"\xff" * len(row) else b""))
            os.replace(tmp, self.path)


def serve(args, recording, model, spec_path, out=None):
    out = out or sys.stdout
    hands = None
    if getattr(args, "hand", None):
        from .stand import Hands
        hands = Hands(args.hand, model.imu, args.wiring)
        pose = hands.read()
        if pose:
            hands.move(pose, 0.0)
        recording = hands.recording(HANDS_HORIZON_S)
    emu = make_emulator(args, recording, model, spec_path)
    if hands is not None:
        emu.end_s = None
    eeprom = _EepromFile(args.eeprom, emu.dev) if getattr(args, "eeprom", None) else None
    master, slave, path = open_pty()
    link = args.link
    if link:
        try:
            if os.path.islink(link):
                # a stale link of an earlier serve (to a pty) is ours to
                # replace; any other link is the user's (the output rule)
                if not os.readlink(link).startswith("/dev/pts/"):
                    os.close(master)
                    os.close(slave)
                    raise UsageError("--link %s is a link to %s, not to a pseudo-terminal of an earlier serve: "
                                     "it is left as it is" % (link, os.readlink(link)))
                os.unlink(link)
            os.symlink(path, link)
        except OSError as e:
            os.close(master)
            os.close(slave)
            raise UsageError("cannot create the link %s: %s" % (link, e.strerror)) from None

    def stop(signum, frame):
        raise _Stop(signum)

    old = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    dropped = 0
    host_in = HostInput(emu)
    interrupted = False
    try:
        # Inside the try: a Ctrl-C the moment the port is announced (a user
        # who started the wrong recording) is an ordinary stop.
        print("serial device: %s" % path, file=out, flush=True)
        if link:
            print("linked as: %s" % link, file=out, flush=True)
        emu.setup()
        if getattr(args, "wifi", None):
            # The socket opens when the firmware asks the module for it (~2 s in).
            dropped += _write_some(master, emu.advance(3_000_000))
            t_start = 3_000_000
            port = emu.dev.wifi_state()["bound_port"]
            print("wifi: udp://%s:%d" % (args.wifi[0], port) if port else
                  "wifi: the firmware opened no UDP socket within 3 s", file=out, flush=True)
        else:
            t_start = 0
        start = time.monotonic() - t_start / 1e6 / args.speed
        t_us = t_start
        end_us = None if emu.end_s is None else int(emu.end_s * 1e6)
        next_poll = start
        while end_us is None or t_us < end_us:
            if (hands or eeprom) and time.monotonic() >= next_poll:
                next_poll = time.monotonic() + STAND_POLL_S
                if eeprom:
                    eeprom.sync()
                try:
                    pose = hands.read() if hands else None
                except UsageError as e:   # a typo in the file: say so, hold the pose
                    print("%s (holding %s)" % (e, hands.pose), file=sys.stderr, flush=True)
                    pose = None
                if pose:
                    hands.move(pose, t_us / 1e6)
                    emu.dev.set_recording(hands.recording(t_us / 1e6 + HANDS_HORIZON_S))
            t_us += SERVE_CHUNK_US
            if end_us is not None:
                t_us = min(t_us, end_us)
            data = emu.advance(t_us)
            if data:
                dropped += _write_some(master, data)
            # Host -> device: whatever the programs wrote to the pty.
            wake = start + t_us / 1e6 / args.speed
            while True:
                timeout = wake - time.monotonic()
                host_in.to_bridge()
                if not host_in.wants():
                    # only frames wait, more than the inbox holds: stop reading the
                    # pty, so a writer of frames faster than the baud rate blocks
                    # in the kernel (USB CDC flow control) instead of growing this
                    # process
                    if timeout > 0:
                        time.sleep(min(timeout, 0.002))
                    if time.monotonic() >= wake:
                        break
                    continue
                r, _, _ = select.select([master], [], [], max(0.0, timeout))
                if r:
                    try:
                        chunk = os.read(master, HostInput.READ)
                    except OSError as e:
                        if e.errno in (errno.EAGAIN, errno.EIO):  # EIO: no program has it open
                            chunk = b""
                        else:
                            raise
                    if chunk:
                        host_in.take(chunk)
                    elif timeout > 0:
                        time.sleep(min(timeout, 0.002))
                if time.monotonic() >= wake:
                    break
        print("end of recording at %.3f s" % (t_us / 1e6), file=out, flush=True)
    except _Stop as e:
        if e.args[0] == signal.SIGINT:
            interrupted = True      # Ctrl-C: the CLI says so and exits 130
        else:
            print("stopped", file=out, flush=True)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if host_in.dropped:
            print("host input: %d bytes dropped (not frames, while the USB bridge's buffer was full)"
                  % host_in.dropped, file=out, flush=True)
        if eeprom:
            eeprom.sync()
        if link and os.path.islink(link):
            os.unlink(link)
        os.close(master)
        os.close(slave)
    if interrupted:
        raise KeyboardInterrupt
    return 0


class HostInput:
    """The bytes programs write to the pty, on their way into the USB
    bridge (BRIDGE_BYTES, which the device drains at its baud rate).

    The pty is read whenever it has bytes: a writer that waited in the
    kernel for room held the tty's write lock all the while, and a flooder
    in blocking mode so starved `w2r-host get` (its non-blocking writes
    found the lock taken: "stopped taking bytes"). What the bridge cannot
    take yet waits here; past INBOX bytes only the intact frames of it are
    kept, in order, with a possible frame's start at the end (a command
    inside a flood of garbage still reaches the device), and the rest is
    dropped and counted. An inbox of frames alone stops the reading: flow
    control, as before, for a writer of frames faster than the baud rate."""

    INBOX = 4096
    READ = 65536

    def __init__(self, emu):
        from w2r.host.framing import FrameDecoder
        self.emu = emu
        self.inbox = b""
        self.dropped = 0
        self._decoder = lambda: FrameDecoder(emu.layout, directions=("host",))

    def wants(self):
        return len(self.inbox) < self.INBOX

    def to_bridge(self):
        if self.inbox:
            room = BRIDGE_BYTES - self.emu.dev.rx_backlog()
            if room > 0:
                self.emu.send(self.inbox[:room])
                self.inbox = self.inbox[room:]

    def take(self, chunk):
        self.inbox += chunk
        self.to_bridge()
        if len(self.inbox) > self.INBOX:
            from w2r.host.framing import encode_frame
            dec = self._decoder()
            frames = dec.feed(self.inbox)
            tail = self.inbox[len(self.inbox) - dec.pending():] if dec.pending() else b""
            kept = b"".join(encode_frame(f.type, f.seq, f.payload) for f in frames) + tail
            self.dropped += len(self.inbox) - len(kept)
            self.inbox = kept


def _write_some(fd, data):
    """Write what the pty takes; a full pty buffer (nobody reading) drops the
    rest, as the USB bridge of a robot nobody listens to would. Returns the
    number of bytes dropped."""
    try:
        n = os.write(fd, data)
    except OSError as e:
        if e.errno in (errno.EAGAIN, errno.EIO):
            return len(data)
        raise
    return len(data) - n

"""The serial link: opening a port with a clear sentence for every way it
fails, and reading/writing with "the device is gone" as one exception."""
from __future__ import annotations

import errno
import os

from .errors import HostError


class LinkLost(Exception):
    """The open port stopped working (device unplugged, reset, HIL killed)."""


def _why(port: str, exc: Exception) -> HostError:
    err = getattr(exc, "errno", None)
    text = str(exc)
    if err == errno.ENOENT or (err is None and "No such file" in text):
        return HostError(f"serial port {port} does not exist: is the robot plugged in "
                         f"(try `ls /dev/ttyACM* /dev/ttyUSB*`)?")
    if err in (errno.EACCES, errno.EPERM) or "Permission denied" in text:
        return HostError(f"permission denied opening serial port {port}: add yourself to the "
                         f"dialout group (`sudo usermod -aG dialout $USER`, then log in again)")
    if err == errno.EBUSY or "exclusively lock" in text or "Resource temporarily unavailable" in text \
            or "busy" in text.lower():
        return HostError(f"serial port {port} is busy: another program (a serial monitor, "
                         f"another w2r-host) has it open; close that first")
    if err == errno.ENOTTY or "Inappropriate ioctl" in text or "Not a typewriter" in text:
        return HostError(f"{port} is not a serial port")
    if err == errno.EISDIR or "Is a directory" in text:
        return HostError(f"{port} is a directory, not a serial port")
    return HostError(f"cannot open serial port {port}: {text}")


class Link:
    """An exclusively opened serial port."""

    def __init__(self, port: str, baud: int, timeout: float = 0.02):
        import serial  # pyserial; imported here so `--help` works without it

        self.port = port
        self.baud = baud
        self._serial_mod = serial
        if os.path.isdir(port):
            raise _why(port, OSError(errno.EISDIR, "Is a directory"))
        try:
            # exclusive=True: a second monitor on the same port would steal
            # bytes from this one; refuse it instead.
            self.ser = serial.Serial(port, baud, timeout=timeout, write_timeout=1.0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise _why(port, exc) from None
        self.device = os.path.realpath(port)

    def read(self) -> bytes:
        """Whatever has arrived, waiting at most the timeout for the first byte."""
        try:
            data = self.ser.read(1)
            if data:
                n = self.ser.in_waiting
                if n:
                    data += self.ser.read(n)
            return data
        except (self._serial_mod.SerialException, OSError, TypeError) as exc:
            # TypeError: pyserial's read on an fd closed during shutdown
            raise LinkLost(self._gone(exc)) from None

    def _gone(self, exc) -> str:
        """The link's end in our words: pyserial's ("device reports
        readiness to read but returned no data ...") means nothing to an
        owner, and would stay on the screen."""
        if isinstance(exc, self._serial_mod.SerialTimeoutException):
            return f"{self.port} stopped taking bytes (the device is not reading)"
        if not os.path.exists(self.port):
            return f"{self.port} vanished (unplugged, or the emulator stopped)"
        return f"{self.port} closed (the device was unplugged or reset, or the emulator stopped)"

    # A write that gets no byte in for STALL_S is "the device is not
    # reading" only if the port's output queue did not drain meanwhile: a
    # second writer flooding the same port keeps it full while the device
    # reads at its baud rate (2 of 4 `get`s during a flood at 1x failed
    # with a write timeout). Past BUSY_S of such a queue it is said as that.
    # The queue is looked at every POLL_S, not only at the window's ends: a
    # flooder writing in blocking mode refills it the moment the device
    # reads, so two looks a second apart could find it equally full.
    STALL_S = 1.0
    BUSY_S = 30.0
    POLL_S = 0.02

    def write(self, data: bytes) -> None:
        import select
        import time
        fd = getattr(self.ser, "fd", None)
        if not isinstance(fd, int):
            try:
                self.ser.write(data)
            except (self._serial_mod.SerialException, OSError) as exc:
                raise LinkLost(self._gone(exc)) from None
            return
        view = memoryview(bytes(data))
        began = stalled = time.monotonic()
        queued = low = self._queued()
        while view:
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                n = 0
            except OSError as exc:
                raise LinkLost(self._gone(exc)) from None
            if n:
                view = view[n:]
                stalled = time.monotonic()
                continue
            now = time.monotonic()
            if now - stalled >= self.STALL_S:
                if low is None or queued is None or low >= queued:
                    raise LinkLost(self._gone(self._serial_mod.SerialTimeoutException("Write timeout")))
                if now - began >= self.BUSY_S:
                    raise LinkLost(f"{self.port} stayed full for {self.BUSY_S:g} s: another program is "
                                   f"writing to the device as fast as it reads")
                stalled = now                 # the device drains it: someone else fills it
                queued = low = self._queued()
            try:
                select.select([], [fd], [], min(self.POLL_S, max(0.0, stalled + self.STALL_S - time.monotonic())))
            except OSError as exc:
                raise LinkLost(self._gone(exc)) from None
            q = self._queued()
            if q is not None and low is not None:
                low = min(low, q)

    def _queued(self):
        """Bytes waiting in the port's output queue (TIOCOUTQ), or None."""
        try:
            return self.ser.out_waiting
        except Exception:  # not every port answers the ioctl
            return None

    def replaced(self) -> bool:
        """True when PORT now names another device (the HIL re-created its
        --link symlink, udev gave the robot a new node): this one is stale."""
        try:
            return os.path.realpath(self.port) != self.device or not os.path.exists(self.device)
        except OSError:
            return True

    def close(self) -> None:
        try:
            self.ser.close()
        except Exception:  # closing a vanished device may fail; nothing to save
            pass

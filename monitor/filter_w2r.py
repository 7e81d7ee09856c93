"""PlatformIO monitor filter `w2r`: the robot's binary frames as readable lines.

platformio.ini sets `monitor_encoding = Latin1`, so every received byte
arrives as one character and `text.encode("latin-1")` gives the bytes back.
Decoding uses the host's streaming decoder (w2r.host.framing) when it can be
imported - then each frame prints exactly as `w2r-host monitor --plain`
prints it. Without it, frames are still found (SYNC, LEN, CRC-16) and shown
raw with their CRC status, so the monitor is useful before anything is
installed.
"""
from __future__ import annotations

import importlib.util
import os

try:
    from platformio.public import DeviceMonitorFilterBase
except ImportError:  # imported outside PlatformIO (tests)
    class DeviceMonitorFilterBase:  # type: ignore[no-redef]
        def __init__(self, options=None):
            self.options = options or {}
            self.project_dir = self.options.get("project_dir")

SYNC = 0xA5
HEADER = 4
TRAILER = 2
MAX_PAYLOAD = 255


def crc16(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE, as the firmware computes it over LEN..PAYLOAD."""
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def load_layout(project_dir):
    """The generated protocol table beside the firmware, or None."""
    path = os.path.join(project_dir or os.getcwd(), "firmware", "src", "generated", "w2r_protocol.py")
    if not os.path.isfile(path):
        return None
    spec = importlib.util.spec_from_file_location("w2r_protocol_generated", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return getattr(mod, "LAYOUT", None)


class RawFrames:
    """Fallback decoder: frames by SYNC/LEN/CRC, printed as hex."""

    def __init__(self, layout=None):
        self.buf = b""
        self.names = {}
        if layout:
            self.names = {m["id"]: n for n, m in layout["messages"].items()}

    def feed(self, data: bytes) -> list:
        self.buf += data
        out = []
        while True:
            i = self.buf.find(bytes([SYNC]))
            if i < 0:
                self.buf = b""
                return out
            self.buf = self.buf[i:]
            if len(self.buf) < HEADER:
                return out
            ln = self.buf[1]
            end = HEADER + ln + TRAILER
            if len(self.buf) < end:
                if ln > 64:  # no frame is that long: a stray SYNC
                    self.buf = self.buf[1:]
                    continue
                return out
            frame = self.buf[:end]
            ok = crc16(frame[1:-2]) == frame[-2] | (frame[-1] << 8)
            if not ok:
                out.append(f"crc-bad {frame[:HEADER].hex(' ')} (resync)")
                self.buf = self.buf[1:]
                continue
            name = self.names.get(frame[2], f"type=0x{frame[2]:02x}")
            out.append(f"{name} seq={frame[3]} len={ln} crc-ok {frame[HEADER:-2].hex()}")
            self.buf = self.buf[end:]


class HostFrames:
    """The host's decoder and line format."""

    def __init__(self, layout):
        from w2r.host.framing import FrameDecoder, format_frame

        self.layout = layout
        self.dec = FrameDecoder(layout, directions=("device",))
        self.fmt = format_frame

    def feed(self, data: bytes) -> list:
        return [self.fmt(f, self.layout) for f in self.dec.feed(data)]


def make_decoder(project_dir=None):
    layout = load_layout(project_dir)
    if layout is not None:
        try:
            return HostFrames(layout)
        except ImportError:
            pass
    return RawFrames(layout)


class W2r(DeviceMonitorFilterBase):
    NAME = "w2r"

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.decoder = make_decoder(getattr(self, "project_dir", None))

    def rx(self, text):
        lines = self.decoder.feed(text.encode("latin-1", errors="replace"))
        return "".join(line + "\n" for line in lines)

    def tx(self, text):
        return text

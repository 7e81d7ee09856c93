"""Raw capture: every byte received from the device, with host timestamps.

The capture keeps the bytes exactly as read (frames, and the garbage between
them), plus link up/down markers, so ``w2r-host decode`` runs the very same
decoder and session logic as the monitor and rebuilds the CSV byte for byte.

File format (little endian):
    b"W2RRAW1\\n", u32 n, n bytes of JSON {"layout": ..., "port": ..., ...}
    records: u8 kind, f64 host_time (s since the epoch), u32 n, n bytes
kinds: RX (bytes read), TX (bytes sent), UP (link opened; data = port),
DOWN (link lost; data = reason).  Each record is written with one write and
flushed, so a killed monitor leaves at most one truncated record at the end,
which the reader reports and skips.
"""
from __future__ import annotations

import json
import struct

from .errors import HostError

MAGIC = b"W2RRAW1\n"
RX, TX, UP, DOWN = 1, 2, 3, 4
KINDS = {RX: "rx", TX: "tx", UP: "up", DOWN: "down"}
_REC = struct.Struct("<BdI")


class RawWriter:
    def __init__(self, path: str, meta: dict):
        self.path = path
        try:
            self.fh = open(path, "wb")
        except OSError as exc:
            raise HostError(f"cannot write raw capture {path}: {exc.strerror}") from None
        head = json.dumps(meta, sort_keys=True).encode()
        self.fh.write(MAGIC + struct.pack("<I", len(head)) + head)
        self.fh.flush()

    def record(self, kind: int, t: float, data: bytes) -> None:
        self.fh.write(_REC.pack(kind, t, len(data)) + bytes(data))
        self.fh.flush()

    def close(self) -> None:
        if not self.fh.closed:
            self.fh.close()


class RawCapture:
    """A parsed capture: ``meta`` (with ``layout``), ``records`` as
    (kind, t, data), and ``truncated`` (bytes of a cut-off last record)."""

    def __init__(self, meta, records, truncated):
        self.meta = meta
        self.records = records
        self.truncated = truncated


def read(path: str) -> RawCapture:
    try:
        with open(path, "rb") as fh:
            blob = fh.read()
    except FileNotFoundError:
        raise HostError(f"raw capture {path} not found") from None
    except OSError as exc:
        raise HostError(f"cannot read raw capture {path}: {exc.strerror}") from None
    if not blob.startswith(MAGIC):
        raise HostError(f"{path} is not a w2r-host raw capture (it does not start with {MAGIC[:-1].decode()})")
    pos = len(MAGIC)
    if len(blob) < pos + 4:
        raise HostError(f"{path}: raw capture header is truncated at byte {len(blob)}")
    (n,) = struct.unpack_from("<I", blob, pos)
    pos += 4
    if len(blob) < pos + n:
        raise HostError(f"{path}: raw capture header is truncated at byte {len(blob)}")
    try:
        meta = json.loads(blob[pos:pos + n])
        meta["layout"]["messages"]["telemetry"]
    except (ValueError, KeyError, TypeError):
        raise HostError(f"{path}: raw capture header (bytes {pos}..{pos + n}) is not a valid layout") from None
    pos += n
    records = []
    while pos < len(blob):
        if len(blob) - pos < _REC.size:
            break
        kind, t, ln = _REC.unpack_from(blob, pos)
        if kind not in KINDS:
            raise HostError(f"{path}: unknown record kind {kind} at byte {pos}; the capture is damaged")
        if pos + _REC.size + ln > len(blob):
            break
        records.append((kind, t, blob[pos + _REC.size:pos + _REC.size + ln]))
        pos += _REC.size + ln
    return RawCapture(meta, records, len(blob) - pos)

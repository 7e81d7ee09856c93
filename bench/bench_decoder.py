"""Decoder throughput on a 3 x 10^5-frame capture (one core), beside pymavlink.

    python bench/bench_decoder.py [--frames N] [--mavlink-frames M] [--spec gait.yaml]

The capture is what a monitor session sees: telemetry at the configured
rate with an event now and then and an ack per heartbeat, fed in 64 KiB
reads.  Three figures for our decoder:
  frames  - sync search, header check, CRC, SEQ accounting (FrameDecoder.feed)
  fields  - the same plus struct-unpacking every payload into its fields
            (what pymavlink's parser does for every message)
  rows    - the same plus CSV row formatting (the monitor's --csv path),
            on a tenth of the capture
pymavlink (when it is installed) parses an equivalent MAVLink 2 stream of
HIGHRES_IMU messages (62-byte payload, like our 56-byte telemetry) with
parse_buffer in the same run; otherwise its published figure of about
100k packets/s is quoted for scale.  Figures only: nothing here asserts.
"""
from __future__ import annotations

import argparse
import os
import random
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def _import_w2r():
    try:
        import w2r.host  # noqa: F401
    except ImportError:
        # Running from a checkout without `pip install -e .`: map w2r.* the
        # way pyproject.toml does, in a scratch directory.
        import tempfile
        base = tempfile.mkdtemp(prefix="w2rpath-")
        os.makedirs(os.path.join(base, "w2r"))
        open(os.path.join(base, "w2r", "__init__.py"), "w").close()
        for d in ("codegen", "host", "hil"):
            os.symlink(os.path.join(ROOT, d), os.path.join(base, "w2r", d))
        sys.path.insert(0, base)


def capture(layout, n_frames: int, seed: int = 7) -> bytes:
    from w2r.host.framing import Encoder
    rnd = random.Random(seed)
    enc = Encoder(layout)
    names = [f[0] for f in layout["messages"]["telemetry"]["fields"]]
    # A few hundred distinct telemetry frames reused: generating 10^6 frames
    # with Python's struct would dominate the bench's own run time. Values
    # by field name (a field the layout gains is 0, a counter k % 50).
    templates = []
    for k in range(997):
        v = {"t_ms": k * 10, "mode": 2, "req_mode": 2, "state": 4 + k % 3, "t_state_ms": k % 1000,
             "theta_cdeg": rnd.randint(-18000, 18000), "turns": -(k // 100), "omega_ddps": -2880,
             "front_cdeg": rnd.randint(-1000, 4500), "rear_cdeg": rnd.randint(-1000, 4500),
             "front_target_cdeg": 4500, "rear_target_cdeg": 4500,
             "front_duty": rnd.randint(-150, 150), "rear_duty": rnd.randint(-150, 150),
             "max_loop_us": 420, "homed": 3}
        for axis in ("ax", "ay", "az", "gx", "gy", "gz"):
            v[axis] = rnd.randint(-8000, 8000)
        templates.append([v.get(n, k % 50 if n.startswith("ctr_") else 0) for n in names])
    parts = []
    for i in range(n_frames):
        if i % 100 == 37:
            parts.append(enc.encode("event", i * 10, 4, 5, 2, -3000))
        elif i % 100 == 71:
            parts.append(enc.encode("ack", 0x86, i & 0xFF, 0))
        else:
            parts.append(enc.encode("telemetry", *templates[i % len(templates)]))
    return b"".join(parts)


def chunks(data: bytes, size: int = 65536):
    return [data[i:i + size] for i in range(0, len(data), size)]


def bench_frames(layout, pieces):
    from w2r.host.framing import FrameDecoder
    dec = FrameDecoder(layout)
    n = 0
    t0 = time.perf_counter()
    for p in pieces:
        n += len(dec.feed(p))
    return n, time.perf_counter() - t0, dec.stats


def bench_fields(layout, pieces):
    from w2r.host.framing import FrameDecoder
    dec = FrameDecoder(layout)
    unpackers = {m.id: m.struct.unpack for m in dec.msgs.values()}
    n = 0
    t0 = time.perf_counter()
    for p in pieces:
        for f in dec.feed(p):
            unpackers[f.type](f.payload)
            n += 1
    return n, time.perf_counter() - t0


def bench_rows(layout, pieces):
    from w2r.host.framing import FrameDecoder
    from w2r.host.rows import RowMaker
    dec = FrameDecoder(layout)
    rm = RowMaker(layout)
    n = 0
    t0 = time.perf_counter()
    for p in pieces:
        for f in dec.feed(p):
            if f.name == "telemetry":
                ",".join(rm.row(f.seq, f.payload))
            n += 1
    return n, time.perf_counter() - t0


def bench_mavlink(n_frames: int):
    try:
        from pymavlink.dialects.v20 import common as mav
    except Exception:  # not installed (or broken): quote the published figure
        return None
    m = mav.MAVLink(None, srcSystem=1, srcComponent=1)
    templates = []
    for k in range(997):
        msg = mav.MAVLink_highres_imu_message(k * 1000, 0.1 * k, 0.2, 9.8, 0.01 * k, 0.02, 0.03, 0.2, 0.3, 0.4,
                                              1013.0, 0.1, 120.0, 25.0, 0x1FFF)
        templates.append(msg.pack(m))
    data = b"".join(templates[i % len(templates)] for i in range(n_frames))
    parser = mav.MAVLink(None)
    parser.robust_parsing = True
    n = 0
    t0 = time.perf_counter()
    for p in chunks(data):
        got = parser.parse_buffer(p)
        if got:
            n += len(got)
    return n, time.perf_counter() - t0, len(data)


def bench_named(layout, pieces):
    """Like for like with pymavlink, whose parser hands back every message
    with its fields by name: each frame decoded to a dict of its fields."""
    from w2r.host.framing import FrameDecoder
    dec = FrameDecoder(layout)
    values = dec.values
    n = 0
    t0 = time.perf_counter()
    for p in pieces:
        for f in dec.feed(p):
            values(f)
            n += 1
    return n, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300_000)
    ap.add_argument("--mavlink-frames", type=int, default=None,
                    help="frames for the pymavlink run (default: the same as --frames)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--spec", default=os.path.join(ROOT, "gait.yaml"))
    args = ap.parse_args(argv)
    _import_w2r()
    sys.path.insert(0, HERE)
    from _common import Summary, load_note, note, row
    from w2r.codegen import load_spec
    from w2r.codegen.protocol import layout_dict

    note("bench_decoder: " + load_note())
    layout = layout_dict(load_spec(args.spec))
    data = capture(layout, args.frames)
    pieces = chunks(data)
    note(f"capture: {args.frames} frames, {len(data) / 1e6:.1f} MB, fed in 64 KiB reads (one core), "
         f"median of {args.runs} runs")

    def rate(fn):
        res = [fn() for _ in range(args.runs)]
        return Summary([r[0] / r[1] / 1e3 for r in res])

    frames = rate(lambda: bench_frames(layout, pieces)[:2])
    fields = rate(lambda: bench_fields(layout, pieces))
    named = rate(lambda: bench_named(layout, pieces))
    tenth = pieces[:max(1, len(pieces) // 10)]
    rows = rate(lambda: bench_rows(layout, tenth))
    for what, s in (("frames (framing + CRC)", frames), ("fields (tuple unpack)", fields),
                    ("named fields (dict per frame)", named), ("CSV rows", rows)):
        note(f"w2r FrameDecoder {what:30}: {s.fmt('k frames/s', 0)}")
    mf = args.mavlink_frames or args.frames
    mav = None
    if bench_mavlink(1000) is not None:
        import pymavlink
        res = [bench_mavlink(mf) for _ in range(args.runs)]
        mav = Summary([n / dt / 1e3 for n, dt, _ in res])
        note(f"pymavlink {pymavlink.__version__} parse_buffer, {mf} HIGHRES_IMU: {mav.fmt('k packets/s', 0)}")
    cmp = ("pymavlink %s in the same run, named fields per frame on both sides: %.0fk packets/s, "
           "**%.1fx** slower" % (__import__("pymavlink").__version__, mav.median, named.median / mav.median)
           if mav else "pymavlink not installed (`pip install -e '.[bench]'`)")
    row("`bench/bench_decoder.py`", "inner loop (one core, 64 KiB reads)",
        "%.0fk frames/s framing + CRC, **%.0fk** with every field by name, %.0fk as CSV rows (median of %d, "
        "spread %.0f-%.0fk named)" % (frames.median, named.median, rows.median, args.runs, named.lo, named.hi),
        cmp)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""HIL headless real-time factor: simulated seconds per wall second.

    python bench/bench_hil.py [--repeat 5] [--steps 50,25] [--recording roll.csv ...]

For every bundled recording (or the ones named), at the spec's rates and
each world step size, the best of --repeat runs of two measurements:

  core  the native emulation only, polled as `w2r-hil run` polls it
        (Emulator.advance every session.CHUNK_US of virtual time, the bytes
        read back into Python) but not decoded: firmware loop() once per
        step, plant, encoder edges, IMU model, serial link, ctypes calls.
  e2e   `w2r-hil run` without its console print: session.replay (the
        recording's `# modes:` requests sent at their times, every frame
        decoded, telemetry rows formatted) plus the CSV text written to a
        file. This is what a user of `run` waits for.

Build, library load and Emulator set-up are excluded (the build line
reports a cache hit or the build). The issue's target is >= 1000x.
"""

import argparse
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
RECORDINGS = ("upright.csv", "walk.csv", "roll.csv", "rollback.csv", "walk_to_roll.csv")


def _emulator(recording, model, spec, step_us):
    from w2r.hil import build as hilbuild
    from w2r.hil import session
    from w2r.hil.device import Device, config_from_spec
    emu = session.Emulator(recording, model, spec)
    if step_us != emu.dev.config.step_us:  # Emulator runs the default step
        lib = str(hilbuild.build("normal", spec=spec))
        emu.dev = Device(recording, config_from_spec(model, step_us=step_us), lib)
    return emu


def measure_core(recording, model, spec, step_us):
    from w2r.hil import session
    emu = _emulator(recording, model, spec, step_us)
    emu.setup()
    encoder = __import__("w2r.host.framing", fromlist=["Encoder"]).Encoder(emu.layout)
    pending = sorted((int(round(t * 1e6)), m) for t, m in recording.modes)
    end_us = int(round(recording.duration_s * 1e6))
    marks = sorted(set(list(range(session.CHUNK_US, end_us, session.CHUNK_US)) + [end_us]
                       + [t for t, _ in pending if 0 < t < end_us]))
    t0 = time.perf_counter()
    t_now, nbytes = 0, 0
    for mark in marks:
        while pending and pending[0][0] <= t_now:
            emu.send(emu.mode_frame(encoder, pending.pop(0)[1]))
        nbytes += len(emu.advance(mark))
        t_now = mark
    wall = time.perf_counter() - t0
    return wall, emu.dev.clock()["loop_calls"], nbytes


def measure_e2e(recording, model, spec, step_us, tmpdir):
    from w2r.hil import session
    emu = _emulator(recording, model, spec, step_us)
    t0 = time.perf_counter()
    result = session.replay(emu, list(recording.modes), recording.duration_s)
    session._write_atomic(os.path.join(tmpdir, "out.csv"), result.csv_text())
    wall = time.perf_counter() - t0
    return wall, len(result.lines)


def main(argv=None):
    sys.path.insert(0, os.environ.get("W2R_PATH", ""))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--gait", default=os.path.join(ROOT, "gait.yaml"))
    ap.add_argument("--steps", default="50,25", help="world step sizes in us (default 50,25; 50 is the default)")
    ap.add_argument("--recording", action="append", help="bundled recording name (repeatable; default: all)")
    args = ap.parse_args(argv)
    from w2r.codegen import load_spec
    from w2r.hil import build as hilbuild
    from w2r.hil.recording import load
    model = load_spec(args.gait)
    t0 = time.perf_counter()
    hilbuild.build("normal", spec=args.gait)
    print("build (or cache hit): %.2f s" % (time.perf_counter() - t0))
    steps = [int(s) for s in args.steps.split(",")]
    print("%-17s %7s %9s %10s %9s %8s %9s %8s" % ("recording", "step_us", "virtual_s", "loops",
                                                  "core_s", "core x", "e2e_s", "e2e x"))
    worst = {}
    with tempfile.TemporaryDirectory() as tmpdir:
        for name in args.recording or RECORDINGS:
            rec = load(os.path.join(ROOT, "hil", "recordings", name))
            for step in steps:
                core = min(measure_core(rec, model, args.gait, step) for _ in range(args.repeat))
                e2e = min(measure_e2e(rec, model, args.gait, step, tmpdir) for _ in range(args.repeat))
                virt = rec.duration_s
                print("%-17s %7d %9.2f %10d %9.4f %7.0fx %9.4f %7.0fx"
                      % (name, step, virt, core[1], core[0], virt / core[0], e2e[0], virt / e2e[0]))
                for k, x in (("core", virt / core[0]), ("e2e", virt / e2e[0])):
                    worst[(k, step)] = min(worst.get((k, step), x), x)
    print("worst: " + ", ".join("%s@%dus %.0fx" % (k, s, x) for (k, s), x in sorted(worst.items())))
    print("target: >= 1000x (issue 4); the AVR build under simavr is the firmware's bench.")
    return 0


if __name__ == "__main__":
    sys.exit(main())

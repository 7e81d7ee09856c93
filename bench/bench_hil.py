"""HIL headless real-time factor: simulated seconds per wall second.

    python bench/bench_hil.py [--recording hil/recordings/upright.csv] [--repeat 5]

Replays a bundled recording (default: the 10 s upright one, plus the roll
one in roll mode) through the natively built firmware at the spec's rates,
for each world step size, and reports the best of --repeat runs of the
native run only (build, load and setup are excluded; they are reported on
their own line). The issue's target is >= 1000x.
"""

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def measure(recording, model, spec, mode, step_us, repeat):
    from w2r.hil import build as hilbuild
    from w2r.hil.device import Device, config_from_spec
    from w2r.host.framing import Encoder
    from w2r.codegen.protocol import layout_dict
    lib = str(hilbuild.build("normal", spec=spec))
    layout = layout_dict(model)
    best = None
    for _ in range(repeat):
        dev = Device(recording, config_from_spec(model, step_us=step_us), lib)
        dev.setup()
        if mode:
            dev.write(Encoder(layout).encode("set_mode", list(layout["modes"]).index(mode)))
        end = recording.duration_s
        t0 = time.perf_counter()
        # Poll the link every 10 ms of virtual time, as `w2r-hil run` does.
        n = int(end * 100)
        for k in range(1, n + 1):
            dev.run_until_us(k * 10000)
            dev.read()
        wall = time.perf_counter() - t0
        best = wall if best is None else min(best, wall)
        loops = dev.clock()["loop_calls"]
    return n / 100.0, best, loops


def main(argv=None):
    sys.path.insert(0, os.environ.get("W2R_PATH", ""))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--gait", default=os.path.join(ROOT, "gait.yaml"))
    args = ap.parse_args(argv)
    from w2r.codegen import load_spec
    from w2r.hil import build as hilbuild
    from w2r.hil.recording import load
    model = load_spec(args.gait)
    t0 = time.perf_counter()
    hilbuild.build("normal", spec=args.gait)
    print("build (or cache hit): %.2f s" % (time.perf_counter() - t0))
    cases = [("upright.csv", "stop"), ("roll.csv", "roll"), ("walk.csv", "walk")]
    print("%-12s %-5s %7s %9s %9s %10s %11s" % ("recording", "mode", "step_us", "virtual_s", "wall_s",
                                                "loops", "real-time x"))
    for name, mode in cases:
        rec = load(os.path.join(ROOT, "hil", "recordings", name))
        for step in (25, 50):
            virt, wall, loops = measure(rec, model, args.gait, mode, step, args.repeat)
            print("%-12s %-5s %7d %9.2f %9.4f %10d %10.0fx" % (name, mode, step, virt, wall, loops, virt / wall))
    print("target: >= 1000x (issue 4); the AVR build under simavr is the firmware's bench.")
    return 0


if __name__ == "__main__":
    sys.exit(main())

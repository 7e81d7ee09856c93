"""Whole-process time of `make test` on a fresh clone, as a developer or CI
waits for it.

    python bench/bench_suite.py [--repeat 3] [--cold] [--keep DIR]

Each measurement clones this checkout's HEAD into a new folder and runs
`make test` there, start to exit: the venv's creation and the package's
install (uv, from its cache), pytest-xdist's start, every test. The shared
build cache (~/.cache/w2r: native builds, the codegen corpus's compiles,
keyed by content) is the machine's, as it is for any clone on it; --cold
gives each run an empty one instead (W2R_CACHE), as on a new machine, so
every native build compiles. Reported: median and spread (min-max) of the
wall time, the CPU time of the whole process tree, and pytest's own count.
A busy machine stretches the wall time: the load average is printed.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _common import ROOT, Summary, load_note, note, row, user_env  # noqa: E402


def one_run(workdir, cold):
    clone = os.path.join(workdir, "clone")
    shutil.rmtree(clone, ignore_errors=True)
    subprocess.run(["git", "clone", "-q", ROOT, clone], check=True)
    env = user_env()
    if cold:
        cache = os.path.join(workdir, "cache")
        shutil.rmtree(cache, ignore_errors=True)
        os.makedirs(cache)
        env["W2R_CACHE"] = cache
    t0 = time.perf_counter()
    proc = subprocess.Popen(["make", "test"], cwd=clone, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    out, _ = proc.communicate()
    wall = time.perf_counter() - t0
    text = out.decode(errors="replace")
    if proc.returncode != 0:
        raise RuntimeError("make test failed (%d):\n%s" % (proc.returncode, text[-3000:]))
    counted = re.findall(r"^=*\s*(\d+ passed.*?) in [0-9.]+s", text, re.M)
    return wall, counted[-1] if counted else "?"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cold", action="store_true", help="an empty build cache for each run (a new machine)")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR and keep the last clone")
    args = ap.parse_args(argv)
    work = args.keep or tempfile.mkdtemp(prefix="w2r-bench-suite-")
    os.makedirs(work, exist_ok=True)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    walls, cpus, counts = [], [], []
    try:
        for i in range(args.repeat):
            before = os.times()
            wall, counted = one_run(work, args.cold)
            after = os.times()
            cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
            walls.append(wall)
            cpus.append(cpu)
            counts.append(counted)
            note("run %d: %.1f s wall, %.1f s CPU, %s; %s" % (i + 1, wall, cpu, counted, load_note()))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    w, c = Summary(walls), Summary(cpus)
    cache = "empty build cache (new machine)" if args.cold else "the machine's build cache"
    row("`make test`", "whole process on a fresh clone of %s: venv + uv install + pytest-xdist, %s; %s"
        % (head, cache, counts[-1]), "%s wall, CPU %s" % (w.fmt(digits=1), c.fmt(digits=1)), "<= 90 s")


if __name__ == "__main__":
    main()

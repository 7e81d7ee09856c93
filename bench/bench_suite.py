"""Whole-process time of `make test` on a fresh clone, as a developer or CI
waits for it, and which tests belong in the slow tier.

    python bench/bench_suite.py [--repeat 3] [--cold] [--keep DIR] [--target test|test-slow|test-all]
    python bench/bench_suite.py --audit [--cold]

Each measurement clones this checkout's HEAD into a new folder, makes its
venv (timed apart: .ci/run makes it before its test command) and runs
`make test` there, start to exit: pytest-xdist's start, every test. The shared
build cache (~/.cache/w2r: native builds, the codegen corpus's compiles,
keyed by content) is the machine's, as it is for any clone on it; --cold
gives each run an empty one instead (W2R_CACHE), as on a new machine, so
every native build compiles. Reported: median and spread (min-max) of the
wall time, the CPU time of the whole process tree, and pytest's own count.
A busy machine stretches the wall time: the load average is printed.

--audit runs `make test-all` once in this checkout, with the plugin
bench/suite_costs.py, and prints each
tier's CPU and summed wall time, then the tests on the wrong side of the
slow line (pyproject.toml's marker: over 1 s of CPU, the test's own and
its tools', or 3 s of wall): unmarked tests over it, marked tests under
it. The first test to need a build pays for it (cold), so a test near the
line can cross it when the order changes: the list is a measurement to
act on, not a rule the suite asserts.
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


CPU_LINE, WALL_LINE = 1.0, 3.0


def one_run(workdir, cold, target="test"):
    clone = os.path.join(workdir, "clone")
    shutil.rmtree(clone, ignore_errors=True)
    subprocess.run(["git", "clone", "-q", ROOT, clone], check=True)
    env = user_env()
    if cold:
        cache = os.path.join(workdir, "cache")
        shutil.rmtree(cache, ignore_errors=True)
        os.makedirs(cache)
        env["W2R_CACHE"] = cache
    # The venv first, timed apart: .ci/run makes it before its test command,
    # and a developer's clone makes it once.
    t0 = time.perf_counter()
    subprocess.run(["make", ".venv/.installed"], cwd=clone, env=env, check=True, stdout=subprocess.DEVNULL)
    venv = time.perf_counter() - t0
    t0, before = time.perf_counter(), os.times()
    proc = subprocess.Popen(["make", target], cwd=clone, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    out, _ = proc.communicate()
    wall, after = time.perf_counter() - t0, os.times()
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    text = out.decode(errors="replace")
    if proc.returncode != 0:
        raise RuntimeError("make " + target + " failed (%d):\n%s" % (proc.returncode, text[-3000:]))
    counted = re.findall(r"^=*\s*(\d+ passed.*?) in [0-9.]+s", text, re.M)
    return venv, wall, cpu, counted[-1] if counted else "?"


def _python_pass():
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    return time.perf_counter() - t0


def audit(cold):
    import glob
    import json
    with tempfile.TemporaryDirectory(prefix="w2r-bench-audit-") as tmp:
        # `make test-all` itself (its workers, its order), the plugin added
        env = user_env({"W2R_SUITE_COSTS": tmp, "PYTEST_ADDOPTS": "-p suite_costs",
                        "PYTHONPATH": os.path.join(ROOT, "bench") + os.pathsep + os.environ.get("PYTHONPATH", "")})
        if cold:
            env["W2R_CACHE"] = os.path.join(tmp, "cache")
        t0 = time.perf_counter()
        r = subprocess.run(["make", "test-all"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
        wall = time.perf_counter() - t0
        rows = [x for f in glob.glob(os.path.join(tmp, "costs-*.json")) for x in json.load(open(f))]
    if r.returncode != 0:
        raise RuntimeError("the suite failed (%d):\n%s" % (r.returncode, r.stdout[-3000:]))
    note("whole suite: %.1f s wall, %d tests; %s" % (wall, len(rows), load_note()))
    for slow in (False, True):
        tier = [x for x in rows if x["slow"] == slow]
        row("`make %s`" % ("test-slow" if slow else "test"),
            "%d tests, their own CPU and their tools' (%s build cache)" % (len(tier), "empty" if cold else "warm"),
            "%.1f s CPU, %.1f s of summed wall" % (sum(x["cpu"] for x in tier), sum(x["wall"] for x in tier)), "")
    over = lambda x: x["cpu"] > CPU_LINE or x["wall"] > WALL_LINE  # noqa: E731
    for title, pick in (("unmarked, over the line (mark slow?)", lambda x: not x["slow"] and over(x)),
                        ("marked slow, under the line", lambda x: x["slow"] and not over(x))):
        picked = sorted((x for x in rows if pick(x)), key=lambda x: -x["cpu"])
        note("%s: %d" % (title, len(picked)))
        for x in picked:
            note("  %6.2f s CPU %6.2f s wall  %s" % (x["cpu"], x["wall"], x["test"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cold", action="store_true", help="an empty build cache for each run (a new machine)")
    ap.add_argument("--keep", metavar="DIR", help="work in DIR and keep the last clone")
    ap.add_argument("--target", default="test", choices=("test", "test-slow", "test-all"))
    ap.add_argument("--audit", action="store_true", help="each test's cost against the slow line, in this checkout")
    args = ap.parse_args(argv)
    if args.audit:
        audit(args.cold)
        return
    work = args.keep or tempfile.mkdtemp(prefix="w2r-bench-suite-")
    os.makedirs(work, exist_ok=True)
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    walls, cpus, counts, venvs = [], [], [], []
    try:
        for i in range(args.repeat):
            venv, wall, cpu, counted = one_run(work, args.cold, args.target)
            venvs.append(venv)
            walls.append(wall)
            cpus.append(cpu)
            counts.append(counted)
            note("run %d: %.1f s wall (the venv before it %.1f s), %.1f s CPU, %s; %s"
                 % (i + 1, wall, venv, cpu, counted, load_note()))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    floor = Summary([_python_pass() for _ in range(9)])
    note("floor: `python -c pass` %s, in the same run" % floor.fmt())
    w, c = Summary(walls), Summary(cpus)
    cache = "empty build cache (new machine)" if args.cold else "the machine's build cache"
    row("`make %s`" % args.target, "whole process on a fresh clone of %s (its venv made before, %s): pytest-xdist, "
        "%s; %s" % (head, Summary(venvs).fmt(digits=1), cache, counts[-1]), "%s wall (%.0fx `python -c pass`, %s), CPU %s"
        % (w.fmt(digits=1), w.median / floor.median, floor.fmt(), c.fmt(digits=1)),
        "<= 90 s" if args.target == "test" else "")


if __name__ == "__main__":
    main()

"""`w2r-codegen gait.yaml` cold, as a user waits for it.

    python bench/bench_codegen.py [--runs 9]

whole process, a fresh interpreter each run (Python bytecode, compiled
templates and the leg-spline verdict cached as after any first run, in
~/.cache/w2r; a new output folder each run, so every file is written), median
of --runs, beside `python3 -c "import yaml, jinja2"` timed the same way in
the same run: the ratio says what is ours beyond interpreter start and the
two libraries every run must import. Target: <= 0.25 s median on an idle
machine. `w2r-codegen --version` (in the repository, so it loads and hashes
gait.yaml: the spec loading every tool that reads a spec pays, without the
templates) is timed the same way. Table rows on stdout, details on stderr.
"""
import argparse
import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
from _common import Summary, load_note, note, row, run_process, runs  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=9)
    args = ap.parse_args()
    note("bench_codegen: " + load_note())
    floor = [sys.executable, "-c", "import yaml, jinja2"]
    with tempfile.TemporaryDirectory() as tmp:
        k = [0]

        def gen():
            k[0] += 1
            return run_process([sys.executable, "-m", "w2r.codegen.cli", os.path.join(ROOT, "gait.yaml"),
                                "-o", os.path.join(tmp, "gen%d" % k[0]), "-q"])

        def version():
            return run_process([sys.executable, "-m", "w2r.codegen.cli", "--version"], cwd=ROOT)
        # interleaved: the three under the same conditions
        all3 = runs(lambda: (gen(), version(), run_process(floor)), args.runs)
    base = Summary([f[0] for _, _, f in all3])
    for i, what, target in ((0, "`w2r-codegen gait.yaml` cold", "<= 0.25 s"),
                            (1, "`w2r-codegen --version` (loads gait.yaml)", "")):
        ours = Summary([r[i][0] for r in all3])
        cpu = Summary([r[i][1] for r in all3])
        note("%s: wall %s, cpu %s; python -c 'import yaml, jinja2': %s" % (what, ours.fmt(), cpu.fmt(), base.fmt()))
        row(what, "whole process", "%s, %.2fx `python3 -c \"import yaml, jinja2\"` (%.3f s) in the same run"
            % (ours.fmt(), ours.median / base.median, base.median), target)
    return 0


if __name__ == "__main__":
    sys.exit(main())

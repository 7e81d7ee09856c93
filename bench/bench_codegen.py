"""Cold wall time of `w2r-codegen gait.yaml` (a fresh process each run).

Target (codegen issue): median of 5 cold runs <= 0.5 s.
"""
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(runs: int = 5) -> int:
    exe = [sys.executable, "-m", "w2r.codegen.cli"]
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs):
            out = os.path.join(tmp, f"gen{i}")   # a new folder: every file is written
            t0 = time.perf_counter()
            subprocess.run(exe + [os.path.join(ROOT, "gait.yaml"), "-o", out, "-q"], check=True)
            times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    print(f"w2r-codegen gait.yaml, cold, {runs} runs: " + ", ".join(f"{t:.3f}" for t in times) + " s")
    print(f"median {med:.3f} s (target <= 0.5 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: w2r-design search -n 6000 (target <= 10 s on the 2-core dev machine).

Run: python bench/bench_design.py [-n 6000] [--seed 1]
Prints wall time for generation (Algorithm 1) and evaluation (J1, J2) and
designs per second. Figures come from here, never from timed asserts.
"""
from __future__ import annotations

import argparse
import os
import time


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("-n", type=int, default=6000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    from w2r.codegen.design import algorithm1, search
    t0 = time.perf_counter()
    legs = algorithm1.generate(args.n, seed=args.seed)
    t1 = time.perf_counter()
    metrics = search.evaluate(legs)
    t2 = time.perf_counter()
    total = t2 - t0
    print(f"w2r-design search -n {args.n} --seed {args.seed} on {os.cpu_count()} cores")
    print(f"  Algorithm 1 generation: {t1 - t0:6.2f} s")
    print(f"  J1/J2 evaluation:       {t2 - t1:6.2f} s")
    print(f"  total:                  {total:6.2f} s  ({args.n / total:,.0f} designs/s; target <= 10 s)")
    print(f"  best J1 {metrics['J1_mm_rad'].min():.1f} mm rad, J2 range "
          f"{metrics['J2_rad'].min():.2f}..{metrics['J2_rad'].max():.2f} rad")


if __name__ == "__main__":
    main()

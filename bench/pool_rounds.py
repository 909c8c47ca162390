#!/usr/bin/env python3
"""Pools the per-round speed-ups of several bench/ris_vs_torch.sh runs (their *_rounds.csv
files): median speed-up per (batch, threads, backend) with the 90% percentile-bootstrap
interval of the median, the rounds below a target, and the same split by the host's
sgemm rate in the round (its phase).

usage: bench/pool_rounds.py [--target 2.0] [--split-gflops 115] ROUNDS_CSV...
"""

import argparse
import csv
import random
import statistics
import sys


def median_interval(xs, level=0.9, resamples=4000):
    """Percentile-bootstrap interval of the median (seeded: the same rounds give the same
    interval)."""
    rng = random.Random(0)
    meds = sorted(statistics.median(rng.choices(xs, k=len(xs))) for _ in range(resamples))
    lo, hi = (1 - level) / 2, (1 + level) / 2
    return meds[int(lo * resamples)], meds[min(int(hi * resamples), resamples - 1)]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("files", nargs="+")
    p.add_argument("--target", type=float, default=2.0)
    p.add_argument("--split-gflops", type=float, default=115.0)
    a = p.parse_args()
    groups = {}
    for f in a.files:
        try:
            rows = list(csv.DictReader(open(f)))
        except OSError as e:
            sys.exit(f"pool_rounds: {f}: {e.strerror}")
        for r in rows:
            try:
                key = (int(r["batch"]), int(r["threads"]), r.get("backend", "gemm"))
                groups.setdefault(key, []).append((float(r["speedup"]), float(r["sgemm_gflops"])))
            except (KeyError, ValueError):
                sys.exit(f"pool_rounds: {f}: not a ris_vs_torch rounds file (row {r})")
    for (b, t, bk), v in sorted(groups.items()):
        xs = [x for x, _ in v]
        lo, hi = median_interval(xs)
        slow = [x for x, g in v if g < a.split_gflops]
        fast = [x for x, g in v if g >= a.split_gflops]

        def phase(ys):
            return f"{statistics.median(ys):.2f}x ({len(ys)})" if ys else "-"

        print(
            f"batch {b} threads {t} {bk}: {len(xs)} rounds, median {statistics.median(xs):.2f}x, "
            f"90% interval {lo:.2f}-{hi:.2f}, below {a.target}x in {sum(x < a.target for x in xs)}; "
            f"sgemm < {a.split_gflops:g}: {phase(slow)}, >= {a.split_gflops:g}: {phase(fast)}"
        )


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""When each seed of a merged learning-curve CSV (written by plot_learning_curve.py) solved
the hard test, by the one rule every table in docs/results/ uses: solved at the first
evaluation from which success stays >= 0.9 at that and every later evaluation of the run
(not at the first crossing: a run that dips below 0.9 afterwards is solved only from its
last rise). bench/goal_sets.py applies the same rule to each goal of a goal set.
usage: bench/solved_at.py CSV [CSV ...] [--metric hard_success] [--threshold 0.9]"""

import argparse
import csv
from collections import defaultdict


def solved_from(points, threshold=0.9):
    """points: [(env_steps, success)] in any order. The first env_steps from which success
    stays >= threshold to the last point, or None."""
    at = None
    for step, value in sorted(points):
        at = (step if at is None else at) if value >= threshold else None
    return at


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("csvs", nargs="+")
    ap.add_argument("--metric", default="hard_success")
    ap.add_argument("--threshold", type=float, default=0.9)
    args = ap.parse_args()
    for path in args.csvs:
        per_seed = defaultdict(list)
        with open(path) as f:
            reader = csv.DictReader(f)
            missing = {"seed", "env_steps", args.metric} - set(reader.fieldnames or [])
            if missing:
                raise SystemExit(
                    f"{path}: not a merged learning curve (no {', '.join(sorted(missing))} column)"
                )
            for r in reader:
                per_seed[r["seed"]].append((int(r["env_steps"]), float(r[args.metric])))
        cells = []
        for seed, points in sorted(per_seed.items(), key=lambda kv: int(kv[0])):
            at = solved_from(points, args.threshold)
            last_step, last = max(points)
            cells.append(
                f"seed {seed}: "
                + (
                    f"{at / 1000:.1f}k"
                    if at is not None
                    else f"not within {last_step} ({last:.2f} at the end)"
                )
            )
        print(f"{path}: {'; '.join(cells)}")


if __name__ == "__main__":
    main()

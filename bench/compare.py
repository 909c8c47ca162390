#!/usr/bin/env python3
"""Plots the hard-test success of several merged learning-curve CSVs (written by
plot_learning_curve.py) on one figure: mean over seeds and min-max band.
Evaluations are bucketed by BUCKET environment steps (the eval interval). METRIC=COLUMN
plots another column of the CSVs instead (e.g. hard_final_distance).
usage: bench/compare.py OUT.png TITLE BUCKET NAME=CSV [NAME=CSV ...]"""

import csv
import os
import statistics
import sys

import matplotlib
from curves import bucketed_rows  # bench/curves.py

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

out, title, bucket, series = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
metric = os.environ.get("METRIC", "hard_success")
fig, ax = plt.subplots(figsize=(6.5, 4))
for item in series:
    label, path = item.split("=", 1)
    rows = list(csv.DictReader(open(path)))
    buckets = bucketed_rows(rows, bucket, lambda r: float(r[metric]))
    xs = list(buckets)
    ax.plot(xs, [statistics.mean(buckets[x]) for x in xs], label=label)
    ax.fill_between(xs, [min(buckets[x]) for x in xs], [max(buckets[x]) for x in xs], alpha=0.2)
ax.set_xlabel("environment steps")
ax.set_ylabel("hard-test success rate" if metric == "hard_success" else metric)
ax.set_title(title)
ax.grid(alpha=0.3)
# Success curves rise from the lower left to the upper right: the lower right stays free.
ax.legend(loc="lower right" if metric == "hard_success" else "best", fontsize=8)
fig.tight_layout()
fig.savefig(out, dpi=110)
print(f"wrote {out}")

#!/usr/bin/env python3
"""Conditional DisCo RL's comparison on Flat World (thesis Figure 5.5, right) from merged
learning-curve CSVs (written by plot_learning_curve.py): the multi-step test's score (objects
within 1 of their final places, 0..4) against environment steps, mean and min-max over seeds,
and the table of final scores (mean and standard error over seeds at the last evaluation).
usage: bench/disco_table.py --out PREFIX --commit C --command CMD NAME=CSV [NAME=CSV ...]"""
import argparse
import csv
import math
import os
import statistics
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# What the thesis reports for Flat World (Figure 5.5, right; 5 seeds), in words: the figure
# gives curves only.
THESIS = {
    "disco": "highest: most objects placed",
    "disco-mean-only": "below DisCo (relabelling both matters)",
    "disco-covariance-only": "lowest of the DisCo variants (the mean matters most)",
    "her": "well below DisCo",
}
# A uniformly random final state puts each object within 1 of its place with probability
# pi / 64 (the square is 8 x 8), so an untrained policy scores about 4 pi / 64.
CHANCE = 4 * math.pi / 64

ap = argparse.ArgumentParser()
ap.add_argument("series", nargs="+")
ap.add_argument("--out", required=True, help="path prefix of the .png and .md written")
ap.add_argument("--commit", required=True)
ap.add_argument("--command", required=True)
args = ap.parse_args()

fig, ax = plt.subplots(figsize=(7, 4.2))
table = []
for item in args.series:
    label, path = item.split("=", 1)
    per_seed = defaultdict(list)
    for r in csv.DictReader(open(path)):
        per_seed[r["seed"]].append((int(r["env_steps"]), float(r["hard_score"])))
    # Evaluations land at slightly different steps per seed: bucket by the eval interval.
    buckets = defaultdict(list)
    for points in per_seed.values():
        for steps, score in points:
            buckets[round(steps / 2500) * 2500].append(score)
    xs = sorted(buckets)
    ax.plot(xs, [statistics.mean(buckets[x]) for x in xs], label=label)
    ax.fill_between(xs, [min(buckets[x]) for x in xs], [max(buckets[x]) for x in xs], alpha=0.15)
    finals = [points[-1][1] for points in per_seed.values()]
    best = [max(s for _, s in points) for points in per_seed.values()]
    se = statistics.stdev(finals) / math.sqrt(len(finals)) if len(finals) > 1 else float("nan")
    last = min(points[-1][0] for points in per_seed.values())
    table.append((label, statistics.mean(finals), se, statistics.mean(best), last, len(finals)))
ax.axhline(CHANCE, color="gray", linestyle=":", label="untrained (chance)")
ax.axhline(4, color="gray", linestyle="--", label="optimal")
ax.set_xlabel("environment steps")
ax.set_ylabel("objects placed (multi-step test)")
ax.set_title("Conditional DisCo RL on Flat World (thesis Figure 5.5, right)")
ax.grid(alpha=0.3)
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(args.out + ".png", dpi=110)

cpu = "unknown"
for line in open("/proc/cpuinfo"):
    if line.startswith("model name"):
        cpu = line.split(":", 1)[1].strip()
        break
name = os.path.basename(args.out)
with open(args.out + ".md", "w") as f:
    f.write("# Conditional DisCo RL on Flat World: thesis Figure 5.5 (right)\n\n")
    f.write(f"![objects placed]({name}.png)\n\n")
    f.write(f"- Command: `{args.command}`\n")
    f.write(f"- Machine: {cpu}, {os.cpu_count()} cores; commit {args.commit}\n")
    f.write("- Metric: the multi-step test (subtasks 0..3 in order, 25 steps each, deterministic "
            "policy; HER pursues s_f for all 100 steps): objects within 1 of their place in s_f "
            f"at the end, mean over the evaluation's episodes; chance is {CHANCE:.2f}\n")
    f.write(f"- Per-seed curves and configs: `{name}_<variant>.md` beside this page\n\n")
    f.write("| variant | final score | best score (mean over seeds) | at steps | seeds | thesis Figure 5.5 |\n")
    f.write("|---|---|---|---|---|---|\n")
    for label, mean, se, best, last, n in table:
        f.write(f"| {label} | {mean:.2f} ({se:.2f}) | {best:.2f} | {last} | {n} | {THESIS.get(label, '-')} |\n")
print(f"wrote {args.out}.md and {args.out}.png")

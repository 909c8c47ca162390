#!/usr/bin/env python3
"""The ODAC chapter's Box 2D comparison from merged learning-curve CSVs (written by
plot_learning_curve.py): the hard-test final distance x 100, normalised by the start's
distance to the goal (thesis Table 2.1 normalises it to 1 at the start of training), mean
and min-max over seeds against environment steps (log scale), and the table of final values
(mean and standard error over seeds at the last evaluation) beside the thesis'.
usage: bench/odac_table.py --out PREFIX --commit C --command CMD NAME=CSV [NAME=CSV ...]"""
import argparse
import csv
import math
import os
import statistics
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# Box 2D's start (-3.5, -2) to its goal (3.5, 2).
START_DISTANCE = math.hypot(7.0, 4.0)
# Thesis Table 2.1, 2-D row: mean (standard error) over 4 seeds, distance x 100.
THESIS = {
    "odac": "1.7 (1.2)",
    "odac-fixed-model": "1.2 (.14)",
    "odac-fixed-discount": "1.0 (.24)",
    "odac-fixed-both": "1.3 (.29)",
    "sac": "not in Table 2.1 (Figure 2.4: HER far from the goal)",
    "sac-distance": "not in Table 2.1 (Figure 2.4: slightly faster than ODAC early)",
}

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
    rows = list(csv.DictReader(open(path)))
    per_seed = defaultdict(list)
    for r in rows:
        d = 100.0 * float(r["hard_final_distance"]) / START_DISTANCE
        per_seed[r["seed"]].append((int(r["env_steps"]), d, float(r["hard_success"])))
    # Evaluations land at slightly different steps per seed: bucket by the eval interval.
    buckets = defaultdict(list)
    for points in per_seed.values():
        for step, d, _ in points:
            buckets[round(step / 2500) * 2500].append(d)
    xs = sorted(buckets)
    ax.plot(xs, [statistics.mean(buckets[x]) for x in xs], label=label)
    ax.fill_between(xs, [min(buckets[x]) for x in xs], [max(buckets[x]) for x in xs], alpha=0.15)
    finals = [points[-1][1] for points in per_seed.values()]
    successes = [points[-1][2] for points in per_seed.values()]
    mean = statistics.mean(finals)
    se = statistics.stdev(finals) / math.sqrt(len(finals)) if len(finals) > 1 else float("nan")
    last = min(points[-1][0] for points in per_seed.values())
    table.append((label, mean, se, statistics.mean(successes), last, len(finals)))
ax.set_yscale("log")
ax.set_xlabel("environment steps")
ax.set_ylabel("final distance x 100 (normalised)")
ax.set_title("Box 2D: hard-test final distance, mean and min-max over seeds")
ax.grid(alpha=0.3, which="both")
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
    f.write("# ODAC on Box 2D: thesis Table 2.1 (2-D row) and Figure 2.4\n\n")
    f.write(f"![final distance]({name}.png)\n\n")
    f.write(f"- Command: `{args.command}`\n")
    f.write(f"- Machine: {cpu}, {os.cpu_count()} cores; commit {args.commit}\n")
    f.write("- Metric: distance to the goal after the 100-step episode of the deterministic "
            "policy (environment noise on), x 100 / 8.06 (the start's distance), 20 episodes "
            "per evaluation; the table gives the last evaluation, mean (standard error) over "
            "seeds\n")
    f.write("- Per-seed curves and configs: `box2d_<variant>.md` beside this page\n\n")
    f.write("| variant | final distance x 100 | success (within 0.6) | at steps | seeds | thesis Table 2.1 |\n")
    f.write("|---|---|---|---|---|---|\n")
    for label, mean, se, success, last, n in table:
        f.write(f"| {label} | {mean:.2f} ({se:.2f}) | {success:.2f} | {last} | {n} | {THESIS.get(label, '')} |\n")
print(f"wrote {args.out}.md and {args.out}.png")

#!/usr/bin/env python3
"""The ODAC chapter's comparison from merged learning-curve CSVs (written by
plot_learning_curve.py): the hard-test final distance x 100, normalised by the hard test's
start-to-goal distance (thesis Table 2.1 normalises it to 1 at the start of training), mean
and min-max over seeds against environment steps (log scale), hard-test success, and the
table of final values (mean and standard error over seeds at the last evaluation) beside
the thesis'.
usage: bench/odac_table.py --task box2d|point-u --out PREFIX --commit C --command CMD
       NAME=CSV [NAME=CSV ...]"""

import argparse
import math
import os

import curves as curves_of  # bench/curves.py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# The hard test's straight-line start-to-goal distance: Box 2D from (-3.5, -2) to (3.5, 2);
# the point U-maze between the centres of its start and goal boxes, (-2.25, 7.5) and
# (2.25, 7.5) on either side of the inner wall (envs/mazes/U.toml).
START_DISTANCE = {"box2d": math.hypot(7.0, 4.0), "point-u": 4.5}
TITLE = {"box2d": "Box 2D", "point-u": "the point U-maze"}
# Thesis Table 2.1, 2-D row: mean (standard error) over 4 seeds, distance x 100.
THESIS_BOX2D = {
    "odac": "1.7 (1.2)",
    "odac-fixed-model": "1.2 (.14)",
    "odac-fixed-discount": "1.0 (.24)",
    "odac-fixed-both": "1.3 (.29)",
    "sac": "not in Table 2.1 (Figure 2.4: HER far from the goal)",
    "sac-distance": "not in Table 2.1 (Figure 2.4: slightly faster than ODAC early)",
}

ap = argparse.ArgumentParser()
ap.add_argument("series", nargs="+")
ap.add_argument("--task", required=True, choices=sorted(START_DISTANCE))
ap.add_argument("--out", required=True, help="path prefix of the .png and .md written")
ap.add_argument("--commit", required=True)
ap.add_argument("--command", required=True)
args = ap.parse_args()
start_distance = START_DISTANCE[args.task]
thesis = THESIS_BOX2D if args.task == "box2d" else {}

fig, (ax, ax_success) = plt.subplots(1, 2, figsize=(12, 4.2))
table = []
for item in args.series:
    label, path = item.split("=", 1)
    distance = curves_of.per_seed(
        path, lambda r: 100.0 * float(r["hard_final_distance"]) / start_distance
    )
    success = curves_of.per_seed(path, lambda r: float(r["hard_success"]))
    for axis, curves in [(ax, distance), (ax_success, success)]:
        xs, mean, lo, hi = curves_of.pooled(curves)
        axis.plot(xs, mean, label=label)
        axis.fill_between(xs, lo, hi, alpha=0.15)
    mean, se, last, n = curves_of.final(distance)
    table.append((label, mean, se, curves_of.final(success)[0], last, n))
ax.set_yscale("log")
ax.set_ylabel("final distance x 100 (normalised)")
ax.set_title(f"{TITLE[args.task]}: hard-test final distance")
ax_success.set_ylabel("hard-test success rate")
ax_success.set_title(f"{TITLE[args.task]}: hard-test success")
for axis in (ax, ax_success):
    axis.set_xlabel("environment steps")
    axis.grid(alpha=0.3, which="both")
ax.legend(fontsize=8)
fig.suptitle("mean and min-max over seeds, deterministic policy")
fig.tight_layout()
fig.savefig(args.out + ".png", dpi=110)

name = os.path.basename(args.out)
with open(args.out + ".md", "w") as f:
    title = f"ODAC on {TITLE[args.task]}: thesis Table 2.1 and Figure 2.4"
    curves_of.write_header(f, title, ("final distance", f"{name}.png"), args.command, args.commit)
    f.write(
        "- Metric: the hard test's distance to the goal at the end of each episode of the "
        f"deterministic policy, x 100 / {start_distance:.2f} (the start's distance); the "
        "table gives the last evaluation, mean (standard error) over seeds\n"
    )
    f.write(f"- Per-seed curves and configs: `{name}_<variant>.md` beside this page\n\n")
    f.write(
        "| variant | final distance x 100 | hard-test success | at steps | seeds | thesis Table 2.1 |\n"
    )
    f.write("|---|---|---|---|---|---|\n")
    for label, mean, se, success, last, n in table:
        f.write(
            f"| {label} | {mean:.2f} ({se:.2f}) | {success:.2f} | {last} | {n} | {thesis.get(label, '-')} |\n"
        )
print(f"wrote {args.out}.md and {args.out}.png")

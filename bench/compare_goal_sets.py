#!/usr/bin/env python3
"""RIS Figure 7 on the point mazes: several methods on one maze's increasing-horizon goal
set, from merged learning-curve CSVs (written by plot_learning_curve.py). Left: the
environment steps after which each goal's success (mean over seeds) stays >= 0.9, goals
never solved drawn at the budget as crosses; right: each goal's success at the last
evaluation (mean, min-max over seeds).
usage: bench/compare_goal_sets.py OUT.png TITLE BUCKET NAME=CSV [NAME=CSV ...]"""

import csv
import sys

import goal_sets as goal_set  # bench/goal_sets.py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

if len(sys.argv) < 5:
    raise SystemExit(__doc__)
out, title, bucket, series = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
fig, (ax_steps, ax_final) = plt.subplots(1, 2, figsize=(12, 4))
width = 0.8 / len(series)
budgets = []
for k, item in enumerate(series):
    label, path = item.split("=", 1)
    buckets = goal_set.by_bucket(list(csv.DictReader(open(path))), bucket)
    if not buckets:
        raise SystemExit(f"{path}: no goal-set results (a maze without a goal set?)")
    budget, per_seed = buckets[-1]
    budgets.append(budget)
    solved = goal_set.solved_from(buckets)
    goals = list(range(1, len(solved) + 1))
    line = ax_steps.plot(
        goals, [s if s is not None else float("nan") for s in solved], marker="o", label=label
    )[0]
    unsolved = [g for g, s in zip(goals, solved) if s is None]
    ax_steps.plot(unsolved, [budget] * len(unsolved), "x", color=line.get_color(), markersize=9)
    mean, lo, hi = goal_set.spread_per_goal(per_seed)
    xs = [g - 0.4 + width * (k + 0.5) for g in goals]
    ax_final.bar(
        xs,
        mean,
        width,
        yerr=[lo, hi],
        capsize=2,
        label=f"{label} ({len(per_seed)} seeds, at {budget})",
    )
    print(f"{label}: solved from {solved}; success at {budget}: {[round(m, 2) for m in mean]}")
ax_steps.set_xlabel("goal (1 = closest to the start)")
ax_steps.set_ylabel("environment steps until solved (x: not by the budget)")
ax_steps.grid(alpha=0.3)
ax_steps.legend()
ax_final.set_xlabel("goal (1 = closest to the start)")
same = len(set(budgets)) == 1
ax_final.set_ylabel("success at the last evaluation" + (f" ({budgets[0]} steps)" if same else ""))
ax_final.set_ylim(0, 1.05)
ax_final.grid(alpha=0.3, axis="y")
ax_final.legend()
for ax in (ax_steps, ax_final):
    ax.set_xticks(goals)
fig.suptitle(title)
fig.tight_layout()
fig.savefig(out, dpi=110)
print(f"wrote {out}")

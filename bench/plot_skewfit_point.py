#!/usr/bin/env python3
"""Skew-Fit with a real policy: coverage of the maze (entropy of the stored achieved xy on a
1 x 1 grid, from each run's replay.csv) and success on uniformly drawn goals (eval.csv),
Skew-Fit vs alpha = 0, mean and range over seeds. Writes CSV + PNG + Markdown summary.
   python3 bench/plot_skewfit_point.py --out docs/results --name skewfit_point_u \
       --condition "alpha = -1" bench-runs/a-seed1 ... --condition "alpha = 0" ..."""

import argparse
import csv
import os
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--out", required=True)
ap.add_argument("--name", required=True)
ap.add_argument("--command", required=True)
ap.add_argument("--commit", required=True)
ap.add_argument("--machine", default="")
ap.add_argument("--bucket", type=int, default=2500, help="env steps per curve point")
ap.add_argument(
    "--condition",
    nargs="+",
    action="append",
    required=True,
    help="a label followed by its run directories",
)
args = ap.parse_args()

rows = []
for label, *runs in args.condition:
    for run in runs:
        for r in csv.DictReader(open(os.path.join(run, "replay.csv"))):
            ceiling = float(r["coverage_uniform"])
            steps = int(r["inserted_transitions"])
            for kind, column in [
                ("coverage", "coverage_entropy"),
                ("goal_entropy", "goal_entropy"),
            ]:
                if r.get(column):
                    rows.append(
                        {
                            "condition": label,
                            "run": os.path.basename(run),
                            "kind": kind,
                            "env_steps": steps,
                            "value": float(r[column]),
                        }
                    )
        for r in csv.DictReader(open(os.path.join(run, "eval.csv"))):
            for metric in ["train_goal_success", "hard_success"]:
                rows.append(
                    {
                        "condition": label,
                        "run": os.path.basename(run),
                        "kind": metric,
                        "env_steps": int(r["env_steps"]),
                        "value": float(r[metric]),
                    }
                )
with open(os.path.join(args.out, f"{args.name}.csv"), "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=["condition", "run", "kind", "env_steps", "value"])
    w.writeheader()
    w.writerows(rows)


def curve(label, kind):
    """Per bucket of env steps: the mean over runs of each run's last value in the bucket."""
    per_run = defaultdict(dict)
    for r in rows:
        if r["condition"] == label and r["kind"] == kind:
            b = round(r["env_steps"] / args.bucket) * args.bucket
            per_run[r["run"]][b] = r["value"]
    buckets = sorted(set.intersection(*(set(v) for v in per_run.values())))
    vals = [[per_run[run][b] for run in per_run] for b in buckets]
    return buckets, vals, per_run


fig, axes = plt.subplots(1, 4, figsize=(20, 4.2))
titles = {
    "coverage": "coverage: entropy of stored xy on a 1 x 1 grid (nats)",
    "goal_entropy": "entropy of the exploration goals on that grid",
    "train_goal_success": "success on uniform goals (deterministic policy)",
    "hard_success": "success on the hard test",
}
summary = []
for label, *_ in args.condition:
    for ax, kind in zip(axes, titles):
        if not any(r["condition"] == label and r["kind"] == kind for r in rows):
            continue
        b, vals, per_run = curve(label, kind)
        mean = [sum(v) / len(v) for v in vals]
        line = ax.plot(b, mean, label=label)[0]
        ax.fill_between(
            b, [min(v) for v in vals], [max(v) for v in vals], color=line.get_color(), alpha=0.2
        )
        last = [per_run[r][b[-1]] for r in sorted(per_run)]
        summary.append((label, kind, b[-1], last))
axes[0].axhline(ceiling, color="k", ls="--", lw=1, label="uniform goals")
for ax, kind in zip(axes, titles):
    ax.set_title(titles[kind], fontsize=10)
    ax.set_xlabel("environment steps")
    ax.grid(alpha=0.3)
axes[0].legend()
fig.suptitle(
    "Skew-Fit exploration, SAC + HER, point U-maze, fixed start (mean and range over seeds)"
)
fig.tight_layout()
fig.savefig(os.path.join(args.out, f"{args.name}.png"), dpi=110)

print("# Skew-Fit with a real policy: point U-maze\n")
print(f"Command: `{args.command}` at commit `{args.commit}`, on {args.machine}.\n")
print(f"Plot: `{args.name}.png`; every point in `{args.name}.csv`.\n")
print(f"Coverage of uniformly drawn goals on the same grid (the ceiling): {ceiling:.2f} nats.\n")
print("| condition | metric | at env steps | per seed | mean |")
print("|---|---|---|---|---|")
for label, kind, at, last in summary:
    print(
        f"| {label} | {kind} | {at} | {', '.join(f'{v:.2f}' for v in last)} | {sum(last) / len(last):.2f} |"
    )

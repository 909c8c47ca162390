#!/usr/bin/env python3
"""The table and plot of bench/peer_pointmaze.sh: per seed, the env steps and the wall-clock
time (from the run's launch to the evaluation that counts) at which each side solved
PointMaze_UMaze-v3 (success >= 0.9 at that and every later evaluation, bench/solved_at.py's
rule), the first evaluation >= 0.9, the final success and env+train steps/s (env steps of the
last evaluation over its wall-clock time).
usage: bench/peer_table.py --commit C --command CMD --seeds S [S ...] [--runs DIR] [--out PREFIX]"""

import argparse
import csv
import os
import statistics

import curves  # bench/curves.py
import matplotlib
from solved_at import solved_from

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

SIDES = {
    "this cluster": ("peer-cluster-seed{}", "hard_success"),
    "stable-baselines3": ("peer-sb3-seed{}", "success"),
}


def load(runs, pattern, column, seed):
    """[(env_steps, seconds since launch, success)] of one run."""
    folder = os.path.join(runs, pattern.format(seed))
    with open(os.path.join(folder, "start_unix")) as f:
        start = float(f.read())
    with open(os.path.join(folder, "eval.csv")) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise SystemExit(f"{folder}/eval.csv has no evaluations")
    return [(int(r["env_steps"]), float(r["unix_s"]) - start, float(r[column])) for r in rows]


def summary(points):
    solved = solved_from([(s, v) for s, _, v in points])
    at = {s: t for s, t, _ in points}
    first = next(((s, t) for s, t, v in points if v >= 0.9), None)
    steps, seconds, success = points[-1]
    return {
        "solved_steps": solved,
        "solved_s": at[solved] if solved is not None else None,
        "first": first,
        "final": success,
        "steps_per_s": steps / seconds,
        "last_steps": steps,
    }


def fmt_solved(s):
    if s["solved_steps"] is None:
        return f"not within {s['last_steps'] / 1000:.0f}k"
    return f"{s['solved_steps'] / 1000:.0f}k steps, {s['solved_s'] / 60:.1f} min"


def mean_of(values):
    values = [v for v in values if v is not None]
    return statistics.mean(values) if values else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--commit", required=True)
    ap.add_argument("--command", required=True)
    ap.add_argument("--seeds", nargs="+", required=True)
    ap.add_argument("--runs", default="bench-runs")
    ap.add_argument("--out", default="docs/results/peer_pointmaze")
    args = ap.parse_args()
    data = {
        side: {seed: load(args.runs, pattern, column, seed) for seed in args.seeds}
        for side, (pattern, column) in SIDES.items()
    }
    stats = {side: {seed: summary(p) for seed, p in runs.items()} for side, runs in data.items()}

    with open(args.out + ".csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["side", "seed", "env_steps", "wall_s", "success"])
        for side, runs in data.items():
            for seed, points in runs.items():
                for steps, seconds, success in points:
                    w.writerow([side, seed, steps, f"{seconds:.1f}", f"{success:.4f}"])

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for (side, runs), colour in zip(data.items(), ["tab:blue", "tab:orange"]):
        for i, points in enumerate(runs.values()):
            label = side if i == 0 else None
            axes[0].plot([p[0] for p in points], [p[2] for p in points], color=colour, label=label)
            axes[1].plot([p[1] / 60 for p in points], [p[2] for p in points], color=colour)
    axes[0].set_xlabel("environment steps")
    axes[1].set_xlabel("wall-clock minutes from launch")
    axes[0].set_ylabel("success rate (the environment's own tasks)")
    for ax in axes:
        ax.axhline(0.9, color="grey", lw=0.5, ls="--")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle(f"SAC + HER on PointMaze_UMaze-v3 (seeds {' '.join(args.seeds)}, one line each)")
    fig.tight_layout()
    fig.savefig(args.out + ".png", dpi=110)

    name = os.path.basename(args.out)
    with open(args.out + ".md", "w") as f:
        curves.write_header(
            f,
            "This cluster vs stable-baselines3 on PointMaze_UMaze-v3 (SAC + HER)",
            ("success rate against steps and time", name + ".png"),
            args.command,
            args.commit,
        )
        with open(
            os.path.join(args.runs, SIDES["stable-baselines3"][0].format(args.seeds[0]), "done")
        ) as d:
            f.write(f"- Peer: {d.read().strip()}\n")
        f.write(
            "- Both: gymnasium-robotics `PointMaze_UMaze-v3` (MuJoCo), SAC + HER, batch 256, "
            "[256, 256], one update per environment step, 1000 random steps first, episodes "
            "of 300 steps that end at success; every 5000 env steps 20 deterministic episodes "
            "on the environment's own tasks (`reset` draws start and goal) and success test "
            "(within 0.45 of the goal)\n"
            "- This cluster: `deploy/configs/gym-pointmaze-u-sac.toml`, one Python actor "
            "(`python -m gcrl.actor`) and a Python eval actor, replay server and learner as "
            "processes, the default `[learner] threads`; HER future 0.8; its SAC defaults "
            "otherwise (Adam 1e-3, temperature tuned from 0.1, Polyak 0.005)\n"
            "- stable-baselines3: `bench/sb3_pointmaze.py`, HerReplayBuffer future with 4 "
            "goals (0.8 relabelled), torch on 1 thread, its evaluation in the training "
            "process; its SAC defaults otherwise (Adam 3e-4, temperature tuned from 1.0, "
            "Polyak 0.005)\n"
            "- Wall-clock from the run's launch to the end of the evaluation that counts; "
            "env+train steps/s = the last evaluation's env steps over its wall-clock time\n\n"
        )
        f.write("Solved (success >= 0.9 at that and every later evaluation), per seed:\n\n")
        f.write("| | " + " | ".join(f"seed {s}" for s in args.seeds) + " | mean |\n")
        f.write("|---|" + "---|" * (len(args.seeds) + 1) + "\n")
        for side, per in stats.items():
            cells = [fmt_solved(per[s]) for s in args.seeds]
            ms = mean_of([per[s]["solved_steps"] for s in args.seeds])
            mt = mean_of([per[s]["solved_s"] for s in args.seeds])
            n = sum(per[s]["solved_steps"] is not None for s in args.seeds)
            mean = f"{ms / 1000:.0f}k steps, {mt / 60:.1f} min ({n} solved)" if ms else "-"
            f.write(f"| {side} | " + " | ".join(cells) + f" | {mean} |\n")
        f.write("\n| | first >= 0.9 (steps, min) | final success | env+train steps/s |\n")
        f.write("|---|---|---|---|\n")
        for side, per in stats.items():
            firsts = ", ".join(
                f"{p['first'][0] / 1000:.0f}k / {p['first'][1] / 60:.1f}" if p["first"] else "never"
                for p in per.values()
            )
            finals = ", ".join(f"{p['final']:.2f}" for p in per.values())
            rate = statistics.mean(p["steps_per_s"] for p in per.values())
            f.write(f"| {side} | {firsts} | {finals} | {rate:.1f} |\n")
        ours = statistics.mean(p["steps_per_s"] for p in stats["this cluster"].values())
        peer = statistics.mean(p["steps_per_s"] for p in stats["stable-baselines3"].values())
        f.write(f"\nThroughput ratio (mean env+train steps/s): **{ours / peer:.2f}x**.\n")
    print(f"wrote {args.out}.md, {args.out}.csv, {args.out}.png")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Merges the eval.csv of several runs (one per seed) into one CSV, plots success on the
hard test configuration and on random training goals against environment steps (mean and
min-max band over seeds), and writes a Markdown summary with the machine and the command.
Where the maze has an increasing-horizon goal set (S, omega: RIS Figure 7), a third panel
shows each goal's success at the last evaluation, and the summary lists it per goal."""

import argparse
import csv
import os
import platform
import statistics

import goal_sets as goal_set  # bench/goal_sets.py
import matplotlib
from curves import bucketed_rows  # bench/curves.py

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot(rows, interval, title, png_path):
    """The page's figure from merged learning-curve rows (`seed` an int, the other fields as
    read from the CSV), evaluations bucketed at `interval` steps, one per seed and bucket
    (`curves.bucketed`): success and final distance against environment steps (mean and
    min-max band over seeds), and the goal set's success at the end where the maze has one."""
    by_metric = {}
    for metric in ["hard_success", "train_goal_success", "hard_final_distance"]:
        by_metric[metric] = list(
            bucketed_rows(rows, interval, lambda r, m=metric: float(r[m])).items()
        )

    goal_sets = goal_set.by_bucket(rows, interval)
    final_goal_set = goal_set.last_per_seed(rows)

    fig, axes = plt.subplots(1, 3 if goal_sets else 2, figsize=(16 if goal_sets else 11, 4))
    if goal_sets:
        step, per_seed = final_goal_set
        goals = range(1, len(per_seed[0]) + 1)
        mean, lo, hi = goal_set.spread_per_goal(per_seed)
        axes[2].bar(goals, mean, yerr=[lo, hi], capsize=3)
        axes[2].set_xticks(list(goals))
        axes[2].set_ylim(0, 1.05)
        axes[2].set_xlabel("goal of the increasing-horizon set (1 = closest)")
        axes[2].set_ylabel("success rate")
        axes[2].set_title(f"goal set at the end ({len(per_seed)} seeds, min-max)")
        axes[2].grid(alpha=0.3, axis="y")
    for ax, metrics, ylabel in [
        (
            axes[0],
            [
                ("hard_success", "hard test (start/goal boxes)"),
                ("train_goal_success", "random training goals"),
            ],
            "success rate",
        ),
        (axes[1], [("hard_final_distance", "hard test")], "final distance to goal"),
    ]:
        for metric, label in metrics:
            xs = [x for x, _ in by_metric[metric]]
            mean = [statistics.mean(v) for _, v in by_metric[metric]]
            lo = [min(v) for _, v in by_metric[metric]]
            hi = [max(v) for _, v in by_metric[metric]]
            ax.plot(xs, mean, label=label)
            ax.fill_between(xs, lo, hi, alpha=0.2)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend()
    seeds = sorted({r["seed"] for r in rows})
    fig.suptitle(f"{title}: mean and min-max over seeds {seeds}, deterministic policy")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+", help="run directories holding eval.csv and config.toml")
    ap.add_argument("--name", required=True)
    ap.add_argument("--title", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--command", required=True)
    ap.add_argument(
        "--commit",
        required=True,
        help="the code of this invocation: a run without its own `commit` file (written "
        "by bench/learning_curve.sh when the run ends) is labelled with it",
    )
    args = ap.parse_args()

    rows = []
    interval = None
    seed_of = {}
    for run in args.runs:
        seed = None
        for line in open(os.path.join(run, "config.toml")):
            key = line.split("=")[0].strip()
            if key == "seed" and seed is None:
                seed = int(line.split("=")[1])
            if key == "interval_env_steps":
                interval = int(line.split("=")[1])
        seed_of[run] = seed
        with open(os.path.join(run, "eval.csv")) as f:
            for r in csv.DictReader(f):
                rows.append({"seed": seed, **r})
    if not rows:
        raise SystemExit("no evaluation rows found")

    fields = [
        "seed",
        "env_steps",
        "weight_version",
        "hard_success",
        "hard_final_distance",
        "train_goal_success",
        "train_goal_final_distance",
        "episodes",
        "goal_set_success",
        "hard_score",
        "train_goal_score",
        "hard_subtask_success",
        "hard_segment_success",
    ]
    csv_path = os.path.join(args.out, f"{args.name}.csv")
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)

    # Evaluations happen at (about) multiples of the eval interval: bucket by that.
    interval = interval or min(int(r["env_steps"]) for r in rows)
    png_path = os.path.join(args.out, f"{args.name}.png")
    plot(rows, interval, args.title, png_path)
    goal_sets = goal_set.by_bucket(rows, interval)
    final_goal_set = goal_set.last_per_seed(rows)
    seeds = sorted({r["seed"] for r in rows})

    def final(metric):
        """The mean over seeds of each seed's last evaluation, the earliest of those evaluations'
        steps and the number of seeds. (The last bucket can miss a seed whose eval actor fell
        behind.)"""
        last = {r["seed"]: (int(r["env_steps"]), float(r[metric])) for r in rows}
        return (
            min(x for x, _ in last.values()),
            statistics.mean(v for _, v in last.values()),
            len(last),
        )

    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass

    def made_with(run, what, default):
        try:
            with open(os.path.join(run, what)) as f:
                return f.read().strip() or default
        except OSError:
            return default

    def label_per_seed(what, default):
        """One label if every seed shares it, else each seed's (kept seeds may be older)."""
        labels = [(seed_of[run], made_with(run, what, default)) for run in args.runs]
        if len({label for _, label in labels}) == 1:
            return labels[0][1]
        return "; ".join(f"seed {s}: {label}" for s, label in labels)

    commit = label_per_seed("commit", args.commit)
    cpu = label_per_seed("cpu", cpu)
    x, hard, n = final("hard_success")
    _, train, _ = final("train_goal_success")
    with open(os.path.join(args.out, f"{args.name}.md"), "w") as f:
        f.write(f"# {args.title}\n\n")
        f.write(f"![learning curve]({args.name}.png)\n\n")
        f.write(f"- Command: `{args.command}`\n")
        f.write(
            f"- Machine: {cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; commit {commit}\n"
        )
        f.write(
            f"- Seeds: {seeds}; evaluation: deterministic policy (tanh of the mean), episodes per point in `{args.name}.csv`\n"
        )
        f.write(
            f"- At the end (each seed's last evaluation, at {x} environment steps or later; mean over {n} seeds): "
            f"hard-test success {hard:.2f}, training-goal success {train:.2f}\n"
        )
        if goal_sets:
            step, per_seed = final_goal_set
            final_goals = ", ".join(f"{m:.2f}" for m in goal_set.mean_per_goal(per_seed))
            solved = [
                "-" if at is None else f"{at / 1000:g}k" for at in goal_set.solved_from(goal_sets)
            ]
            f.write(
                f"- Increasing-horizon goal set (goal 1 closest to the start): success at the end "
                f"(each seed's last evaluation, at {step} steps or later), mean over {len(per_seed)} seeds, per goal: {final_goals}; solved (mean >= 0.9 from then on) "
                f"from: {', '.join(solved)} steps\n"
            )
    print(
        f"wrote {csv_path}, {png_path}; final hard success {hard:.2f}, train-goal success {train:.2f} at {x} steps"
    )


if __name__ == "__main__":
    main()

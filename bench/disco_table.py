#!/usr/bin/env python3
"""DisCo RL's comparisons on Flat World from merged learning-curve CSVs (written by
plot_learning_curve.py): the hard test's score against environment steps, mean and min-max
over seeds, and the table of final scores (mean and standard error over seeds at the last
evaluation). `subtasks` is thesis Figure 5.5 (right; the score counts the objects within 1
of their final places, 0..4), `single` Figure 5.4's setting (1 when object 0 ends within 1
of the target), `one_object` the same task in a world of one object (the DisCo authors'
single-object world), `two_objects` the conditional task in a world of two objects,
`two_objects_normalised` and `subtasks_normalised` those with the rewards normalised
(THESIS_NAME says which thesis variant each is). Single-object tasks also get each seed's "solved from"
(the rule of bench/solved_at.py, on the score); multi-object tasks the rate of each
subtask and of all objects placed over the last 25k steps.
usage: bench/disco_table.py --task TASK --out PREFIX --commit C --command CMD
       NAME=CSV [NAME=CSV ...]"""

import argparse
import math
import os
import statistics

import curves as curves_of  # bench/curves.py
import matplotlib
from solved_at import solved_from  # bench/solved_at.py

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# What the thesis reports (5 seeds), in words: its figures give curves only.
THESIS = {
    "subtasks": {  # Figure 5.5, right
        "disco": "highest: most objects placed",
        "disco-mean-only": "below DisCo (relabelling both matters)",
        "disco-covariance-only": "lowest of the DisCo variants (the mean matters most)",
        "her": "well below DisCo",
    },
    "single": {  # Figure 5.4 (Flat World with a 4-mode GMM there; a Gaussian here)
        "disco": "close to SAC with the oracle reward",
        "her": "not in Figure 5.4 (the GCRL baseline of appendix E.1.3)",
        "sac": "the oracle: DisCo's final performance is similar",
    },
}
THESIS["one_object"] = THESIS["single"]
THESIS["two_objects"] = THESIS["subtasks"]
THESIS["two_objects_normalised"] = THESIS["subtasks"]
THESIS["subtasks_normalised"] = THESIS["subtasks"]
# The thesis' variant each normalised one is (run names must stay short: `-norm`).
THESIS_NAME = {
    "disco-normalised": "disco",
    "disco-mean-only-norm": "disco-mean-only",
    "disco-cov-only-norm": "disco-covariance-only",
    "her-normalised": "her",
}
# A uniformly random place is within 1 of a given point with probability pi / 64 (the square
# is 8 x 8): the untrained score, per object.
OBJECTS = {
    "subtasks": 4,
    "single": 1,
    "one_object": 1,
    "two_objects": 2,
    "two_objects_normalised": 2,
    "subtasks_normalised": 4,
}
# The window of the per-subtask rates: the evaluations of the last this many steps.
LAST_STEPS = 25000
TITLE = {
    "subtasks": (
        "Conditional DisCo RL on Flat World (thesis Figure 5.5, right)",
        "objects placed (multi-step test)",
    ),
    "single": (
        "DisCo RL with one distribution on Flat World (thesis Figure 5.4's setting)",
        "object 0 at the target (rate)",
    ),
    "two_objects": (
        "Conditional DisCo RL on a two-object Flat World (Figure 5.5's task, 2 objects)",
        "objects placed (multi-step test)",
    ),
    "two_objects_normalised": (
        "Conditional DisCo RL, two-object Flat World, rewards normalised (Figure 5.5's shape)",
        "objects placed (multi-step test)",
    ),
    "subtasks_normalised": (
        "Conditional DisCo RL on Flat World, rewards normalised (thesis Figure 5.5, right)",
        "objects placed (multi-step test)",
    ),
    "one_object": (
        "DisCo RL with one distribution on a one-object Flat World (Figure 5.4's setting)",
        "object at the target (rate)",
    ),
}


def rates(field):
    """A ';'-joined list of rates (empty where the CSV has none)."""
    return [float(v) for v in (field or "").split(";") if v]


# The per-subtask columns: at the episode's end, at the end of the subtask's own segment.
SUBTASK_COLUMNS = ("hard_subtask_success", "hard_segment_success")


def late_rates(path):
    """Per subtask at the end, per subtask at its segment's end, all objects placed: means
    over each seed's evaluations of its last LAST_STEPS steps, then over the seeds that have
    them (a CSV without a column has none of it)."""
    per_seed = curves_of.per_seed(
        path,
        lambda r: [rates(r.get(c)) for c in SUBTASK_COLUMNS] + [[float(r["hard_success"])]],
    )

    def columnwise(lists):  # element-wise means of equally long lists; [] if none
        lists = [values for values in lists if values]
        return [statistics.mean(c) for c in zip(*lists)] if lists else []

    seeds = []
    for rows in per_seed.values():
        end = max(step for step, _ in rows)
        late = [parts for step, parts in rows if step > end - LAST_STEPS]
        seeds.append([columnwise(part) for part in zip(*late)])
    return [columnwise(part) for part in zip(*seeds)]


def plot_subtasks(series, out):
    """One panel per variant with subtasks: each subtask's rate at the end (solid) and at
    its segment's end (dashed), mean over seeds. Returns the image's name, or None."""
    panels = []
    for label, path in series:
        lines = []
        for kind, column in zip(("at the end", "at its segment's end"), SUBTASK_COLUMNS):
            # Per seed, the evaluations that have the column (a CSV may have none).
            per_seed = curves_of.per_seed(path, lambda r, column=column: rates(r.get(column)))
            per_seed = {
                seed: [(x, v) for x, v in points if v]
                for seed, points in per_seed.items()
                if any(v for _, v in points)
            }
            n = max((len(v) for points in per_seed.values() for _, v in points), default=0)
            for i in range(n):
                curves = {seed: [(x, v[i]) for x, v in points] for seed, points in per_seed.items()}
                xs, mean, _, _ = curves_of.pooled(curves)
                lines.append((i, kind, xs, mean, len(curves)))
        if lines:
            panels.append((label, lines))
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
    for ax, (label, lines) in zip(axes[0], panels):
        for i, kind, xs, mean, seeds in lines:
            style = "-" if kind == "at the end" else "--"
            ax.plot(xs, mean, style, color=f"C{i}", label=f"object {i}, {kind} ({seeds} seeds)")
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("environment steps")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("rate placed (multi-step test)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out + "_subtasks.png", dpi=100)
    return os.path.basename(out) + "_subtasks.png"


def joined(values):
    return " / ".join(f"{v:.2f}" for v in values) or "-"


ap = argparse.ArgumentParser()
ap.add_argument("series", nargs="+")
ap.add_argument("--task", required=True, choices=sorted(OBJECTS))
ap.add_argument("--out", required=True, help="path prefix of the .png and .md written")
ap.add_argument("--commit", required=True)
ap.add_argument("--command", required=True)
args = ap.parse_args()
chance = OBJECTS[args.task] * math.pi / 64
title, ylabel = TITLE[args.task]

fig, ax = plt.subplots(figsize=(7, 4.2))
table = []
for item in args.series:
    label, path = item.split("=", 1)
    curves = curves_of.per_seed(path, lambda r: float(r["hard_score"]))
    xs, mean, lo, hi = curves_of.pooled(curves)
    ax.plot(xs, mean, label=label)
    ax.fill_between(xs, lo, hi, alpha=0.15)
    best = statistics.mean(max(v for _, v in points) for points in curves.values())
    solved = [solved_from(curves[seed]) for seed in sorted(curves)]
    table.append((label, *curves_of.final(curves), best, solved, late_rates(path)))
ax.axhline(chance, color="gray", linestyle=":", label="untrained (chance)")
ax.axhline(OBJECTS[args.task], color="gray", linestyle="--", label="optimal")
ax.set_xlabel("environment steps")
ax.set_ylabel(ylabel)
ax.set_title(title, fontsize=10)
ax.grid(alpha=0.3)
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(args.out + ".png", dpi=110)
subtasks_image = plot_subtasks([item.split("=", 1) for item in args.series], args.out)

name = os.path.basename(args.out)
with open(args.out + ".md", "w") as f:
    curves_of.write_header(f, title, ("score", f"{name}.png"), args.command, args.commit)
    objects = OBJECTS[args.task]
    if objects > 1:
        f.write(
            f"- Metric: the multi-step test (subtasks 0..{objects - 1} in order, "
            f"{100 // objects} steps each, deterministic policy; HER pursues s_f for all 100 "
            "steps): objects within 1 of their place in s_f at the end, mean over the "
            f"evaluation's episodes; chance is {chance:.2f}\n"
        )
    else:
        f.write(
            "- Metric: whether object 0 ends the 100 steps within 1 of the target (2, 2), "
            "deterministic policy, mean over the evaluation's episodes; chance is "
            f"{chance:.2f}\n"
        )
    pages = ", ".join(
        f"`{os.path.basename(path).removesuffix('.csv')}.md`"
        for path in (item.split("=", 1)[1] for item in args.series)
    )
    f.write(f"- Per-seed curves and configs: {pages} beside this page\n\n")
    single = OBJECTS[args.task] == 1
    if single:
        extra_head = " solved from (per seed) |"
    else:
        last = f"last {LAST_STEPS // 1000}k steps"
        extra_head = (
            f" per subtask at the end, {last} | per subtask at its segment's end, {last} |"
            f" all placed, {last} |"
        )
    f.write(
        "| variant | final score | best score (mean over seeds) | at steps | seeds |"
        f"{extra_head} thesis |\n"
    )
    f.write("|---|---|---|---|---|---|" + ("---|" if single else "---|---|---|") + "\n")
    for label, mean, se, last, n, best, solved, late in table:
        thesis = THESIS[args.task].get(THESIS_NAME.get(label, label), "-")
        cells = [label, f"{mean:.2f} ({se:.2f})", f"{best:.2f}", str(last), str(n)]
        if single:
            cells.append(" / ".join("not" if s is None else f"{s / 1000:.1f}k" for s in solved))
        else:
            # HER pursues s_f for the whole episode: no subtasks ("-").
            at_end, at_segment_end, (all_placed,) = late
            cells += [joined(at_end), joined(at_segment_end), f"{all_placed:.2f}"]
        f.write("| " + " | ".join(cells + [thesis]) + " |\n")
    if subtasks_image:
        f.write(
            "\nEach subtask's rate at the episode's end (solid) and when its own segment ended "
            f"(dashed), mean over seeds:\n\n![per subtask]({subtasks_image})\n"
        )
print(f"wrote {args.out}.md and {args.out}.png")

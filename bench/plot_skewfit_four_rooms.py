"""Plots the four-rooms Skew-Fit experiment (entropy of visited states per iteration, mean and
range over seeds, per alpha) and prints a markdown summary.
   python3 bench/plot_skewfit_four_rooms.py RESULTS.csv OUT.png --command ... --commit ..."""

import argparse
import csv
import math
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

FREE_CELLS = 104  # envs::four_rooms: the 11 x 11 layout's free cells

p = argparse.ArgumentParser()
p.add_argument("csv")
p.add_argument("png")
p.add_argument("--command", default="")
p.add_argument("--commit", default="")
p.add_argument("--machine", default="")
p.add_argument("--seconds", type=int, default=0)
a = p.parse_args()

runs = defaultdict(lambda: defaultdict(dict))  # alpha -> seed -> iteration -> row
for row in csv.DictReader(open(a.csv)):
    runs[float(row["alpha"])][row["seed"]][int(row["iteration"])] = row

ceiling = math.log(FREE_CELLS)
fig, axes = plt.subplots(1, 2, figsize=(11, 4))
summary = []
for alpha in sorted(runs, reverse=True):
    seeds = runs[alpha]
    its = sorted(set.intersection(*(set(s) for s in seeds.values())))
    for ax, key in zip(axes, ["visited_entropy", "buffer_entropy"]):
        vals = [[float(seeds[s][i][key]) for s in seeds] for i in its]
        mean = [sum(v) / len(v) for v in vals]
        line = ax.plot(its, mean, label=f"alpha = {alpha:g}")[0]
        ax.fill_between(
            its, [min(v) for v in vals], [max(v) for v in vals], color=line.get_color(), alpha=0.2
        )
    last = [float(seeds[s][its[-1]]["visited_entropy"]) for s in seeds]
    buffer_last = [float(seeds[s][its[-1]]["buffer_entropy"]) for s in seeds]
    secs = [float(r["seconds"]) for s in seeds.values() for r in s.values()]
    summary.append((alpha, len(seeds), its[-1], last, buffer_last, sum(secs) / len(secs)))
for ax, title in zip(axes, ["states visited in the iteration", "all states visited so far"]):
    ax.axhline(ceiling, color="k", ls="--", lw=1, label=f"ln {FREE_CELLS} (uniform)")
    ax.set_xlabel("iteration (1000 rollouts, then the VAE is refit)")
    ax.set_ylabel("entropy on the 11 x 11 grid (nats)")
    ax.set_title(title)
    ax.set_ylim(0, 5)
    ax.grid(alpha=0.3)
axes[0].legend(loc="lower right")
fig.suptitle("Skew-Fit, four rooms, near-perfect policy (mean and range over seeds)")
fig.tight_layout()
fig.savefig(a.png, dpi=110)

print("# Skew-Fit: four-rooms oracle experiment\n")
print(f"Command: `{a.command}` at commit `{a.commit}`, on {a.machine}; {a.seconds} s in all.\n")
print(f"Entropy ceiling ln {FREE_CELLS} = {ceiling:.3f} nats. Plot: `{a.png.split('/')[-1]}`.\n")
print(
    "| alpha | seeds | last iteration | visited-state entropy (per seed) | all-states entropy (per seed) | s per iteration |"
)
print("|---|---|---|---|---|---|")
for alpha, n, it, last, buf, sec in summary:

    def fmt(v):
        return ", ".join(f"{x:.2f}" for x in v)

    print(f"| {alpha:g} | {n} | {it} | {fmt(last)} | {fmt(buf)} | {sec:.1f} |")

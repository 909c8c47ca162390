"""Helpers of the benchmark scripts: the machine's CPU name, and per-seed learning curves
from a merged learning-curve CSV (written by plot_learning_curve.py) pooled over seeds."""

import csv
import math
import os
import statistics
from collections import defaultdict


def cpu_name():
    """The CPU's model name from /proc/cpuinfo ("unknown" where it cannot be read)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def per_seed(path, value):
    """{seed: [(env_steps, value(row)), ...]} in file order."""
    curves = defaultdict(list)
    with open(path) as f:
        for r in csv.DictReader(f):
            curves[r["seed"]].append((int(r["env_steps"]), value(r)))
    return curves


def bucketed(points, interval):
    """{bucket: [one value per seed]}, sorted by bucket, from (seed, env_steps, value) in
    each seed's order. Evaluations land near multiples of `interval`, at slightly different
    steps per seed; an eval actor that fell behind can put two of one seed's evaluations in
    one bucket, and then the later one counts."""
    buckets = defaultdict(dict)
    for seed, steps, v in points:
        buckets[round(steps / interval) * interval][seed] = v
    return {b: list(per_seed.values()) for b, per_seed in sorted(buckets.items())}


def bucketed_rows(rows, interval, value):
    """`bucketed` over learning-curve CSV rows, `value(row)` each."""
    return bucketed(((r["seed"], int(r["env_steps"]), value(r)) for r in rows), interval)


def pooled(curves, interval=2500):
    """The seeds' curves in buckets of `interval` steps (see `bucketed`), as (steps, mean,
    min, max) lists over the seeds' values in each."""
    points = ((seed, steps, v) for seed, pts in curves.items() for steps, v in pts)
    buckets = bucketed(points, interval)
    xs = list(buckets)
    return (
        xs,
        [statistics.mean(buckets[x]) for x in xs],
        [min(buckets[x]) for x in xs],
        [max(buckets[x]) for x in xs],
    )


def final(curves):
    """Mean and standard error over seeds of each seed's last value, the smallest last step
    and the number of seeds."""
    finals = [points[-1][1] for points in curves.values()]
    se = statistics.stdev(finals) / math.sqrt(len(finals)) if len(finals) > 1 else float("nan")
    last = min(points[-1][0] for points in curves.values())
    return statistics.mean(finals), se, last, len(finals)


def write_header(f, title, image, command, commit):
    """A result page's opening: its title, its plot, the command and the machine."""
    f.write(f"# {title}\n\n")
    f.write(f"![{image[0]}]({image[1]})\n\n")
    f.write(f"- Command: `{command}`\n")
    f.write(f"- Machine: {cpu_name()}, {os.cpu_count()} cores; commit {commit}\n")

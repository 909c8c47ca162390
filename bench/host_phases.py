"""Summarises bench/host_phases.sh's traces: per trace the 256^3 product's rate per 100 ms
window, its spread, and how much of the time it runs in a slow phase (a window below 3/4 of
the trace set's 95th percentile); writes PREFIX.csv, PREFIX.md and PREFIX.png.

    python3 bench/host_phases.py TRACE_DIR PREFIX COMMIT CPU SECONDS
"""

import csv
import os
import statistics
import sys

TRACES = [
    ("core0_alone", "core 0 alone"),
    ("core1_alone", "core 1 alone"),
    ("core0_both", "core 0, both cores busy"),
    ("core1_both", "core 1, both cores busy"),
]


def load(path):
    with open(path) as f:
        return [(float(r["t_s"]), float(r["gflops"])) for r in csv.DictReader(f)]


def slow_runs(rates, threshold):
    """Lengths (in windows) of the maximal runs of slow windows."""
    runs, n = [], 0
    for r in rates:
        if r < threshold:
            n += 1
        elif n:
            runs.append(n)
            n = 0
    if n:
        runs.append(n)
    return runs


def main():
    trace_dir, prefix, commit, cpu, seconds = sys.argv[1:6]
    traces = {k: load(os.path.join(trace_dir, k + ".csv")) for k, _ in TRACES}
    every = sorted(r for t in traces.values() for _, r in t)
    fast = every[int(0.95 * (len(every) - 1))]
    threshold = 0.75 * fast
    with open(prefix + ".csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["trace", "t_s", "gflops"])
        for k, t in traces.items():
            w.writerows((k, s, r) for s, r in t)
    rows = []
    for k, label in TRACES:
        rates = [r for _, r in traces[k]]
        q = statistics.quantiles(rates, n=10)
        runs = slow_runs(rates, threshold)
        slow = sum(runs) / len(rates)
        longest = max(runs, default=0) / 10
        rows.append(
            f"| {label} | {statistics.median(rates):.1f} | {q[0]:.1f} | {q[-1]:.1f} "
            f"| {100 * slow:.0f}% | {len(runs)} | {longest:.1f} s |"
        )
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(TRACES), 1, figsize=(9, 8), sharex=True, sharey=True)
    for ax, (k, label) in zip(axes, TRACES):
        t = traces[k]
        ax.plot([s for s, _ in t], [r for _, r in t], lw=0.8)
        ax.axhline(threshold, color="grey", ls="--", lw=0.8)
        ax.set_title(label, fontsize=9)
        ax.set_ylabel("GFLOP/s")
        ax.set_ylim(bottom=0)
    axes[-1].set_xlabel("seconds (100 ms windows)")
    fig.suptitle(f"256 x 256 x 256 product, one thread per core: {cpu}", fontsize=10)
    fig.tight_layout()
    fig.savefig(prefix + ".png", dpi=120)
    name = os.path.basename(prefix)
    md = f"""# How steady one core's arithmetic is on this host

Commit {commit}, {cpu}, {os.cpu_count()} cores; command `bench/host_phases.sh {seconds}`: the
gemm crate's 256 x 256 x 256 product (`nets::linalg`, the networks' main shape, operands hot
in cache) run without a break, its rate in every 100 ms window, {seconds} s per trace:
each core alone (pinned with taskset), then both at once. A window is slow below
{threshold:.1f} GFLOP/s, 3/4 of the 95th percentile of all windows ({fast:.1f}).

| trace | median GFLOP/s | 10th percentile | 90th percentile | time slow | slow spells | longest spell |
|---|---|---|---|---|---|---|
{chr(10).join(rows)}

Every window and trace: [`{name}.csv`]({name}.csv); plot: [`{name}.png`]({name}.png).
"""
    with open(prefix + ".md", "w") as f:
        f.write(md)
    print(md)


if __name__ == "__main__":
    main()

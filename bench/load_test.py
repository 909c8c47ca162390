"""Load test: many more actors than cores through the real launcher. Samples every
process's memory (VmRSS, VmHWM from /proc) while it runs, then reads the replay server's
replay.csv: the samples-per-insert achieved against the target, and the depth of each
queue. Writes OUT/load_test.{csv,md,png}.

    python3 bench/load_test.py [--actors 16] [--seconds 180] [--config deploy/configs/point-u-sac.toml]
"""

import argparse
import csv
import os
import platform
import signal
import subprocess
import sys
import time
import tomllib

p = argparse.ArgumentParser()
p.add_argument("--actors", type=int, default=16)
p.add_argument("--seconds", type=float, default=180.0)
p.add_argument("--config", default="deploy/configs/point-u-sac.toml")
p.add_argument("--out", default="docs/results")
p.add_argument(
    "--episode-steps",
    type=int,
    default=200,
    help="longest episode (inserts are whole episodes: the limiter's one-episode slack)",
)
args = p.parse_args()

run = f"load-{args.actors}"
run_dir = "bench-runs"
subprocess.run(["rm", "-rf", f"{run_dir}/{run}"], check=True)
config = tomllib.load(open(args.config, "rb"))
spi = config["replay"]["samples_per_insert"]
batch = config["learner"]["batch_size"]
error_buffer = config["replay"]["error_buffer"]
min_size = config["replay"]["min_size_to_sample"]

launcher = subprocess.Popen(
    [
        "target/release/cluster",
        "--config",
        args.config,
        "--run",
        run,
        "--run-dir",
        run_dir,
        "--actors",
        str(args.actors),
        "--no-eval",
        "--env-steps",
        "1000000000",
    ],
    stderr=open(f"{run_dir}/{run}.log", "w"),
)


def roles():
    """pid -> role label of every process of the run (its arguments name the run)."""
    out = {}
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            argv = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
        except OSError:
            continue
        argv = [a.decode() for a in argv if a]
        if run not in argv or not argv or "cluster" in os.path.basename(argv[0]):
            continue
        name = os.path.basename(argv[0])
        if "--id" in argv:
            name += "-" + argv[argv.index("--id") + 1]
        out[int(pid)] = name
    return out


def memory(pid):
    fields = {}
    try:
        for line in open(f"/proc/{pid}/status"):
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                fields[key] = int(value.split()[0])
    except OSError:
        pass
    return fields


samples = []  # (t, role, rss_kib, hwm_kib)
start = time.time()
while time.time() - start < args.seconds:
    if launcher.poll() is not None:
        sys.exit(f"the launcher exited early ({launcher.returncode}); see {run_dir}/{run}.log")
    t = time.time() - start
    for pid, name in roles().items():
        m = memory(pid)
        if m:
            samples.append((t, name, m.get("VmRSS", 0), m.get("VmHWM", 0)))
    time.sleep(2.0)
launcher.send_signal(signal.SIGINT)
launcher.wait(timeout=60)

rows = list(csv.DictReader(open(f"{run_dir}/{run}/replay.csv")))
series = []
for r in rows:
    ins, smp = int(r["inserted_transitions"]), int(r["sampled_batches"]) * batch
    t = float(r["unix_s"])
    series.append(
        {
            "t": t - float(rows[0]["unix_s"]),
            "inserted": ins,
            "sampled": smp,
            "ratio_cumulative": smp / max(ins, 1),
            "error": smp - spi * (ins - min_size),
            "pending": int(r["pending_episodes"]),
            "prefetched": int(r["prefetched_batches"]),
            "in_flight": int(r["batches_in_flight"]),
        }
    )
steady = [s for s in series if s["inserted"] >= min_size]
errors = [s["error"] for s in steady]
slack = spi * args.episode_steps
within = all(-error_buffer - slack <= e <= error_buffer + slack for e in errors)
# Over the second half of the run: sampled over inserted transitions (a ratio of sums; the
# per-row ratios swing with whole episodes arriving at once).
mid, end = steady[len(steady) // 2], steady[-1]
late_ratio = (end["sampled"] - mid["sampled"]) / max(end["inserted"] - mid["inserted"], 1)
by_role = {}
for t, name, rss, hwm in samples:
    by_role.setdefault(name, []).append((t, rss, hwm))


def role_summary(kind):
    names = [n for n in by_role if (n.startswith("actor") if kind == "actor" else n == kind)]
    if not names:
        return None
    hwm = max(max(h for _, _, h in by_role[n]) for n in names)
    first = [by_role[n][min(len(by_role[n]) - 1, 5)][1] for n in names]  # after start-up
    last = [by_role[n][-1][1] for n in names]
    return len(names), hwm, sum(first) / len(first), sum(last) / len(last)


os.makedirs(args.out, exist_ok=True)
with open(f"{args.out}/load_test.csv", "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(series[0].keys()))
    w.writeheader()
    w.writerows(series)
cpu = subprocess.run(
    ["sh", "-c", "lscpu | grep 'Model name' | sed 's/.*: *//'"], capture_output=True, text=True
).stdout.strip()
last = series[-1]
lines = [
    f"# Load test: {args.actors} actors on {os.cpu_count()} cores",
    "",
    f"- Command: `python3 bench/load_test.py --actors {args.actors} --seconds {args.seconds:.0f} --config {args.config}`",
    f"- Machine: {cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}",
    f"- {args.seconds:.0f} s through the launcher (replay server, learner, {args.actors} actors, no eval actor): "
    f"{last['inserted']} transitions inserted, {last['sampled'] // batch} batches of {batch} sampled.",
    "",
    "## Rate limiter",
    f"- Target samples per insert {spi:g}, error buffer {error_buffer:g} sampled transitions, training from {min_size} stored.",
    f"- Achieved: {late_ratio:.1f} samples per inserted transition over the second half of the run "
    f"({mid['t']:.0f}-{end['t']:.0f} s); {last['ratio_cumulative']:.1f} cumulative (which counts the {min_size} "
    "transitions stored before sampling starts and the error buffer's head start).",
    f"- Limiter error `sampled - spi * (inserted - min_size)` over {len(steady)} status rows: "
    f"min {min(errors):.0f}, max {max(errors):.0f}; bound +-{error_buffer:g} plus one episode "
    f"({args.episode_steps} steps x {spi:g} = {slack:g}) on the insert side: {'held' if within else 'VIOLATED'}. "
    "At the lower edge the inserts wait for the learner, which is the bottleneck, as it should be.",
    "",
    "## Queues (maxima over the run; each bounded by design)",
    f"- Episodes held waiting for the limiter: max {max(s['pending'] for s in series)} (bounded by the actors' iceoryx2 queues)",
    f"- Batches prefetched: max {max(s['prefetched'] for s in series)} (config prefetch {config['replay']['prefetch']})",
    f"- Batches in flight to the learner: max {max(s['in_flight'] for s in series)} (LEARNER_QUEUE = 2)",
    "",
    "## Memory (KiB)",
    "| role | processes | peak RSS (VmHWM) | RSS after start-up (mean) | RSS at the end (mean) |",
    "|---|---|---|---|---|",
]
for kind in ("replay-server", "learner", "actor"):
    s = role_summary(kind)
    if s:
        lines.append(f"| {kind} | {s[0]} | {s[1]} | {s[2]:.0f} | {s[3]:.0f} |")
open(f"{args.out}/load_test.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    ts = [s["t"] for s in steady]
    ax[0].plot(ts, [s["error"] for s in steady])
    ax[0].axhline(error_buffer, ls="--", c="k")
    ax[0].axhline(-error_buffer, ls="--", c="k")
    ax[0].set_title("limiter error (sampled - spi x inserted)")
    ax[0].set_xlabel("s")
    for key in ("pending", "prefetched", "in_flight"):
        ax[1].plot([s["t"] for s in series], [s[key] for s in series], label=key)
    ax[1].legend()
    ax[1].set_title("queue depths")
    ax[1].set_xlabel("s")
    for name in ("replay-server", "learner"):
        if name in by_role:
            ax[2].plot(
                [t for t, _, _ in by_role[name]],
                [r / 1024 for _, r, _ in by_role[name]],
                label=name,
            )
    actors = [n for n in by_role if n.startswith("actor")]
    if actors:
        ax[2].plot(
            [t for t, _, _ in by_role[actors[0]]],
            [r / 1024 for _, r, _ in by_role[actors[0]]],
            label=actors[0],
        )
    ax[2].legend()
    ax[2].set_title("RSS (MiB)")
    ax[2].set_xlabel("s")
    fig.tight_layout()
    fig.savefig(f"{args.out}/load_test.png", dpi=90)
except ImportError:
    print("matplotlib missing: no plot")

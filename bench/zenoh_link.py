"""Actors across a network link vs the same actors local. Two network namespaces
joined by a veth pair stand for two hosts (the actor host also gets its own /dev/shm); the
hub runs replay server + learner (+ the hub bridge), the actor host N actors (+ the remote
bridge). For each placement of the actors (local over iceoryx2 / remote over zenoh) and
each rate-limiter setting it measures, after a warm-up:
  - episodes/s and transitions/s stored by the replay server (replay.csv),
  - bytes/s on the veth link (both directions, kernel counters) and per episode,
  - policy lag of the stored episodes (learner updates; replay.csv per-second p50/p95/max),
  - learner updates/s.
"free": samples_per_insert 0.01, so inserts never wait (the transport's throughput);
"limited": the config's own rate limiter (training as configured: lag under backpressure).
Writes OUT/zenoh_link.{csv,md,png}. Needs root, iproute2, util-linux and the bridge:

    cargo build --release --bins && cargo build --release -p bridge
    python3 bench/zenoh_link.py [--actors 2] [--seconds 40] [--config deploy/configs/point-u-sac.toml]
"""

import argparse
import csv
import os
import platform
import signal
import statistics
import subprocess
import sys
import time

p = argparse.ArgumentParser()
p.add_argument("--actors", type=int, default=2)
p.add_argument("--seconds", type=float, default=40.0, help="measured time per scenario")
p.add_argument("--warmup", type=float, default=15.0)
p.add_argument("--config", default="deploy/configs/point-u-sac.toml")
p.add_argument("--out", default="docs/results")
p.add_argument("--rounds", type=int, default=2, help="interleaved repetitions of every scenario")
args = p.parse_args()

ID = os.getpid()
HUB, ACT = f"zl-hub-{ID}", f"zl-act-{ID}"
MNT_DIR = "/run/gcrl-test-mnt"
MNT = f"{MNT_DIR}/zl-{ID}"
ENDPOINT = "tcp/10.78.0.1:7447"
RUN_DIR = os.path.abspath("bench-runs/zenoh-link")
# Absolute: nsenter into a mount namespace starts in its root directory.
CLUSTER = os.path.abspath("target/release/cluster")


def sh(*cmd, check=True):
    return subprocess.run(cmd, check=check, capture_output=True, text=True)


def setup():
    sh("ip", "netns", "add", HUB)
    sh("ip", "netns", "add", ACT)
    sh(
        "ip",
        "link",
        "add",
        "veth-hub",
        "netns",
        HUB,
        "type",
        "veth",
        "peer",
        "name",
        "veth-act",
        "netns",
        ACT,
    )
    for ns, dev, ip in [(HUB, "veth-hub", "10.78.0.1"), (ACT, "veth-act", "10.78.0.2")]:
        sh("ip", "-n", ns, "addr", "add", f"{ip}/24", "dev", dev)
        sh("ip", "-n", ns, "link", "set", dev, "up")
        sh("ip", "-n", ns, "link", "set", "lo", "up")
    os.makedirs(MNT_DIR, exist_ok=True)
    if sh("mountpoint", "-q", MNT_DIR, check=False).returncode != 0:
        sh("mount", "--bind", MNT_DIR, MNT_DIR)
        sh("mount", "--make-private", MNT_DIR)
    open(MNT, "w").close()
    sh(
        "unshare",
        f"--mount={MNT}",
        "--propagation",
        "private",
        "sh",
        "-c",
        "mount -t tmpfs tmpfs /dev/shm && mkdir -p /tmp/iceoryx2 && mount -t tmpfs tmpfs /tmp/iceoryx2",
    )


def teardown():
    sh("umount", MNT, check=False)
    if os.path.exists(MNT):
        os.remove(MNT)
    sh("ip", "netns", "del", HUB, check=False)
    sh("ip", "netns", "del", ACT, check=False)


def link_bytes():
    total = 0
    for d in ["rx", "tx"]:
        out = sh("ip", "netns", "exec", HUB, "cat", f"/sys/class/net/veth-hub/statistics/{d}_bytes")
        total += int(out.stdout)
    return total


def config_for(limiter, window):
    text = open(args.config).read()
    if limiter == "free":
        lines = []
        for line in text.splitlines():
            if line.startswith("samples_per_insert"):
                line = "samples_per_insert = 0.01"
            lines.append(line)
        text = "\n".join(lines) + "\n"
    if window:
        text += f"\n[bridge]\nepisodes_in_flight = {window}\n"
    path = f"{RUN_DIR}/config-{limiter}-{window}.toml"
    open(path, "w").write(text)
    return path


def rows(path):
    try:
        return list(csv.DictReader(open(path)))
    except FileNotFoundError:
        return []


def scenario(placement, limiter, window, round_):
    run = f"zl-{placement}{window or ''}-{limiter}-{round_}"
    config = config_for(limiter, window)
    hub_dir, act_dir = f"{RUN_DIR}/hub", f"{RUN_DIR}/act"
    subprocess.run(["rm", "-rf", f"{hub_dir}/{run}", f"{act_dir}/{run}"], check=True)
    common = ["--config", config, "--run", run, "--env-steps", "1000000000", "--no-eval"]
    local_actors = args.actors if placement == "local" else 0
    hub_cmd = [
        "ip",
        "netns",
        "exec",
        HUB,
        CLUSTER,
        *common,
        "--run-dir",
        hub_dir,
        "--actors",
        str(local_actors),
    ]
    if placement == "remote":
        hub_cmd += ["--bridge-listen", ENDPOINT]
    log = open(f"{RUN_DIR}/{run}.log", "w")
    procs = [subprocess.Popen(hub_cmd, stderr=log, stdout=log)]
    if placement == "remote":
        procs.append(
            subprocess.Popen(
                [
                    "nsenter",
                    f"--net=/run/netns/{ACT}",
                    f"--mount={MNT}",
                    "--",
                    CLUSTER,
                    *common,
                    "--run-dir",
                    act_dir,
                    "--actors",
                    str(args.actors),
                    "--connect",
                    ENDPOINT,
                ],
                stderr=log,
                stdout=log,
            )
        )
    time.sleep(args.warmup)
    b0, t0 = link_bytes(), time.time()
    time.sleep(args.seconds)
    b1, t1 = link_bytes(), time.time()
    for proc in reversed(procs):  # the actor host first
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    replay = [r for r in rows(f"{hub_dir}/{run}/replay.csv") if t0 <= float(r["unix_s"]) <= t1]
    learner = [r for r in rows(f"{hub_dir}/{run}/learner.csv") if t0 <= float(r["unix_s"]) <= t1]
    if len(replay) < 2:
        sys.exit(f"{run}: no replay.csv rows in the window; see {RUN_DIR}/{run}.log")
    dt = float(replay[-1]["unix_s"]) - float(replay[0]["unix_s"])
    episodes = int(replay[-1]["inserted_episodes"]) - int(replay[0]["inserted_episodes"])
    transitions = int(replay[-1]["inserted_transitions"]) - int(replay[0]["inserted_transitions"])

    def lag(col):
        return [float(r[col]) for r in replay if r[col]]

    p50, p95, mx = lag("policy_lag_p50"), lag("policy_lag_p95"), lag("policy_lag_max")
    updates = [float(r["updates_per_s"]) for r in learner if r["updates_per_s"]]
    link = (b1 - b0) / (t1 - t0)
    return {
        "placement": placement,
        "window": window or "",
        "limiter": limiter,
        "round": round_,
        "actors": args.actors,
        "episodes_per_s": round(episodes / dt, 1),
        "transitions_per_s": round(transitions / dt, 0),
        "link_bytes_per_s": round(link, 0),
        "link_bytes_per_episode": round(link * dt / episodes, 0) if episodes else "",
        "lag_p50_median": statistics.median(p50) if p50 else "",
        "lag_p95_median": statistics.median(p95) if p95 else "",
        "lag_max": max(mx) if mx else "",
        "updates_per_s": round(statistics.median(updates), 1) if updates else "",
        "lag_p50_series": p50,
    }


os.makedirs(RUN_DIR, exist_ok=True)
teardown()
setup()
# (placement, send window) in interleaved rounds: local iceoryx2, remote with the default
# window and with a small one.
SETUPS = [("local", None), ("remote", 16), ("remote", 4)]
results = []
try:
    for round_ in range(args.rounds):
        for limiter in ["free", "limited"]:
            for placement, window in SETUPS:
                r = scenario(placement, limiter, window, round_)
                print({k: v for k, v in r.items() if k != "lag_p50_series"}, flush=True)
                results.append(r)
finally:
    teardown()

os.makedirs(args.out, exist_ok=True)
fields = [k for k in results[0] if k != "lag_p50_series"]
with open(f"{args.out}/zenoh_link.csv", "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    w.writerows(results)

machine = f"{platform.node()}, {os.cpu_count()} cores, {platform.machine()}"
cmd = (
    f"python3 bench/zenoh_link.py --actors {args.actors} --seconds {args.seconds:g} "
    f"--rounds {args.rounds} --config {args.config}"
)
md = [
    "# Actors across a zenoh link vs local",
    "",
    f"Measured {time.strftime('%Y-%m-%d')} on {machine} (shared, noisy: compare rows of one run).",
    f"Command: `{cmd}`. {args.actors} actors, config `{args.config}`; each scenario "
    f"{args.seconds:g} s after {args.warmup:g} s of warm-up, {args.rounds} interleaved rounds. "
    "Remote = actors in another network namespace (own /dev/shm) behind the zenoh bridge pair, "
    "over a veth pair (no latency or bandwidth limit: this measures the bridge, not a network); "
    "`window` = `[bridge] episodes_in_flight`.",
    "",
    "| limiter | actors | window | round | episodes/s | transitions/s | link bytes/s | link bytes/episode | policy lag p50 (median over s) | p95 | max | learner updates/s |",
    "|---|---|---|---|---|---|---|---|---|---|---|---|",
]
for r in results:
    md.append(
        f"| {r['limiter']} | {r['placement']} | {r['window']} | {r['round']} | {r['episodes_per_s']} | "
        f"{r['transitions_per_s']:.0f} | {r['link_bytes_per_s']:.0f} | {r['link_bytes_per_episode']} | "
        f"{r['lag_p50_median']} | {r['lag_p95_median']} | {r['lag_max']} | {r['updates_per_s']} |"
    )
md += ["", "Ratios to the local actors of the same round (transitions/s; policy lag p50):", ""]
for r in results:
    if r["placement"] == "local":
        continue
    base = next(
        b
        for b in results
        if b["placement"] == "local" and b["limiter"] == r["limiter"] and b["round"] == r["round"]
    )
    lag = (
        f"{r['lag_p50_median'] / base['lag_p50_median']:.2f}"
        if base["lag_p50_median"]
        else f"{r['lag_p50_median']} vs {base['lag_p50_median']}"
    )
    md.append(
        f"- {r['limiter']}, window {r['window']}, round {r['round']}: throughput "
        f"{r['transitions_per_s'] / base['transitions_per_s']:.2f}, policy lag {lag}"
    )
md += [
    "",
    "Policy lag = the learner's newest weight version minus the version that collected the "
    "episode, in learner updates, measured by the replay server at insert. Remote actors get "
    "weights at most once a second (`[bridge] weights_every_s`), local ones every "
    "`learner.publish_every` updates.",
]
open(f"{args.out}/zenoh_link.md", "w").write("\n".join(md) + "\n")

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    labels = [f"{r['limiter']}\n{r['placement']}{r['window']}\n#{r['round']}" for r in results]
    a.bar(
        labels,
        [r["episodes_per_s"] for r in results],
        color=["tab:blue" if r["placement"] == "local" else "tab:orange" for r in results],
    )
    a.set_ylabel("episodes stored / s")
    a.tick_params(axis="x", labelsize=7)
    a.set_title("throughput")
    for r in results:
        if r["lag_p50_series"]:
            if r["limiter"] == "limited":
                b.plot(r["lag_p50_series"], label=f"{r['placement']}{r['window']} #{r['round']}")
    b.set_xlabel("second of the measured window")
    b.set_ylabel("policy lag p50 (learner updates)")
    b.set_title("policy lag of stored episodes (limited)")
    b.legend()
    fig.tight_layout()
    fig.savefig(f"{args.out}/zenoh_link.png", dpi=110)
except ImportError:
    print("matplotlib missing: no plot", file=sys.stderr)
print("\n".join(md))

#!/usr/bin/env bash
# One-core environment throughput: the rapier3d ant U-maze and push-and-reach against
# MuJoCo's Ant-v5 (gymnasium, frame skip 5), in ROUNDS interleaved rounds of SECONDS each
# (the machine is shared: only ratios within a round are trusted). Writes
# docs/results/env_throughput.{csv,md}.
#   bench/env_throughput.sh            ROUNDS=5 RUN_SECONDS=5 bench/env_throughput.sh
# Needs `pip install mujoco gymnasium imageio` (installed here if missing).
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${ROUNDS:-5}"
seconds="${RUN_SECONDS:-4}"
python3 -c "import mujoco, gymnasium, imageio" 2>/dev/null \
    || python3 -m pip install --quiet mujoco gymnasium imageio
cargo build --release -p envs --bench throughput >/dev/null 2>&1
bin=$(ls -t target/release/deps/throughput-* | grep -v '\.d$' | head -1)
out=docs/results/env_throughput.csv
echo "round,env,steps,seconds,steps_per_s" > "$out"
for r in $(seq 1 "$rounds"); do
    # Pin to one core so both sides get the same share of the machine.
    taskset -c 0 python3 bench/mujoco_ant.py "$seconds" | sed "s/^/$r,/" >> "$out"
    taskset -c 0 "$bin" "$seconds" | sed "s/^/$r,/" >> "$out"
    echo "round $r/$rounds done" >&2
done
python3 - "$out" <<'PY'
import csv, statistics, sys, subprocess
rows = list(csv.DictReader(open(sys.argv[1])))
by = {}
for r in rows:
    by.setdefault(r["round"], {})[r["env"]] = float(r["steps_per_s"])
ratios = {e: [v[e] / v["mujoco_ant_v5"] for v in by.values()] for e in ("rapier_ant_maze_u", "rapier_push_and_reach")}
med = {e: statistics.median(x[e] for x in by.values()) for e in next(iter(by.values()))}
cpu = subprocess.run(["sh", "-c", "lscpu | grep 'Model name' | sed 's/.*: *//'"], capture_output=True, text=True).stdout.strip()
lines = [
    "# Environment throughput: rapier3d ant and push-and-reach vs MuJoCo Ant-v5",
    "",
    f"Machine: {cpu}, one core (`taskset -c 0`), {len(by)} interleaved rounds.",
    "Command: `bench/env_throughput.sh` (raw numbers in `env_throughput.csv`).",
    "Random actions, resets at episode ends; MuJoCo through `gymnasium.make(\"Ant-v5\")` (frame skip 5).",
    "",
    "| environment | median env steps/s | ratio to MuJoCo Ant-v5 (median of per-round ratios) | range of ratios |",
    "|---|---|---|---|",
]
for e in ("mujoco_ant_v5", "rapier_ant_maze_u", "rapier_push_and_reach"):
    if e == "mujoco_ant_v5":
        lines.append(f"| {e} | {med[e]:.0f} | 1 | |")
    else:
        x = ratios[e]
        lines.append(f"| {e} | {med[e]:.0f} | {statistics.median(x):.2f} | {min(x):.2f} - {max(x):.2f} |")
open(sys.argv[1].replace(".csv", ".md"), "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY

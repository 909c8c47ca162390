#!/usr/bin/env bash
# Like-for-like rapier3d ant vs MuJoCo Ant-v5, one core each (`taskset -c 0`), no Python
# between physics steps on either side (MuJoCo through `mujoco.rollout`), at the same
# simulated time per environment step, plus each simulator's convergence error at each
# physics step. ROUNDS interleaved rounds of RUN_SECONDS per configuration (the machine is
# shared: only ratios within a round are trusted; the two halves of each compared pair run
# back to back and the order reverses every other round).
# Writes docs/results/env_throughput.{csv,md} and docs/results/env_throughput_accuracy.csv.
#   bench/env_throughput.sh            ROUNDS=5 RUN_SECONDS=4 bench/env_throughput.sh
# Needs `pip install "gymnasium[mujoco]"` (installed here if missing).
set -euo pipefail
cd "$(dirname "$0")/.."
rounds="${ROUNDS:-5}"
seconds="${RUN_SECONDS:-4}"
core="${CORE:-0}"
python3 -c "import mujoco.rollout, gymnasium.envs.mujoco" 2>/dev/null \
    || python3 -m pip install --quiet "gymnasium[mujoco]"
cargo bench -p envs --bench throughput --no-run >/dev/null 2>&1
bin=$(ls -t target/release/deps/throughput-* | grep -v '\.d$' | head -1)
out=docs/results/env_throughput.csv
acc=docs/results/env_throughput_accuracy.csv
header="sim,env,physics_dt,frame_skip,substeps,sim_s_per_step,steps,seconds,steps_per_s,sim_s_per_s"
echo "round,$header" > "$out"
# One job per configuration; the two halves of each compared pair run back to back (the
# machine's load drifts within a round), and the order reverses every other round.
mj() { taskset -c "$core" python3 bench/mujoco_ant.py throughput "$seconds" "$1"; }
ra() { taskset -c "$core" "$bin" "$seconds" "$1"; }
jobs=(
    "gym"  "mj ant_v5_rollout_dt0.01x5"  "ra ant_maze_u_dt0.05x1"  "ra ant_maze_u_dt0.01x5"
    "mj ant_v5_rollout_dt0.01x15" "ra ant_maze_u_dt0.05x3"  "mj ant_v5_rollout_dt0.05x3"
    "ra push_and_reach_dt0.01x5"
)
gym() { taskset -c "$core" python3 bench/mujoco_ant.py gym "$seconds"; }
for r in $(seq 1 "$rounds"); do
    order=("${jobs[@]}")
    if (( r % 2 == 0 )); then
        order=(); for (( i=${#jobs[@]}-1; i>=0; i-- )); do order+=("${jobs[i]}"); done
    fi
    for job in "${order[@]}"; do
        $job | sed "s/^/$r,/" >> "$out"
    done
    echo "round $r/$rounds done" >&2
done
# Accuracy is deterministic (no timing): run once.
echo "sim,config,physics_dt,substeps,ref_dt,seqs,horizon_s,pos_err_m,pos_err_p90_m,joint_err_rad,ref_path_m,limit_overshoot_rad" > "$acc"
taskset -c "$core" "$bin" accuracy >> "$acc"
taskset -c "$core" python3 bench/mujoco_ant.py accuracy >> "$acc"
python3 bench/env_throughput_report.py "$out" "$acc" "ROUNDS=$rounds RUN_SECONDS=$seconds bench/env_throughput.sh"

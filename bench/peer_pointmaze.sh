#!/usr/bin/env bash
# The peer comparison of issue 20 (benchmark, not a test): this cluster with a Python
# gymnasium actor (deploy/configs/gym-pointmaze-u-sac.toml) against stable-baselines3 SAC +
# HerReplayBuffer (bench/sb3_pointmaze.py), both learning gymnasium-robotics'
# PointMaze_UMaze-v3 with batch 256, [256, 256] networks and one update per environment step,
# one seed after the other on an otherwise idle machine. Env steps and wall-clock time (from
# each run's launch) to a 0.9 success rate on the environment's own tasks and success test,
# and env+train steps/s. Writes docs/results/peer_pointmaze.{md,csv,png}.
#   SEEDS="1 2 3" ENV_STEPS=60000 bench/peer_pointmaze.sh
# KEEP=1 keeps the seeds already run (either side). Installs stable-baselines3 and torch
# into bench-runs/sb3-venv; the cluster's Python actors use the set-up's .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${SEEDS:-1 2 3}"
steps="${ENV_STEPS:-60000}"
config=deploy/configs/gym-pointmaze-u-sac.toml
commit="$(bench/commit_label.sh)"
venv=bench-runs/sb3-venv
mkdir -p bench-runs
if ! "$venv/bin/python" -c "import stable_baselines3, gymnasium_robotics, mujoco, torch, matplotlib" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check torch stable-baselines3 \
    gymnasium-robotics mujoco matplotlib
fi
[ -x .venv/bin/python ] || deploy/setup.sh
cargo build --release --bins --quiet
now() { date +%s.%N; }
for seed in $seeds; do
  run="peer-cluster-seed$seed"
  if [ -n "${KEEP:-}" ] && [ -f "bench-runs/$run/cluster.log" ]; then
    echo "== cluster seed $seed: keeping bench-runs/$run"
  else
    rm -rf "bench-runs/$run"
    echo "== cluster seed $seed ($steps env steps)"
    start=$(now)
    target/release/cluster --config "$config" --run "$run" --run-dir bench-runs --seed "$seed" \
      --env-steps "$steps" 2> "bench-runs/$run.log" || { tail -20 "bench-runs/$run.log"; exit 1; }
    mv "bench-runs/$run.log" "bench-runs/$run/cluster.log"
    echo "$start" > "bench-runs/$run/start_unix"
  fi
  sb3="bench-runs/peer-sb3-seed$seed"
  if [ -n "${KEEP:-}" ] && [ -f "$sb3/done" ]; then
    echo "== stable-baselines3 seed $seed: keeping $sb3"
  else
    rm -rf "$sb3" && mkdir -p "$sb3"
    echo "== stable-baselines3 seed $seed ($steps env steps)"
    now > "$sb3/start_unix"
    "$venv/bin/python" bench/sb3_pointmaze.py --out "$sb3/eval.csv" --steps "$steps" --seed "$seed" \
      > "$sb3/log" 2>&1 || { tail -20 "$sb3/log"; exit 1; }
    "$venv/bin/python" -c "import stable_baselines3, torch; print(f'stable-baselines3 {stable_baselines3.__version__}, torch {torch.__version__}')" > "$sb3/done"
  fi
done
runs=()
for seed in $seeds; do runs+=("$seed"); done
"$venv/bin/python" bench/peer_table.py --commit "$commit" --seeds "${runs[@]}" \
  --command "SEEDS=\"$seeds\" ENV_STEPS=$steps bench/peer_pointmaze.sh"

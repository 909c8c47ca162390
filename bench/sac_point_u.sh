#!/usr/bin/env bash
# Learning benchmark (not a test): SAC + HER on the point-mass U-maze through the real
# cluster (replay server, learner, one training actor, one eval actor as processes), one run
# per seed, then the learning curves as CSV + PNG + a summary under docs/results/.
#   bench/sac_point_u.sh                 # seeds 1 2 3, budget from the config
#   SEEDS="1" ENV_STEPS=30000 bench/sac_point_u.sh
set -euo pipefail
cd "$(dirname "$0")/.."
config="${CONFIG:-deploy/configs/point-u-sac.toml}"
seeds="${SEEDS:-1 2 3}"
out="${OUT:-docs/results}"
commit="$(git rev-parse --short HEAD)$(git diff --quiet HEAD || echo '+uncommitted')"
cargo build --release --bins --quiet
bin="${CARGO_TARGET_DIR:-target}/release"
python3 -c "import matplotlib" 2>/dev/null || pip install --quiet matplotlib
runs=()
for seed in $seeds; do
  run="sac-point-u-seed$seed"
  rm -rf "bench-runs/$run"
  extra=()
  [ -n "${ENV_STEPS:-}" ] && extra+=(--env-steps "$ENV_STEPS")
  echo "== seed $seed: run $run"
  start=$(date +%s)
  mkdir -p bench-runs
  "$bin/cluster" --config "$config" --run "$run" --run-dir bench-runs --seed "$seed" "${extra[@]}" 2> "bench-runs/$run.log" || { tail -20 "bench-runs/$run.log"; exit 1; }
  mv "bench-runs/$run.log" "bench-runs/$run/cluster.log"
  echo "   took $(( $(date +%s) - start )) s"
  runs+=("bench-runs/$run")
done
mkdir -p "$out"
python3 bench/plot_learning_curve.py --name sac_her_point_u --title "SAC + HER, point U-maze" \
  --out "$out" --commit "$commit" --command "bench/sac_point_u.sh (SEEDS=\"$seeds\"${ENV_STEPS:+ ENV_STEPS=$ENV_STEPS})" "${runs[@]}"

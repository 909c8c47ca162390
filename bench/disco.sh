#!/usr/bin/env bash
# Conditional DisCo RL on Flat World (benchmark, not a test): thesis Figure 5.5 (right).
# DisCo, its two relabelling ablations (mean only, covariance only) and HER on the whole task
# with the oracle dense reward, through the real cluster, the same seeds and step budget
# each; the multi-step test's score (objects placed, 0..4) against environment steps on one
# plot, and the table of final scores. Results under docs/results/disco/.
#   SEEDS="1 2 3" ENV_STEPS=50000 bench/disco.sh
# KEEP=1 keeps seeds already run (see bench/learning_curve.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${SEEDS:-1 2 3}"
steps="${ENV_STEPS:-50000}"
out=docs/results/disco
mkdir -p "$out"
commit="$(git rev-parse --short HEAD)$(git diff --quiet HEAD || echo '+uncommitted')"
series=()
for variant in disco disco-mean-only disco-covariance-only her; do
  name="flat_world_${variant//-/_}"
  SEEDS="$seeds" ENV_STEPS="$steps" OUT="$out" bench/learning_curve.sh \
    "deploy/configs/flat-world-${variant}.toml" "$name" "${variant}, Flat World"
  series+=("${variant}=$out/$name.csv")
done
python3 bench/disco_table.py --out "$out/flat_world" --commit "$commit" \
  --command "SEEDS=\"$seeds\" ENV_STEPS=$steps bench/disco.sh" "${series[@]}"

#!/usr/bin/env bash
# ODAC (benchmark, not a test): thesis Table 2.1 and Figure 2.4 on one task. ODAC, its three
# ablations ("fix p_d", "fix q_T", both) and the two SAC + HER baselines (the sparse reward,
# and minus the distance) through the real cluster, the same seeds and step budget each; the
# normalised final distance (x 100) against environment steps on one plot, and the table of
# final values beside the thesis'. Results under docs/results/odac/.
#   SEEDS="1 2 3" ENV_STEPS=100000 bench/odac.sh box2d      (box2d or point-u)
# KEEP=1 keeps seeds already run (see bench/learning_curve.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
task="${1:?usage: bench/odac.sh box2d|point-u}"
seeds="${SEEDS:-1 2 3}"
steps="${ENV_STEPS:-100000}"
out=docs/results/odac
mkdir -p "$out"
commit="$(bench/commit_label.sh)"
series=()
for variant in odac odac-fixed-model odac-fixed-discount odac-fixed-both sac sac-distance; do
  name="${task//-/_}_${variant//-/_}"
  SEEDS="$seeds" ENV_STEPS="$steps" OUT="$out" bench/learning_curve.sh \
    "deploy/configs/${task}-${variant}.toml" "$name" "${variant}, ${task}"
  series+=("${variant}=$out/$name.csv")
done
python3 bench/odac_table.py --task "$task" --out "$out/${task//-/_}" --commit "$commit" \
  --command "SEEDS=\"$seeds\" ENV_STEPS=$steps bench/odac.sh $task" "${series[@]}"

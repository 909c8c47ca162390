#!/usr/bin/env bash
# ODAC on Box 2D (benchmark, not a test): thesis Table 2.1's 2-D row and Figure 2.4's 2-D
# panel. ODAC, its three ablations ("fix p_d", "fix q_T", both) and the two SAC + HER
# baselines (sparse reward, and minus the distance) through the real cluster, the same
# seeds and step budget each; the final distance (x 100, normalised by the start's 8.06)
# against environment steps on one plot, and the table beside the thesis'.
#   SEEDS="1 2 3" ENV_STEPS=100000 bench/odac_box2d.sh
# KEEP=1 keeps seeds already run (see bench/learning_curve.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
seeds="${SEEDS:-1 2 3}"
steps="${ENV_STEPS:-100000}"
out=docs/results/odac
mkdir -p "$out"
commit="$(git rev-parse --short HEAD)$(git diff --quiet HEAD || echo '+uncommitted')"
series=()
for variant in odac odac-fixed-model odac-fixed-discount odac-fixed-both sac sac-distance; do
  name="box2d_${variant//-/_}"
  SEEDS="$seeds" ENV_STEPS="$steps" OUT="$out" bench/learning_curve.sh \
    "deploy/configs/box2d-${variant}.toml" "$name" "${variant}, Box 2D"
  series+=("${variant}=$out/$name.csv")
done
python3 bench/odac_table.py --out "$out/box2d" --commit "$commit" \
  --command "SEEDS=\"$seeds\" ENV_STEPS=$steps bench/odac_box2d.sh" "${series[@]}"

#!/usr/bin/env bash
# The RIS paper's Figure 6 on one point maze (benchmark, not a test): RIS, LEAP, SAC + HER
# and TDM (a horizon of a whole episode: the paper's "TDM-600") through the real cluster,
# the same seeds and environment-step budget for each, hard-test success against
# environment steps on one plot, and the table of "solved from" steps (>= 0.9 from then
# on). Results under docs/results/figure6/.
#   SEEDS="1 2 3" ENV_STEPS=100000 bench/figure6.sh u       (u, s, pi or omega)
# KEEP=1 keeps seeds already run (see bench/learning_curve.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
maze="${1:?usage: bench/figure6.sh u|s|pi|omega}"
seeds="${SEEDS:-1 2 3}"
steps="${ENV_STEPS:-100000}"
out=docs/results/figure6
mkdir -p "$out"
commit="$(bench/commit_label.sh)"
names=()
for method in ris leap sac tdm; do
  name="fig6_${method}_point_${maze}"
  SEEDS="$seeds" ENV_STEPS="$steps" OUT="$out" bench/learning_curve.sh \
    "deploy/configs/point-${maze}-${method}.toml" "$name" "${method^^}, point ${maze}-maze"
  names+=("${method^^}=$out/$name.csv")
done
python3 bench/compare.py "$out/point_${maze}.png" "RIS paper Figure 6: point ${maze}-maze (seeds: $seeds)" 2500 "${names[@]}"
{
  echo "# The RIS paper's Figure 6 on the point ${maze}-maze"
  echo
  echo "![hard-test success](point_${maze}.png)"
  echo
  echo "- Command: \`SEEDS=\"$seeds\" ENV_STEPS=$steps bench/figure6.sh $maze\`"
  echo "- Machine: $(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores; commit $commit"
  echo "- Each method's own page (per-seed curves, configs): \`fig6_<method>_point_${maze}.md\`"
  echo
  echo "Solved from (hard-test success >= 0.9 at that and every later evaluation; seeds $seeds):"
  echo
  echo '```'
  for n in "${names[@]}"; do
    echo "${n%%=*}:"
    python3 bench/solved_at.py "${n#*=}"
  done
  echo '```'
  echo
  echo "The paper (RIS, Figure 6; the ant mazes, 1M steps, 4 seeds) reports that RIS solves all"
  echo "four mazes, often in under 500k steps. LEAP learns more slowly, SAC + HER fails the hard"
  echo "configurations, and TDM-600 fails (sparse reward). The point mazes here replace the ant"
  echo "with a point mass: the same layouts at a third of the episode length (200 or 225 steps)."
} > "$out/point_${maze}.md"
echo "wrote $out/point_${maze}.md"

#!/usr/bin/env bash
# LEAP's planning cost in the actor (benchmark, not a test): one replan at the thesis' CEM
# size (1000 samples x 15 iterations) with K = 3 and K = 11 subgoals on the point U-maze and
# K = 11 on the ant U-maze (the RIS paper's setting), its FLOPs and the fraction of one
# core's GEMM rate it reaches (measured in the same command), and the actor's env steps/s
# with and without planning. Writes docs/results/leap_planning_cost.md (OUT=DIR elsewhere).
#   bench/leap_plan.sh
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-docs/results}/leap_planning_cost.md"
commit="$(bench/commit_label.sh)"
cpu="$(lscpu | sed -n 's/^Model name: *//p' | head -1)"
flags="$(grep -o -w 'avx512f\|avx2' /proc/cpuinfo | sort -u | tr '\n' ' ')"
cargo bench -p actor --bench leap_plan --no-run --quiet 2>/dev/null
point=deploy/configs/point-u-leap.toml
ant=deploy/configs/ant-u-leap.toml
results=$(for run in "3 $point" "11 $point" "11 $ant"; do
  set -- $run
  echo "$(basename "$2"):"
  cargo bench -p actor --bench leap_plan --quiet -- "$1" "$PWD/$2"
done)
echo "$results"
cat > "$out" <<MD
# LEAP's planning cost in the actor

One thread, commit $commit, $cpu ($flags), $(nproc) cores; command \`bench/leap_plan.sh\`.

The planner (\`actor/src/leap.rs\`) scores every candidate plan of a CEM iteration as one
batch: samples x (K + 1) segment columns through TDM's policy and vector critic ([400, 300]
each, the RIS paper's re-implementation) and samples x K latents through the VAE's decoder
([64, 128, 64] from 8 latents). CEM: 1000 samples x 15 iterations, refit to the top 5 %
(thesis appendix D.2.3.2), whatever the config's own planner size. The GEMM rate is
\`nets::linalg::gemm\` at 300 x 400 times 4000 columns (the planner's largest product),
measured in the same command. Per episode: a hard-test episode (200 steps on the point
U-maze, 600 on the ant's) that replans at the end of each segment with K, K - 1, ..., 1
subgoals, segments of tau_max + 1 steps (17 for the point maze, 50 for the ant); "without
planning" is the same actor acting with TDM's policy alone. On the ant the states, goals
and subgoals are 31-D, so the critic's input is 71 wide and its output 31.

\`\`\`
$results
\`\`\`

The issue's estimate (about 2 MFLOP per candidate plan at K = 3, about 30 GFLOP per replan,
a few hundred ms on one core, at least 50 % of the GEMM rate) is what the first line
measures. K = 11 is the RIS paper's Table 2 count for the mazes; the ant line is the
paper's own setting (Table 2's U-maze: 11 subgoals, horizon 50).
MD
echo "wrote $out"

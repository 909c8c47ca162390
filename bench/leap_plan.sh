#!/usr/bin/env bash
# LEAP's planning cost in the actor (benchmark, not a test): one replan at the thesis' CEM
# size (1000 samples x 15 iterations) with K = 3 and K = 11 subgoals, its FLOPs and the
# fraction of one core's GEMM rate it reaches (measured in the same command), and the
# actor's env steps/s with and without planning. Writes docs/results/leap_planning_cost.md.
#   bench/leap_plan.sh
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-docs/results}/leap_planning_cost.md"
commit="$(bench/commit_label.sh)"
cpu="$(lscpu | sed -n 's/^Model name: *//p' | head -1)"
flags="$(grep -o -w 'avx512f\|avx2' /proc/cpuinfo | sort -u | tr '\n' ' ')"
cargo bench -p actor --bench leap_plan --no-run --quiet 2>/dev/null
results=$(for k in 3 11; do cargo bench -p actor --bench leap_plan --quiet -- "$k"; done)
echo "$results"
cat > "$out" <<MD
# LEAP's planning cost in the actor

One thread, commit $commit, $cpu ($flags), $(nproc) cores; command \`bench/leap_plan.sh\`.

The planner (\`actor/src/leap.rs\`) scores every candidate plan of a CEM iteration as one
batch: samples x (K + 1) segment columns through TDM's policy and vector critic ([400, 300]
each, the RIS paper's re-implementation) and samples x K latents through the VAE's decoder
([64, 128, 64] from 8 latents). CEM: 1000 samples x 15 iterations, refit to the top 5 %
(thesis appendix D.2.3.2). The GEMM rate is \`nets::linalg::gemm\` at 300 x 400 times 4000
columns (the planner's largest product), measured in the same command. Per episode: a
200-step point-maze episode that replans at the end of each segment with K, K - 1, ..., 1
subgoals; "without planning" is the same actor acting with TDM's policy alone.

\`\`\`
$results
\`\`\`

The issue's estimate (about 2 MFLOP per candidate plan at K = 3, about 30 GFLOP per replan,
a few hundred ms on one core, at least 50 % of the GEMM rate) is what the first line
measures. K = 11 is the RIS paper's Table 2 count for the mazes; at 200 steps per point-maze
episode its segments would be 16-17 steps.
MD
echo "wrote $out"

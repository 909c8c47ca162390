#!/usr/bin/env bash
# Does the thesis' CEM size steady LEAP's plans? (benchmark, not a test.) For each finished
# LEAP run, its final checkpoint plans EPISODES hard-test and EPISODES training-task episodes
# offline (actor/examples/leap_probe.rs) with the configs' CEM (250 samples x 10 iterations)
# and with the thesis' (1000 x 15, appendix D.2.3.2), the rest of the run's config unchanged;
# the TDM policy alone (no subgoals) is beside each. Writes OUT/leap_cem_size.md.
#   bench/leap_cem_size.sh [RUN_DIR...]    (default: bench-runs/fig6-leap-point-*-seed*)
#   EPISODES=20 OUT=docs/results/figure6
set -euo pipefail
cd "$(dirname "$0")/.."
episodes="${EPISODES:-20}"
out="${OUT:-docs/results/figure6}/leap_cem_size.md"
runs=("$@")
[ ${#runs[@]} -eq 0 ] && runs=(bench-runs/fig6-leap-point-*-seed*)
commit="$(bench/commit_label.sh)"
cpu="$(lscpu | sed -n 's/^Model name: *//p' | head -1)"
cargo build --release --quiet -p actor --example leap_probe
probe="${CARGO_TARGET_DIR:-target}/release/examples/leap_probe"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
rows=()
for run in "${runs[@]}"; do
  [ -f "$run/learner.safetensors" ] || { echo "$run: no learner.safetensors" >&2; exit 1; }
  last=$(tail -1 "$run/eval.csv" | cut -d, -f2,4)
  row="| $(basename "$run") | ${last%%,*} | ${last##*,} |"
  for size in "250 10" "1000 15"; do
    read -r samples iterations <<< "$size"
    dir="$tmp/$(basename "$run")-$samples"
    mkdir -p "$dir"
    sed -e "s/^cem_samples = .*/cem_samples = $samples/" \
        -e "s/^cem_iterations = .*/cem_iterations = $iterations/" "$run/config.toml" > "$dir/config.toml"
    ln -sf "$(realpath "$run/learner.safetensors")" "$dir/learner.safetensors"
    start=$(date +%s)
    result=$("$probe" "$dir" "$episodes")
    hard=$(sed -n 's/^hard test: planned \([0-9]*\)\/.*alone \([0-9]*\)\/.*/\1 \2/p' <<< "$result")
    train=$(sed -n 's/^training tasks: planned \([0-9]*\)\/.*/\1/p' <<< "$result")
    read -r planned alone <<< "$hard"
    echo "$(basename "$run") CEM $samples x $iterations: hard $planned/$episodes (TDM alone $alone), training $train/$episodes, $(( $(date +%s) - start )) s"
    row+=" $planned / $train |"
  done
  rows+=("$row $alone |")
done
{
  echo "# LEAP: the configs' CEM size against the thesis' at the end of each run"
  echo
  echo "Commit $commit, $cpu, $(nproc) cores; command \`bench/leap_cem_size.sh\` (EPISODES=$episodes)."
  echo "Each run's final checkpoint (\`learner.safetensors\`) plans $episodes hard-test and $episodes"
  echo "training-task episodes offline with \`actor/examples/leap_probe.rs\` (seeded generator 7), once"
  echo "with the configs' CEM (250 samples x 10 iterations) and once with the thesis' (1000 x 15,"
  echo "appendix D.2.3.2), the rest of the run's config unchanged. Successes out of $episodes."
  echo
  echo "| run | last eval at | its hard success (10 episodes) | CEM 250 x 10: hard / training | CEM 1000 x 15: hard / training | TDM policy alone, hard |"
  echo "|---|---|---|---|---|---|"
  printf '%s\n' "${rows[@]}"
} > "$out"
echo "wrote $out"

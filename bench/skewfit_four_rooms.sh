#!/usr/bin/env bash
# Skew-Fit's four-rooms oracle experiment (a benchmark, not a test): entropy of the visited
# states per iteration for several alphas and seeds, two runs at a time, then CSV + PNG +
# summary under docs/results/.
#   bench/skewfit_four_rooms.sh
#   ALPHAS="0 -1" SEEDS="1 2" ITERATIONS=10 bench/skewfit_four_rooms.sh
# Extra flags of the binary (see `skewfit-four-rooms --help`) go in ARGS.
set -euo pipefail
cd "$(dirname "$0")/.."
alphas="${ALPHAS:-0 -0.25 -0.5 -1}"
seeds="${SEEDS:-1 2 3}"
iterations="${ITERATIONS:-30}"
jobs="${JOBS:-2}"
out="${OUT:-docs/results}"
commit="$(bench/commit_label.sh)"
cargo build --release --quiet -p replay-server --bin skewfit-four-rooms
bin="${CARGO_TARGET_DIR:-target}/release/skewfit-four-rooms"
python3 -c "import matplotlib" 2>/dev/null || pip install --quiet matplotlib
work="bench-runs/skewfit-four-rooms"
rm -rf "$work" && mkdir -p "$work"
# A private copy: rebuilding the workspace meanwhile must not change the runs still to start.
cp "$bin" "$work/" && bin="$work/skewfit-four-rooms"
start=$(date +%s)
for alpha in $alphas; do
  for seed in $seeds; do
    echo "$alpha $seed"
  done
done | xargs -P "$jobs" -n 2 sh -c \
  "\"$bin\" --alpha \"\$0\" --seed \"\$1\" --iterations $iterations ${ARGS:-} --out \"$work/run_\$0_\$1.csv\" 2> \"$work/run_\$0_\$1.log\" && echo \"   alpha \$0 seed \$1 done\""
mkdir -p "$out"
{ head -n1 "$(ls "$work"/run_*.csv | head -n1)"; for f in "$work"/run_*.csv; do tail -n +2 "$f"; done; } \
  > "$out/skewfit_four_rooms.csv"
python3 bench/plot_skewfit_four_rooms.py "$out/skewfit_four_rooms.csv" "$out/skewfit_four_rooms.png" \
  --command "bench/skewfit_four_rooms.sh (ALPHAS=\"$alphas\" SEEDS=\"$seeds\" ITERATIONS=$iterations ${ARGS:-})" \
  --commit "$commit" --machine "$(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)" \
  --seconds $(( $(date +%s) - start )) > "$out/skewfit_four_rooms.md"
cat "$out/skewfit_four_rooms.md"

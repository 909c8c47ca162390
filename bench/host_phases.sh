#!/usr/bin/env bash
# How steady one core's arithmetic is on this host (benchmark, not a test): the 256 x 256 x 256
# product's rate in every 100 ms window (`cargo bench -p nets --bench gemm -- --trace`), on
# core 0 alone, on core 1 alone, then on both at once. Nothing else should run meanwhile.
# Writes docs/results/host_phases.{csv,md,png} (OUT_PREFIX overrides).
#   bench/host_phases.sh [SECONDS]     (default 60 per trace, about 3 minutes in all)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
prefix="${OUT_PREFIX:-docs/results/host_phases}"
python3 -c "import matplotlib" 2>/dev/null || python3 -m pip install --quiet matplotlib
bin=$(cargo bench -p nets --bench gemm --no-run --message-format=json 2>/dev/null \
  | python3 -c 'import json,sys
for l in sys.stdin:
    m = json.loads(l)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] == "gemm" and m.get("executable"):
        print(m["executable"])')
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
echo "== core 0 alone ($seconds s)"; taskset -c 0 "$bin" --trace "$seconds" > "$tmp/core0_alone.csv"
echo "== core 1 alone ($seconds s)"; taskset -c 1 "$bin" --trace "$seconds" > "$tmp/core1_alone.csv"
echo "== both cores at once ($seconds s)"
taskset -c 0 "$bin" --trace "$seconds" > "$tmp/core0_both.csv" &
taskset -c 1 "$bin" --trace "$seconds" > "$tmp/core1_both.csv"
wait
python3 bench/host_phases.py "$tmp" "$prefix" "$(bench/commit_label.sh)" \
  "$(bench/cpu_label.sh)" "$seconds"

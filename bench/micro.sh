#!/usr/bin/env bash
# Throughput and latency benchmarks (not tests), written to docs/results/performance.md:
# actor rollout steps/s, learner update times (SAC, RIS), GEMM crates compared, and the
# replay -> learner hand-off of 2048-transition batches through the real processes.
#   bench/micro.sh            (about 3 minutes; run it on an otherwise idle machine)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-docs/results/performance.md}"
bin="${CARGO_TARGET_DIR:-target}/release"
cargo build --release --bins --quiet
tmp="$(mktemp -d)"
cargo bench --quiet -p actor --bench rollout > "$tmp/rollout.txt" 2>/dev/null
cargo bench --quiet -p learner --bench update > "$tmp/update.txt" 2>/dev/null
cargo bench --quiet -p nets --bench gemm > "$tmp/gemm.txt" 2>/dev/null
rm -rf runs/bench-handoff
timeout -s INT 40 "$bin/cluster" --config deploy/configs/bench-handoff.toml --no-train --no-eval 2> "$tmp/handoff.log" || true
# Median over the logged windows of the learner's per-window p50 / p90, and the replay's fill time.
handoff=$(python3 - <<'PY'
import csv, statistics
rows = [r for r in csv.DictReader(open("runs/bench-handoff/learner.csv")) if r["handoff_us_p50"] not in ("NaN", "nan")]
fill = [float(r["fill_us_median"]) for r in csv.DictReader(open("runs/bench-handoff/replay.csv")) if r["fill_us_median"] not in ("NaN", "nan")]
p50 = statistics.median(float(r["handoff_us_p50"]) for r in rows)
p90 = statistics.median(float(r["handoff_us_p90"]) for r in rows)
print(f"median of {len(rows)} windows: p50 {p50:.0f} us, p90 {p90:.0f} us; replay fills one 2048-transition batch in {statistics.median(fill):.0f} us (median)")
PY
)
cpu=$(grep -m1 "model name" /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')
{
  echo "# Throughput and latency"
  echo
  echo "Measured $(date -u +%Y-%m-%d) on ${cpu}, $(nproc) cores, commit $(git rev-parse --short HEAD); command: \`bench/micro.sh\`."
  echo "Single runs on a shared machine: read them as ranges, compare ratios within one table."
  echo
  echo "## Actor (one process, one thread, point U-maze)"
  echo '```'; cat "$tmp/rollout.txt"; echo '```'
  echo
  echo "## Learner update (one thread, networks [256, 256], synthetic batches)"
  echo '```'; cat "$tmp/update.txt"; echo '```'
  echo
  echo "## GEMM at the networks' shapes"
  echo '```'; cat "$tmp/gemm.txt"; echo '```'
  echo
  echo "## Batch hand-off, replay server -> learner (2048 transitions, real processes)"
  echo
  echo "Replay send -> learner receive over iceoryx2, learner in \`--no-train\` mode, with the"
  echo "replay server's credit loop (at most 2 batches at the learner) and one random actor"
  echo "feeding the buffer: ${handoff}."
} > "$out"
rm -rf "$tmp"
echo "wrote $out"

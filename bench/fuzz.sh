#!/usr/bin/env bash
# Coverage-guided fuzzing (cargo-fuzz / libFuzzer) of everything that decodes or validates
# input from outside a process: link messages (framing, header, every payload kind),
# control messages, experiment configs, checkpoint files. Each target runs for a bounded
# time; a crash stops the script with the reproducer under fuzz/artifacts/.
#   bench/fuzz.sh [SECONDS_PER_TARGET]      (default 60; results -> docs/results/fuzz.md)
# Needs cargo-fuzz (installed if missing) and a nightly toolchain for the sanitizer flags;
# without nightly it builds on stable with RUSTC_BOOTSTRAP=1 and no sanitizer.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-60}"
targets=(wire_message control_message config checkpoint)
command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked
if rustup run nightly rustc --version >/dev/null 2>&1; then
  fuzz=(cargo +nightly fuzz)
  sanitizer=address
  rustc_version=$(rustc +nightly --version)
else
  export RUSTC_BOOTSTRAP=1
  fuzz=(cargo fuzz)
  sanitizer=none
  rustc_version="$(rustc --version) with RUSTC_BOOTSTRAP=1"
fi
# Seeds: the project's own configs (the fuzzer mutates from valid ones).
mkdir -p fuzz/corpus/config
cp deploy/configs/*.toml fuzz/corpus/config/
out=docs/results/fuzz.md
{
  echo "# Fuzzing"
  echo
  echo "Measured $(date -u +%Y-%m-%d) on $(nproc) cores ($(uname -m)), $rustc_version."
  echo "Command: \`bench/fuzz.sh $seconds\` (libFuzzer, sanitizer: $sanitizer, $seconds s per target)."
  echo
  echo "| target | what it feeds | runs | coverage (edges) | corpus | crashes |"
  echo "|---|---|---|---|---|---|"
} > "$out.tmp"
declare -A feeds=(
  [wire_message]="bytes from a network link: wire framing, header checks, episode / weights / goal-pool / control validation"
  [control_message]="bincode control messages (statuses, eval reports, acknowledgements)"
  [config]="experiment config TOML text"
  [checkpoint]="checkpoint files (safetensors + checksum)"
)
for t in "${targets[@]}"; do
  log="fuzz/$t.log"
  mkdir -p "fuzz/corpus/$t"
  status=0
  "${fuzz[@]}" run -s "$sanitizer" "$t" "fuzz/corpus/$t" -- -max_total_time="$seconds" \
    -rss_limit_mb=4096 >"$log" 2>&1 || status=$?
  done_line=$(grep -E '^#[0-9]+\s+DONE' "$log" | tail -1 || true)
  runs=$(echo "$done_line" | sed -E 's/^#([0-9]+).*/\1/')
  cov=$(echo "$done_line" | sed -nE 's/.*cov: ([0-9]+).*/\1/p')
  corp=$(echo "$done_line" | sed -nE 's/.*corp: ([0-9]+).*/\1/p')
  crashes=$(ls "fuzz/artifacts/$t" 2>/dev/null | wc -l)
  echo "| \`$t\` | ${feeds[$t]} | ${runs:-?} | ${cov:-?} | ${corp:-?} | $crashes |" >> "$out.tmp"
  echo "$t: runs=${runs:-?} cov=${cov:-?} crashes=$crashes (log: $log)"
  if [ "$status" -ne 0 ] || [ "$crashes" -gt 0 ]; then
    echo "$t failed (status $status): see $log and fuzz/artifacts/$t" >&2
    mv "$out.tmp" "$out"
    exit 1
  fi
done
mv "$out.tmp" "$out"
cat "$out"

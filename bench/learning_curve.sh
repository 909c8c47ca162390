#!/usr/bin/env bash
# Learning benchmark (not a test): trains through the real cluster (replay server, learner,
# one training actor, one eval actor as processes), one run per seed, then writes the
# learning curves as CSV + PNG + a summary under docs/results/.
#   bench/learning_curve.sh CONFIG NAME "TITLE"
#   SEEDS="1 2 3" ENV_STEPS=40000 bench/learning_curve.sh deploy/configs/point-u-ris.toml ris_point_u "RIS, point U-maze"
# KEEP=1 keeps seeds already run to the end under bench-runs/ (add seeds to a result).
# It refuses a tree with uncommitted changes outside docs/results (ALLOW_UNCOMMITTED=1 overrides).
set -euo pipefail
cd "$(dirname "$0")/.."
config="${1:?usage: bench/learning_curve.sh CONFIG NAME TITLE}"
name="${2:?usage: bench/learning_curve.sh CONFIG NAME TITLE}"
title="${3:?usage: bench/learning_curve.sh CONFIG NAME TITLE}"
seeds="${SEEDS:-1 2 3}"
out="${OUT:-docs/results}"
commit="$(bench/commit_label.sh)"
# A run describes one commit: code edited while it builds (or between the seeds of a driver
# that calls this script several times) would train a mix. ALLOW_UNCOMMITTED=1 runs anyway,
# and the pages then say "+uncommitted".
if [[ "$commit" == *+uncommitted && -z "${ALLOW_UNCOMMITTED:-}" ]]; then
  echo "bench/learning_curve.sh: files outside docs/results differ from HEAD ($commit):" >&2
  git status --short -- . ':(exclude)docs/results' >&2
  echo "commit them, run from a worktree (git worktree add), or set ALLOW_UNCOMMITTED=1" >&2
  exit 2
fi
cargo build --release --bins --quiet
# Every seed runs a copy of the binaries and the config of this moment: a build or an edit
# during the benchmark (which can take an hour) would otherwise change them between seeds.
# The launcher starts the roles from its own folder.
bin=$(mktemp -d "${TMPDIR:-/tmp}/learning-curve-bin.XXXXXX")
trap 'rm -rf "$bin"' EXIT
cp "${CARGO_TARGET_DIR:-target}"/release/{cluster,replay-server,learner,actor} "$bin"/
cp "$config" "$bin/config.toml"
python3 -c "import matplotlib" 2>/dev/null || pip install --quiet matplotlib
mkdir -p bench-runs
runs=()
for seed in $seeds; do
  run="${name//_/-}-seed$seed"
  # KEEP=1 reuses a finished run of this seed (its cluster.log is moved in at the end).
  if [ -n "${KEEP:-}" ] && [ -f "bench-runs/$run/cluster.log" ]; then
    echo "== seed $seed: keeping the finished run bench-runs/$run"
    runs+=("bench-runs/$run")
    continue
  fi
  rm -rf "bench-runs/$run"
  extra=()
  [ -n "${ENV_STEPS:-}" ] && extra+=(--env-steps "$ENV_STEPS")
  echo "== seed $seed: run $run"
  start=$(date +%s)
  "$bin/cluster" --config "$bin/config.toml" --run "$run" --run-dir bench-runs --seed "$seed" "${extra[@]}" \
    2> "bench-runs/$run.log" || { tail -20 "bench-runs/$run.log"; exit 1; }
  mv "bench-runs/$run.log" "bench-runs/$run/cluster.log"
  # What made this seed, for the page (a kept seed may be from another commit or CPU).
  echo "$commit" > "bench-runs/$run/commit"
  grep -m1 '^model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //' > "bench-runs/$run/cpu" || true
  echo "   took $(( $(date +%s) - start )) s"
  runs+=("bench-runs/$run")
done
mkdir -p "$out"
python3 bench/plot_learning_curve.py --name "$name" --title "$title" --out "$out" --commit "$commit" \
  --command "SEEDS=\"$seeds\"${ENV_STEPS:+ ENV_STEPS=$ENV_STEPS} bench/learning_curve.sh $config $name \"$title\"" "${runs[@]}"

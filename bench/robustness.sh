#!/usr/bin/env bash
# Long mutation runs of every parser of outside input (config files, control messages,
# payload layouts, checkpoints): the CI runs 20 000 mutations per target, this script
# ITERS (default 2 000 000). A stable-toolchain stand-in for cargo-fuzz, which needs nightly.
#   bench/robustness.sh            ITERS=200000 bench/robustness.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export ROBUSTNESS_ITERS="${ITERS:-2000000}"
start=$(date +%s)
cargo test --release -p wire -p nets --test robustness -- --nocapture
echo "robustness: $ROBUSTNESS_ITERS mutations per target, no panic, $(( $(date +%s) - start )) s"

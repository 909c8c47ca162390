#!/usr/bin/env bash
# The project's whole test suite: format and lint checks, then every unit and integration
# test (the integration tests spawn the role binaries, so those are built first).
set -euo pipefail
cd "$(dirname "$0")/.."
./deploy/setup.sh
cargo fmt --all -- --check
cargo clippy --release --all-targets --quiet -- -D warnings
cargo build --release --bins --quiet
cargo test --release --workspace

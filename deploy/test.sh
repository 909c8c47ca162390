#!/usr/bin/env bash
# The project's whole test suite: format and lint checks, then every unit and integration
# test (the integration tests spawn the role binaries, so those are built first), then the
# Python tests.
#   deploy/test.sh           what CI runs (no zenoh: the two-namespace bridge test is ignored)
#   deploy/test.sh --zenoh   also builds the zenoh bridge (~6 min cold), lints and tests it,
#                            and runs the two-namespace test with it (needs root)
set -euo pipefail
cd "$(dirname "$0")/.."
zenoh=false
for arg in "$@"; do
  case "$arg" in
    --zenoh) zenoh=true ;;
    *) echo "unknown argument: $arg (known: --zenoh)" >&2; exit 2 ;;
  esac
done
./deploy/setup.sh
cargo fmt --all -- --check
.venv/bin/ruff format --check --quiet .
.venv/bin/ruff check --quiet .
cargo clippy --release --all-targets --quiet -- -D warnings
# The Python extension is not a default member (it does not link as a test binary).
cargo clippy --release --quiet -p gcrl-native -- -D warnings
# nets without its `avx512` feature: the kernels an AVX2-only CPU runs (tested below).
cargo clippy --release --all-targets --quiet -p nets --no-default-features -- -D warnings
cargo build --release --bins --quiet
# Without --zenoh only the default members (every crate but the bridge) are tested.
if $zenoh; then
  cargo clippy --release --all-targets --quiet -p bridge -- -D warnings
  cargo build --release --quiet -p bridge
  cargo test --release --workspace -- --include-ignored
else
  cargo test --release
fi
# nets' tests once more on the AVX2 paths, whatever this CPU has beyond them.
cargo test --release --quiet -p nets --no-default-features
# The Python tests (the gcrl package setup.sh installed; TensorBoard files read back by
# TensorBoard's reader and tbparse).
.venv/bin/python -m pytest -q python/tests

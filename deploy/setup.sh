#!/usr/bin/env bash
# Installs what a fresh machine lacks for building and running the project. Idempotent.
# Needs: a Rust toolchain (cargo) and a C compiler (iceoryx2 builds a little C).
set -euo pipefail
if ! command -v cargo >/dev/null 2>&1; then
  echo "cargo not found: install a Rust toolchain (https://rustup.rs) first" >&2
  exit 1
fi
if ! command -v cc >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && apt-get install -y -qq build-essential >/dev/null
  else
    echo "no C compiler found: install gcc or clang" >&2
    exit 1
  fi
fi
# The Python test suite's packages, in a virtual environment of the checkout (.venv).
if ! command -v python3 >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && apt-get install -y -qq python3 python3-venv >/dev/null
  else
    echo "python3 not found: install CPython 3.9 or newer" >&2
    exit 1
  fi
fi
requirements=python/requirements-test.txt
if ! cmp -s "$requirements" .venv/.installed 2>/dev/null; then
  # Debian's python3 makes virtual environments only with its python3-venv package.
  if ! python3 -m venv .venv && command -v apt-get >/dev/null 2>&1; then
    apt-get update -qq && apt-get install -y -qq python3-venv >/dev/null
    python3 -m venv .venv
  fi
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r "$requirements"
  cp "$requirements" .venv/.installed
fi
# The gcrl package (python/: the Rust environments for gymnasium, checkpoint policies), an
# abi3 wheel built by maturin from the project's crates; rebuilt when its sources changed.
stamp=.venv/.gcrl-wheel
if [ ! -f "$stamp" ] || [ -n "$(find python config envs wire actor transport nets -newer "$stamp" \( -name '*.rs' -o -name '*.py' -o -name '*.toml' \) -print -quit)" ]; then
  rm -rf target/wheels
  (cd python && ../.venv/bin/maturin build --release --quiet -o ../target/wheels)
  .venv/bin/python -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps target/wheels/gcrl-*.whl
  touch "$stamp"
fi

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

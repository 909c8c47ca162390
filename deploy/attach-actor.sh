#!/usr/bin/env bash
# Attaches one more training actor to a running cluster:
#   deploy/attach-actor.sh [--run-dir DIR] RUN [ID] [actor flags...]
# It reads the run's effective config (DIR/RUN/config.toml, written by the launcher; DIR is
# `runs` unless the cluster was started with another --run-dir) and joins at once: it gets
# the current weights on arrival and its episodes go to the same replay server. A run on a
# gymnasium environment gets a Python actor (`python -m gcrl.actor`, with the run's
# `[env.gymnasium] python`), any other the Rust one. Stop it with Ctrl-C; the run goes on.
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: deploy/attach-actor.sh [--run-dir DIR] RUN [ID] [actor flags...]"
run_dir=runs
if [ "${1:-}" = "--run-dir" ]; then
  [ $# -ge 2 ] || { echo "--run-dir needs a directory ($usage)" >&2; exit 2; }
  run_dir="$2"
  shift 2
fi
[ $# -ge 1 ] && [[ "$1" != -* ]] || { echo "$usage" >&2; exit 2; }
run="$1"
shift
# The ID, when given, is a number; anything else (a flag) leaves it to be drawn.
id=$((1000 + RANDOM % 9000))
if [ $# -gt 0 ] && [[ "$1" != -* ]]; then
  [[ "$1" =~ ^[0-9]+$ ]] || { echo "ID must be a number, got '$1' ($usage)" >&2; exit 2; }
  id="$1"
  shift
fi
config="$run_dir/$run/config.toml"
[ -f "$config" ] || { echo "no running cluster named '$run' (missing $config)" >&2; exit 2; }
# The string value of KEY in [SECTION] of the launcher's config (which it writes one
# `key = value` a line).
value() {
  awk -v section="[$1]" -v key="$2" '
    /^\[/ { inside = ($0 == section) }
    inside && $1 == key && $2 == "=" { sub(/^[^=]*= */, ""); gsub(/^"|"$/, ""); print; exit }
  ' "$config"
}
flags=(--config "$config" --run "$run" --run-dir "$run_dir" --id "$id")
if [ "$(value env kind)" = gymnasium ]; then
  python="$(value env.gymnasium python)"
  exec "${python:-.venv/bin/python}" -m gcrl.actor "${flags[@]}" "$@"
fi
cargo build --release --bins --quiet
exec "${CARGO_TARGET_DIR:-target}/release/actor" "${flags[@]}" "$@"

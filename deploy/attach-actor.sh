#!/usr/bin/env bash
# Attaches one more training actor to a running cluster:
#   deploy/attach-actor.sh RUN [ID] [actor flags...]
# It reads the run's effective config (runs/RUN/config.toml, written by the launcher) and
# joins at once: it gets the current weights on arrival and its episodes go to the same
# replay server. Stop it with Ctrl-C; the run goes on.
set -euo pipefail
cd "$(dirname "$0")/.."
usage="usage: deploy/attach-actor.sh RUN [ID] [actor flags...]"
run="${1:?$usage}"
shift
# The ID, when given, is a number; anything else (a flag) leaves it to be drawn.
id=$((1000 + RANDOM % 9000))
if [ $# -gt 0 ] && [[ "$1" != -* ]]; then
  [[ "$1" =~ ^[0-9]+$ ]] || { echo "ID must be a number, got '$1' ($usage)" >&2; exit 2; }
  id="$1"
  shift
fi
config="runs/$run/config.toml"
[ -f "$config" ] || { echo "no running cluster named '$run' (missing $config)" >&2; exit 2; }
cargo build --release --bins --quiet
exec "${CARGO_TARGET_DIR:-target}/release/actor" --config "$config" --run "$run" --id "$id" "$@"

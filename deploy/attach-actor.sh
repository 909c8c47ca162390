#!/usr/bin/env bash
# Attaches one more training actor to a running cluster:
#   deploy/attach-actor.sh RUN [ID] [actor flags...]
# It reads the run's effective config (runs/RUN/config.toml, written by the launcher) and
# joins at once: it gets the current weights on arrival and its episodes go to the same
# replay server. Stop it with Ctrl-C; the run goes on.
set -euo pipefail
cd "$(dirname "$0")/.."
run="${1:?usage: deploy/attach-actor.sh RUN [ID] [actor flags...]}"
id="${2:-$((1000 + RANDOM % 9000))}"
shift; [ $# -gt 0 ] && shift
config="runs/$run/config.toml"
[ -f "$config" ] || { echo "no running cluster named '$run' (missing $config)" >&2; exit 2; }
cargo build --release --bins --quiet
exec "${CARGO_TARGET_DIR:-target}/release/actor" --config "$config" --run "$run" --id "$id" "$@"

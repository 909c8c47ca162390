#!/usr/bin/env bash
# Starts a local training cluster from an experiment config:
#   deploy/cluster.sh [CONFIG] [cluster flags...]      (default: deploy/configs/point-u-sac.toml)
# Builds the role binaries if needed, then runs the launcher, which starts the replay server,
# the learner, N actors and one eval actor, shows progress, and on Ctrl-C or at the step
# budget stops every process and removes the run's shared memory. Logs, metrics (CSV) and the
# learner checkpoint land under runs/<run name>/.
set -euo pipefail
cd "$(dirname "$0")/.."
./deploy/setup.sh
# The config is optional: flags alone (deploy/cluster.sh --env-steps 5000) use the default.
config="deploy/configs/point-u-sac.toml"
if [ $# -gt 0 ] && [ "${1#-}" = "$1" ]; then
  config="$1"
  shift
fi
cargo build --release --bins --quiet
exec "${CARGO_TARGET_DIR:-target}/release/cluster" --config "$config" "$@"

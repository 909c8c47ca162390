#!/usr/bin/env bash
# Cores each role of a cluster uses (not a test): CPU time (utime + stime from /proc) of
# every role over a steady window, divided by the window's wall time, and the run's env
# steps per second. The shares in config/src/learner.rs (what `learner.threads = "auto"`
# leaves to the other roles) were measured with it.
#   bench/role_cores.sh [CONFIG] [THREADS] [WINDOW_S]   (defaults: point-u-sac.toml, 2, 30)
set -euo pipefail
cd "$(dirname "$0")/.."
cfg="${1:-deploy/configs/point-u-sac.toml}"
threads="${2:-2}"
window="${3:-30}"
[ -f "$cfg" ] || { echo "no config file $cfg" >&2; exit 2; }
[[ "$threads" =~ ^[0-9]+$ && "$window" =~ ^[0-9]+$ ]] || { echo "THREADS and WINDOW_S are whole numbers" >&2; exit 2; }
cargo build --release --bins --quiet
dir=$(mktemp -d "${TMPDIR:-/tmp}/role-cores.XXXXXX")
trap 'kill -INT "$launcher" 2>/dev/null; wait "$launcher" 2>/dev/null; rm -rf "$dir"' EXIT
# The config with the learner's thread count set (a [learner] section is added if missing).
if grep -q '^\[learner\]' "$cfg"; then
  sed "s/^\[learner\]$/[learner]\nthreads = $threads/" "$cfg" > "$dir/config.toml"
else
  { cat "$cfg"; printf '[learner]\nthreads = %s\n' "$threads"; } > "$dir/config.toml"
fi
run="role-cores-$$"
target/release/cluster --config "$dir/config.toml" --run "$run" --run-dir "$dir" \
  --env-steps 1000000000 > "$dir/cluster.log" 2>&1 &
launcher=$!
sleep 25  # past the random-action phase and the first batches
ticks() { awk '{print $14 + $15}' "/proc/$1/stat"; }
steps() { grep -o 'env_steps=[0-9]*' "$dir/cluster.log" | tail -1 | cut -d= -f2; }
roles=$(grep -o 'role="[a-z0-9-]*" pid=[0-9]*' "$dir/cluster.log" | tr -d '"' | sort -u)
declare -A start
while read -r r; do p=${r##*pid=}; start[$p]=$(ticks "$p"); done <<< "$roles"
s0=$(steps); t0=$(date +%s.%N)
sleep "$window"
s1=$(steps); t1=$(date +%s.%N)
hz=$(getconf CLK_TCK)
cpu=$(lscpu | sed -n 's/^Model name: *//p')
echo "config $cfg, learner threads $threads, ${window} s window, $cpu, $(nproc) cores"
awk -v a="$s0" -v b="$s1" -v t0="$t0" -v t1="$t1" 'BEGIN { printf "env steps/s %.1f\n", (b - a) / (t1 - t0) }'
while read -r r; do
  p=${r##*pid=}; name=${r%% *}; name=${name#role=}
  awk -v n="$name" -v a="${start[$p]}" -v b="$(ticks "$p")" -v hz="$hz" -v t0="$t0" -v t1="$t1" \
    'BEGIN { printf "  %-14s %.3f cores\n", n, (b - a) / hz / (t1 - t0) }'
done <<< "$roles"

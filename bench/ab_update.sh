#!/usr/bin/env bash
# A/B of two builds of the learner's update benchmark, alternated back to back so that the
# host's drift hits both alike (the way docs/results/ris_vs_torch.md measures a change):
#   bench/ab_update.sh BENCH_A BENCH_B [ROUNDS] [BENCH ARGS...]
# BENCH_A / BENCH_B: `update` bench executables, e.g. from `cargo bench -p learner --bench
# update --no-run` at each commit (copy the printed executable away before rebuilding).
# Prints each round's medians and the median ratio B / A of the per-update times.
set -euo pipefail
[ $# -ge 2 ] || { sed -n 2,7p "$0"; exit 2; }
a="$1"; b="$2"; rounds="${3:-10}"; shift $(( $# < 3 ? $# : 3 ))
args=("$@"); [ ${#args[@]} -gt 0 ] || args=(256 --only "state 31")
for bin in "$a" "$b"; do [ -x "$bin" ] || { echo "ab_update: $bin is not an executable" >&2; exit 2; }; done
median() { "$1" "${args[@]}" | grep -o "median *[0-9.]*" | grep -o "[0-9.]*$"; }
for _ in $(seq "$rounds"); do echo "$(median "$a") $(median "$b")"; done | python3 -c '
import statistics, sys
rows = [tuple(map(float, l.split())) for l in sys.stdin]
r = [b / a for a, b in rows]
print("A ms:", " ".join(f"{a:.2f}" for a, _ in rows))
print("B ms:", " ".join(f"{b:.2f}" for _, b in rows))
print(f"median B/A {statistics.median(r):.3f} (min {min(r):.3f}, max {max(r):.3f}, {len(r)} rounds)")'

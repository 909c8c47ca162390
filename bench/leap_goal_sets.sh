#!/usr/bin/env bash
# RIS Figure 7 with LEAP after training (benchmark, not a test): each goal of a maze's
# increasing-horizon set planned with K subgoals and with K scaled to the goal's shortest
# path from the start (`leap.goal_set_subgoals`), on the final checkpoints of learning-curve
# runs (bench-runs/<run>/learner.safetensors), EPISODES episodes per goal and rule.
#   bench/leap_goal_sets.sh OUT.md EPISODES bench-runs/fig6-leap-point-omega-60k-seed{1,2,3}
# KEEP=1 reuses a run's earlier probe (bench-runs/<run>/goal_set_probe.txt).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:?usage: bench/leap_goal_sets.sh OUT.md EPISODES RUN_DIR...}"
episodes="${2:?usage: bench/leap_goal_sets.sh OUT.md EPISODES RUN_DIR...}"
shift 2
[ $# -gt 0 ] || { echo "usage: bench/leap_goal_sets.sh OUT.md EPISODES RUN_DIR..." >&2; exit 2; }
commit="$(bench/commit_label.sh)"
cargo build --release -p actor --example leap_probe --quiet
for run in "$@"; do
  [ -f "$run/learner.safetensors" ] || { echo "$run: no learner.safetensors" >&2; exit 2; }
  probe="$run/goal_set_probe.txt"
  if [ -n "${KEEP:-}" ] && [ -s "$probe" ]; then
    echo "== $run: keeping $probe"
    continue
  fi
  echo "== $run: $episodes episodes per goal and rule"
  "${CARGO_TARGET_DIR:-target}/release/examples/leap_probe" "$run" "$episodes" > "$probe.tmp"
  mv "$probe.tmp" "$probe"
done
python3 - "$out" "$commit" "$episodes" "$@" <<'PY'
import re, sys
out, commit, episodes, runs = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
line = re.compile(r"goal set (\d+): K = (\d+): (\d+)/(\d+); K = (\d+) \(by path length\): (\d+)/(\d+)")
per_run = {}
for run in runs:
    rows = [line.match(l) for l in open(f"{run}/goal_set_probe.txt")]
    per_run[run] = [tuple(int(x) for x in m.groups()) for m in rows if m]
goals = sorted({r[0] for rows in per_run.values() for r in rows})
def rate(rows, goal, i):  # pooled successes / episodes of one rule over the runs
    hits = [(r[i], r[i + 1]) for r in rows if r[0] == goal]
    return sum(h for h, _ in hits) / sum(n for _, n in hits)
everything = [r for rows in per_run.values() for r in rows]
k = everything[0][1]
with open(out, "w") as f:
    f.write("# LEAP on the goal set after training: K subgoals for every goal, or K scaled to the goal's path length\n\n")
    f.write(f"- Command: `bench/leap_goal_sets.sh {out} {episodes} {' '.join(runs)}`\n")
    f.write(f"- Commit {commit}; the checkpoints are each run's last (`learner.safetensors`)\n")
    f.write(f"- {episodes} planned episodes per goal, rule and run (deterministic policy; goals drawn in each goal's box)\n\n")
    f.write("| goal | K (fixed) | success, fixed | K (by path length) | success, by path length |\n|---|---|---|---|---|\n")
    for g in goals:
        kg = next(r[4] for r in everything if r[0] == g)
        f.write(f"| {g} | {k} | {rate(everything, g, 2):.2f} | {kg} | {rate(everything, g, 5):.2f} |\n")
    f.write("\nPer run, successful episodes with K fixed / by path length:\n\n")
    for run, rows in per_run.items():
        f.write(f"- `{run}`: " + ", ".join(f"goal {r[0]} {r[2]} / {r[5]} of {r[3]}" for r in rows) + "\n")
print(f"wrote {out}")
PY

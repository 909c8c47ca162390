#!/usr/bin/env bash
# The cluster's default run against stable-baselines3 SAC + HER on the same machine, one
# command (benchmark, not a test; issue 19): env+train steps per second of each, and their
# ratio. SB3: gymnasium-robotics PointMaze_UMaze-v3, batch 256, [256, 256], one update per
# step, one thread (bench/sb3_her_speed.py). The cluster: deploy/configs/point-u-sac.toml
# (the same batch, networks and update ratio) with its default threads, measured from
# progress.csv between the end of its random phase and the budget.
#   bench/sb3_vs_cluster.sh            (about 5 minutes; an idle machine helps)
#   ISA=avx2 bench/sb3_vs_cluster.sh   (both sides' products on their AVX2 paths on an AVX-512
#                                       CPU: the learner built without nets' `avx512` feature,
#                                       in target/avx2; PyTorch and its MKL capped at AVX2 by
#                                       their own switches. The actors' one-row policy forward
#                                       keeps its AVX-512 kernel.)
# Installs its Python packages into bench-runs/sb3-venv. Writes docs/results/sb3_vs_cluster.md
# (OUT=docs/results/other.md writes elsewhere, e.g. one page per CPU).
set -euo pipefail
cd "$(dirname "$0")/.."
venv=bench-runs/sb3-venv
if ! "$venv/bin/python" -c "import stable_baselines3, gymnasium_robotics, mujoco, torch" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install --quiet --disable-pip-version-check torch stable-baselines3 gymnasium-robotics mujoco
fi
sb3_steps="${SB3_STEPS:-4000}"
cluster_steps="${CLUSTER_STEPS:-16000}"
case "${ISA:-native}" in
  native)
    cargo build --release --bins --quiet ;;
  avx2)
    # A separate target folder: the default build's binaries stay as they are.
    export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}/avx2"
    export ATEN_CPU_CAPABILITY=avx2 MKL_ENABLE_INSTRUCTIONS=AVX2
    cargo build --release --bins --quiet
    # Last, so that it replaces the learner the workspace build made.
    cargo build --release --quiet -p learner --bin learner --no-default-features ;;
  *) echo "sb3_vs_cluster: ISA=$ISA: expected native or avx2" >&2; exit 2 ;;
esac
bins="${CARGO_TARGET_DIR:-target}/release"
echo "== stable-baselines3 ($sb3_steps steps, 1000 of them random)"
sb3=$("$venv/bin/python" bench/sb3_her_speed.py --steps "$sb3_steps" --learning-starts 1000 | tail -1)
echo "   $sb3"
echo "== the cluster ($cluster_steps steps)"
run="sb3-compare-$$"
"$bins/cluster" --config deploy/configs/point-u-sac.toml --run "$run" --run-dir bench-runs \
  --env-steps "$cluster_steps" 2> "bench-runs/$run.log" || { tail -20 "bench-runs/$run.log"; exit 1; }
python3 - "$sb3" "bench-runs/$run" "$sb3_steps" "$cluster_steps" <<'PY'
import csv, json, os, platform, subprocess, sys, tomllib
sb3 = json.loads(sys.argv[1])
run, sb3_steps, cluster_steps = sys.argv[2], sys.argv[3], sys.argv[4]
config = tomllib.load(open(os.path.join(run, "config.toml"), "rb"))
start = max(config["actor"]["random_steps"], config["replay"]["min_size_to_sample"])
rows = [r for r in csv.DictReader(open(os.path.join(run, "progress.csv")))]
train = [r for r in rows if int(r["env_steps"]) > start and int(r["updates"]) > 0]
first, last = train[0], train[-1]
steps = int(last["env_steps"]) - int(first["env_steps"])
seconds = float(last["elapsed_s"]) - float(first["elapsed_s"])
updates = int(last["updates"]) - int(first["updates"])
ours = steps / seconds
ratio = ours / sb3["steps_per_s"]
cpu = subprocess.run(["bench/cpu_label.sh"], capture_output=True, text=True).stdout.strip()
commit = subprocess.run(["bench/commit_label.sh"], capture_output=True, text=True).stdout.strip()
line = (f"cluster {ours:.1f} env+train steps/s ({updates / seconds:.1f} updates/s) vs "
        f"stable-baselines3 {sb3['steps_per_s']:.1f}: {ratio:.2f}x")
print(line)
out = os.environ.get("OUT", "docs/results/sb3_vs_cluster.md")
isa = os.environ.get("ISA", "native")
prefix = f"OUT={out} " if "OUT" in os.environ else ""
if isa != "native":
    prefix = f"ISA={isa} " + prefix
    cpu += f", both sides on their {isa.upper()} paths (ISA={isa})"
with open(out, "w") as f:
    f.write("# The cluster's default run vs stable-baselines3 SAC + HER (env+train steps/s)\n\n")
    f.write(f"- Command: `{prefix}SB3_STEPS={sb3_steps} CLUSTER_STEPS={cluster_steps} bench/sb3_vs_cluster.sh`\n")
    f.write(f"- Machine: {cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; "
            f"commit {commit}; torch {sb3['torch']}, "
            f"stable-baselines3 {sb3['sb3']}\n")
    f.write("- stable-baselines3: SAC + HerReplayBuffer (future, 4 sampled goals) on "
            "gymnasium-robotics `PointMaze_UMaze-v3`, batch 256, [256, 256], train_freq 1, "
            "gradient_steps 1, torch on 1 thread; timed after its 1000 random steps\n")
    f.write(f"- The cluster: `deploy/configs/point-u-sac.toml` (batch 256, [256, 256], one update "
            f"per step), default `[learner] threads`; timed from progress.csv between "
            f"{first['env_steps']} and {last['env_steps']} env steps (after its {start} random steps)\n\n")
    f.write("| | env+train steps/s |\n|---|---|\n")
    f.write(f"| stable-baselines3 | {sb3['steps_per_s']:.1f} |\n")
    f.write(f"| this cluster | {ours:.1f} |\n")
    f.write(f"| ratio | **{ratio:.2f}x** (target >= 5x) |\n\n")
    f.write("The two environments differ (MuJoCo's point in gymnasium-robotics' U-maze vs this "
            "project's point mass); both are cheap next to the update, which dominates each "
            "side's step.\n")
print(f"wrote {out}")
PY

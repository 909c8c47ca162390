"""Writes docs/results/env_throughput.md from the CSVs of bench/env_throughput.sh.
python3 bench/env_throughput_report.py THROUGHPUT_CSV ACCURACY_CSV COMMAND"""

import csv
import glob
import os
import statistics
import subprocess
import sys

tp_path, acc_path, command = sys.argv[1:4]
rows = list(csv.DictReader(open(tp_path)))
acc = list(csv.DictReader(open(acc_path)))


def sh(cmd):
    return subprocess.run(["sh", "-c", cmd], capture_output=True, text=True).stdout.strip()


cpu = sh("lscpu | grep 'Model name' | sed 's/.*: *//'")
flags = sh("grep -m1 '^flags' /proc/cpuinfo")
avx512 = "yes (avx512f)" if " avx512f" in flags else "no"
avx2 = "avx2" in flags
rapier = sh("grep -A1 'name = \"rapier3d\"' Cargo.lock | sed -n 's/version = \"\\(.*\\)\"/\\1/p'")
rustc = sh("rustc --version")
mjver = sh("python3 -c 'import mujoco; print(mujoco.__version__)'")
lib = glob.glob(
    os.path.join(
        sh("python3 -c 'import mujoco, os; print(os.path.dirname(mujoco.__file__))'"),
        "libmujoco.so*",
    )
)
mj_simd = "unknown"
if lib and sh("command -v objdump"):
    dis = sh(f"objdump -d {lib[0]} | grep -cE 'ymm' ; objdump -d {lib[0]} | grep -c zmm").split()
    if len(dis) == 2:
        mj_simd = f"{'AVX (ymm)' if int(dis[0]) else 'no ymm'}, {'AVX-512 (zmm)' if int(dis[1]) else 'no AVX-512 (zmm)'} instructions"

by_round = {}
for r in rows:
    by_round.setdefault(r["round"], {})[f"{r['sim']}:{r['env']}"] = r
rounds = sorted(by_round, key=int)
keys = list(dict.fromkeys(f"{r['sim']}:{r['env']}" for r in rows))


def med(key, col):
    return statistics.median(float(by_round[k][key][col]) for k in rounds if key in by_round[k])


def ratios(a, b, col="steps_per_s"):
    return [
        float(by_round[k][a][col]) / float(by_round[k][b][col])
        for k in rounds
        if a in by_round[k] and b in by_round[k]
    ]


def ratio(a, b, col="steps_per_s"):
    x = ratios(a, b, col)
    return statistics.median(x), min(x), max(x)


def acc_row(sim, dt, horizon, what=None):
    for a in acc:
        if (
            a["sim"] == sim
            and abs(float(a["physics_dt"]) - dt) < 1e-9
            and abs(float(a["horizon_s"]) - horizon) < 1e-9
            and (what is None or a["config"] == what)
        ):
            return a
    return None


first = rows[0]
L = [
    "# Environment throughput: rapier3d ant vs MuJoCo Ant-v5, like for like",
    "",
    f"Machine: {cpu} ({os.cpu_count()} cores, shared with other work), AVX-512: {avx512}, AVX2: {'yes' if avx2 else 'no'}.",
    f"Each side pinned to one core (`taskset -c 0`), {len(rounds)} interleaved rounds of RUN_SECONDS per configuration; within a",
    "round the two halves of each compared pair run back to back, and the order reverses every other round. The machine",
    "is shared and noisy, so only ratios within a round are trusted: ratios are the median of the per-round ratios, with",
    "their range.",
    f"Command: `{command}` (raw numbers: `env_throughput.csv`, `env_throughput_accuracy.csv`).",
    f"Builds: rapier3d {rapier} (features dim3, f32, no `simd-*`), {rustc}, release profile, no `target-cpu` (baseline",
    f"x86-64, SSE2); MuJoCo {mjver} from PyPI (`libmujoco` contains {mj_simd}).",
    "",
    "## What one environment step is",
    "",
    "- **rapier ant** (`envs::AntMaze`, U-maze, `cargo bench -p envs --bench throughput`): `frame_skip` physics steps of",
    "  `physics_dt`, each with 10 solver substeps (`num_solver_iterations`, so 5 ms substeps at 0.05 s) and the motors /",
    "  limit springs set before each physics step, then the 31-number observation. Bodies: torso sphere + 8 capsule links",
    "  (impulse joints), colliding with a floor box and the maze's wall boxes. Uniformly random actions drawn before",
    "  timing; every 600 steps a reset builds a fresh world (as a training actor runs it). f32.",
    "- **MuJoCo Ant-v5** (gymnasium's `ant.xml`: gear 150, armature 1, RK4, `timestep` 0.01, Newton solver, up to 100",
    "  iterations, tolerance 1e-8): `frame_skip` calls of `mj_step` inside `mujoco.rollout.rollout` (the whole 600-step",
    "  episode in C, one episode per call, one `MjData` so one thread, full state written after each physics step); starts",
    "  from Ant-v5's reset distribution; uniformly random actions held `frame_skip` physics steps; no observation, reward",
    '  or termination. f64. `gym_python` is `gymnasium.make("Ant-v5").step` with the interpreter in the loop, for reference.',
    "- The two models share the geometry, density, friction and joint ranges, but not the actuation: MuJoCo's is",
    "  torque = 150 x action on joints with armature 1 and damping 1; rapier's is a damped velocity motor with torque",
    "  10 x action (the RIS reference model; see `envs/src/ant.rs`). So the two move differently under the same action",
    "  distribution; the reference path lengths below give the scale of motion.",
    "",
    "## Throughput",
    "",
    "| simulator | configuration | simulated s per env step | physics step (s) x frame skip | substeps per physics step | median env steps/s | median simulated s per wall s |",
    "|---|---|---|---|---|---|---|",
]
for k in keys:
    r = next(x for x in rows if f"{x['sim']}:{x['env']}" == k)
    sub = "RK4 (4 evaluations)" if r["substeps"] == "rk4" else f"{r['substeps']} solver substeps"
    L.append(
        f"| {r['sim']} | {r['env']} | {r['sim_s_per_step']} | {r['physics_dt']} x {r['frame_skip']} | {sub} | "
        f"{med(k, 'steps_per_s'):.0f} | {med(k, 'sim_s_per_s'):.0f} |"
    )

pairs = [
    (
        "Ant-v5 control step (0.05 s per env step); rapier at its physics step",
        "rapier:ant_maze_u_dt0.05x1",
        "mujoco:ant_v5_rollout_dt0.01x5",
        0.05,
        0.01,
    ),
    (
        "Ant-v5 control step (0.05 s); rapier at MuJoCo's physics step too",
        "rapier:ant_maze_u_dt0.01x5",
        "mujoco:ant_v5_rollout_dt0.01x5",
        0.01,
        0.01,
    ),
    (
        "rapier's configured step (0.15 s); MuJoCo at Ant-v5's timestep (frame skip 15)",
        "rapier:ant_maze_u_dt0.05x3",
        "mujoco:ant_v5_rollout_dt0.01x15",
        0.05,
        0.01,
    ),
    (
        "rapier's configured step (0.15 s); MuJoCo at the same physics step and frame skip (0.05 s x 3)",
        "rapier:ant_maze_u_dt0.05x3",
        "mujoco:ant_v5_rollout_dt0.05x3",
        0.05,
        0.05,
    ),
]
L += [
    "",
    "## Ratios (rapier / MuJoCo, same simulated time per env step, so per step = per simulated second)",
    "",
    "Accuracy columns: median torso position error after 0.15 s against the same simulator at a 10x smaller step",
    "(definition below); smaller is better.",
    "",
    "| comparison | rapier / MuJoCo (median) | range over rounds | per round | rapier torso error at 0.15 s (m) | MuJoCo torso error at 0.15 s (m) |",
    "|---|---|---|---|---|---|",
]
for name, a, b, rdt, mdt in pairs:
    if not all(a in by_round[k] and b in by_round[k] for k in rounds):
        continue
    m, lo, hi = ratio(a, b)
    ra, ma = acc_row("rapier", rdt, 0.15), acc_row("mujoco", mdt, 0.15)
    per = ", ".join(f"{x:.2f}" for x in ratios(a, b))
    L.append(
        f"| {name} | {m:.2f} | {lo:.2f} - {hi:.2f} | {per} | {float(ra['pos_err_m']):.4f} | {float(ma['pos_err_m']):.4f} |"
    )
gp = ("mujoco:ant_v5_rollout_dt0.01x5", "mujoco:ant_v5_gym_python_dt0.01x5")
if all(g in by_round[k] for k in rounds for g in gp):
    m, lo, hi = ratio(*gp)
    per = ", ".join(f"{x:.2f}" for x in ratios(*gp))
    L.append(
        f"| MuJoCo Ant-v5: `mujoco.rollout` / gymnasium's Python `step` (the interpreter's share) | {m:.2f} | {lo:.2f} - {hi:.2f} | {per} | | |"
    )
L += [
    "",
    "A run that the other work on the machine stalled shows as one outlying round (e.g. a ratio several times the",
    "others); the median ignores it.",
]

# A computed summary, placed after the header.
summary = []
if all(a in by_round[k] and b in by_round[k] for k in rounds for _, a, b, _, _ in pairs):
    e = {
        (sim, dt): float(acc_row(sim, dt, 0.15)["pos_err_m"])
        for sim, dt in [("rapier", 0.05), ("rapier", 0.01), ("mujoco", 0.01), ("mujoco", 0.05)]
    }
    r = [ratio(a, b)[0] for _, a, b, _, _ in pairs]
    summary = [
        "## Summary",
        "",
        f"At the same simulated time per environment step, rapier at its configured 0.05 s physics step runs {r[0]:.2f}x",
        f"(0.05 s control step) and {r[2]:.2f}x (0.15 s control step) as many steps per second as MuJoCo Ant-v5 at its 0.01 s",
        f"timestep, but its convergence error after 0.15 s is {e[('rapier', 0.05)] / e[('mujoco', 0.01)]:.0f}x MuJoCo's"
        f" ({e[('rapier', 0.05)] * 1000:.0f} mm vs {e[('mujoco', 0.01)] * 1000:.1f} mm). At equal physics steps rapier is slower:"
        f" {r[1]:.2f}x at 0.01 s (error {e[('rapier', 0.01)] * 1000:.1f} mm vs",
        f"{e[('mujoco', 0.01)] * 1000:.1f} mm) and {r[3]:.2f}x at 0.05 s (error {e[('rapier', 0.05)] * 1000:.0f} mm vs"
        f" {e[('mujoco', 0.05)] * 1000:.0f} mm; MuJoCo's joint error and limit overshoot there are the larger ones, see below).",
        "",
    ]
L[L.index("## What one environment step is") : L.index("## What one environment step is")] = summary

L += [
    "",
    "## Physics accuracy (convergence error)",
    "",
    "Definition (the same on both sides): from the rapier ant's reset pose (torso at 0.565 m, hips 0, ankles +-1 rad,",
    "at rest, open floor), 32 sequences of uniformly random actions, each action held 0.15 s (a whole number of both",
    "control steps, so one action signal serves every configuration and the error depends only on the physics step).",
    "Each simulator runs each sequence at physics step dt and at dt/10 (rapier: same 10 substeps, so substeps are 10x",
    "shorter too); the error at horizon h is the distance between the two torso positions at time h (median and 90th",
    "percentile over sequences), and the RMS over the 8 hinges of the joint-angle difference (median). `ref path` is",
    "the reference's median torso path length up to h (the scale of the motion). `limit overshoot` is the median over",
    "sequences of the worst excursion of any hinge beyond its range, sampled every 0.05 s over 1.2 s at dt (both",
    "simulators' limits are soft). `reference_check` rows compare dt/10 with dt/100: the reference's own error.",
    "The dynamics are chaotic under random contact-rich actions (errors grow 2-13x per 0.3 s even between dt/10 and",
    "dt/100), so only short horizons measure the integrator: read the 0.15 s column; the 0.6 s and 1.2 s columns are",
    "dominated by divergence. The 0.01 s rapier row's reference (0.001 s) is not itself checked (0.0001 s is too slow",
    "here); by the 0.005 s check it is good to a few mm.",
    "",
    "| simulator | physics step dt (s) | reference dt (s) | torso error 0.15 s: median / p90 (m) | 0.3 s | 0.6 s | 1.2 s | joint error 0.15 s (rad) | 0.3 s | ref path 0.15 s (m) | limit overshoot (rad) |",
    "|---|---|---|---|---|---|---|---|---|---|---|",
]
configs = list(dict.fromkeys((a["sim"], a["config"], a["physics_dt"], a["ref_dt"]) for a in acc))
for sim, what, dt, ref in configs:
    sel = {
        float(a["horizon_s"]): a
        for a in acc
        if (a["sim"], a["config"], a["physics_dt"], a["ref_dt"]) == (sim, what, dt, ref)
    }

    def h(t, c, sel=sel):
        return float(sel[t][c])

    label = f"{sim} ({what})"
    L.append(
        f"| {label} | {dt} | {ref} | {h(0.15, 'pos_err_m'):.4f} / {h(0.15, 'pos_err_p90_m'):.4f} | {h(0.3, 'pos_err_m'):.4f} | "
        f"{h(0.6, 'pos_err_m'):.3f} | {h(1.2, 'pos_err_m'):.3f} | {h(0.15, 'joint_err_rad'):.4f} | {h(0.3, 'joint_err_rad'):.4f} | "
        f"{h(0.15, 'ref_path_m'):.3f} | {h(0.15, 'limit_overshoot_rad'):.3f} |"
    )

L += [
    "",
    "Reading: rapier's error shrinks roughly linearly with its step (first order), so matching MuJoCo's 0.01 s RK4",
    "error at 0.15 s would take a rapier step of a few ms (extrapolated from the rows above, not measured), several",
    "times slower than the 0.01 s row. MuJoCo's limit overshoot (about 0.12 rad) is its soft joint limits and does not",
    "shrink with the step; rapier's shrinks with the step. At 0.05 s MuJoCo's RK4 has the smaller torso error but",
    "the larger joint error and overshoot than rapier at 0.05 s.",
]
out = tp_path.replace(".csv", ".md")
open(out, "w").write("\n".join(L) + "\n")
print("\n".join(L))

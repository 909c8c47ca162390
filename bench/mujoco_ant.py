"""MuJoCo's Ant-v5 model (gymnasium's ant.xml) run natively, the MuJoCo half of
bench/env_throughput.sh (the rapier half is envs/benches/throughput.rs).

    python3 bench/mujoco_ant.py throughput [SECONDS [NAME...]]   steps/s through mujoco.rollout (C loop)
    python3 bench/mujoco_ant.py gym [SECONDS]          steps/s through gymnasium.make("Ant-v5")
    python3 bench/mujoco_ant.py accuracy               convergence errors

throughput: `mujoco.rollout.rollout` runs whole episodes in C (no Python between physics
steps): 600 environment steps per episode (the RIS horizon, as on the rapier side), each a
uniformly random action in [-1, 1]^8 held for `frame_skip` physics steps, from gymnasium's
Ant-v5 reset distribution (qpos0 + U(-0.1, 0.1), qvel 0.1 N(0, 1)); actions, start states and
the output buffer are made before timing; one episode per call, one MjData (so one thread).
No termination (the ant may flip; the rapier ant has none either), no observation or reward.
gym: the old measurement, with the Python interpreter and gymnasium's observation and reward
in every step (for reference only). Both print CSV lines
`sim,env,physics_dt,frame_skip,substeps,sim_s_per_step,steps,seconds,steps_per_s,sim_s_per_s`.

accuracy: as `accuracy` in envs/benches/throughput.rs, on this model: CSV lines
`sim,config,physics_dt,substeps,ref_dt,seqs,horizon_s,pos_err_m,pos_err_p90_m,joint_err_rad,ref_path_m,limit_overshoot_rad`.
"""

import os
import sys
import time

import gymnasium
import mujoco
import mujoco.rollout
import numpy as np

XML = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "ant.xml")
SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS  # [time, qpos (15), qvel (14)]
EPISODE = 600
BATCH = 1
# (physics_dt, frame_skip): Ant-v5 itself (0.05 s per step); the rapier ant's configured
# 0.15 s per step at MuJoCo's timestep; and at rapier's physics step and frame skip.
CONFIGS = [(0.01, 5), (0.01, 15), (0.05, 3)]


def load():
    model = mujoco.MjModel.from_xml_path(XML)
    return model, mujoco.MjData(model)


def state_of(model, data):
    s = np.zeros(mujoco.mj_stateSize(model, SPEC))
    mujoco.mj_getState(model, data, s, SPEC)
    return s


def throughput(seconds, only):
    model, data = load()
    rng = np.random.default_rng(0)
    mujoco.mj_resetData(model, data)
    s0 = state_of(model, data)
    nq, nv = model.nq, model.nv
    for dt, fs in CONFIGS:
        if only and not any(o in f"ant_v5_rollout_dt{dt}x{fs}" for o in only):
            continue
        model.opt.timestep = dt
        starts = np.tile(s0, (16 * BATCH, 1))
        starts[:, 1 : 1 + nq] += rng.uniform(-0.1, 0.1, (16 * BATCH, nq))
        starts[:, 1 + nq : 1 + nq + nv] = 0.1 * rng.standard_normal((16 * BATCH, nv))
        actions = rng.uniform(-1, 1, (4 * BATCH, EPISODE, model.nu))
        controls = [
            np.repeat(actions[i : i + BATCH], fs, axis=1) for i in range(0, 4 * BATCH, BATCH)
        ]
        out = np.empty((BATCH, EPISODE * fs, s0.size))
        steps, calls = 0, 0
        start = time.perf_counter()
        while time.perf_counter() - start < seconds:
            i = calls % 16
            mujoco.rollout.rollout(
                model, data, starts[i * BATCH : (i + 1) * BATCH], controls[calls % 4], state=out
            )
            steps += BATCH * EPISODE
            calls += 1
        elapsed = time.perf_counter() - start
        sps = steps / elapsed
        print(
            f"mujoco,ant_v5_rollout_dt{dt}x{fs},{dt},{fs},rk4,{dt * fs:.3f},{steps},{elapsed:.3f},{sps:.1f},{sps * dt * fs:.1f}"
        )
        sys.stdout.flush()


def gym(seconds):
    env = gymnasium.make("Ant-v5")
    env.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, size=(4096, 8)).astype(np.float32)
    steps = 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            _, _, terminated, truncated, _ = env.step(actions[steps % 4096])
            steps += 1
            if terminated or truncated:
                env.reset()
    elapsed = time.perf_counter() - start
    sps = steps / elapsed
    print(
        f"mujoco,ant_v5_gym_python_dt0.01x5,0.01,5,rk4,0.050,{steps},{elapsed:.3f},{sps:.1f},{sps * 0.05:.1f}"
    )


HOLD, SAMPLE, HORIZONS, SEQS = 0.15, 0.05, [0.15, 0.3, 0.6, 1.2], 32
# The rapier ant's reset pose: torso at 0.565 m, hip/ankle angles (RESET_JOINTS), at rest.
RESET_Z, RESET_JOINTS = 0.565, [0.0, 1.0, 0.0, -1.0, 0.0, -1.0, 0.0, 1.0]


def accuracy():
    model, data = load()
    mujoco.mj_resetData(model, data)
    data.qpos[2] = RESET_Z
    data.qpos[7:] = RESET_JOINTS
    s0 = state_of(model, data)
    holds = round(HORIZONS[-1] / HOLD)
    actions = np.random.default_rng(1).uniform(-1, 1, (SEQS, holds, model.nu))
    lo, hi = model.jnt_range[1:, 0], model.jnt_range[1:, 1]
    cache = {}

    def traj(dt):
        # Torso position and hinge angles every SAMPLE s, each action held HOLD s.
        if dt not in cache:
            model.opt.timestep = dt
            n = round(HOLD / dt)
            state, _ = mujoco.rollout.rollout(
                model, data, np.tile(s0, (SEQS, 1)), np.repeat(actions, n, axis=1)
            )
            every = round(SAMPLE / dt)
            cache[dt] = (state[:, every - 1 :: every, 1:4], state[:, every - 1 :: every, 8:16])
        return cache[dt]

    # Ant-v5's timestep, rapier's configured physics step, and the two references' checks.
    for dt, ref, what in [
        (0.01, 0.001, "ant_v5"),
        (0.05, 0.005, "rapier_dt"),
        (0.001, 0.0001, "reference_check"),
        (0.005, 0.0005, "reference_check"),
    ]:
        p, q = traj(dt)
        rp, rq = traj(ref)
        # Worst joint-limit excursion of each sequence (sampled every SAMPLE s, as in rapier).
        over = np.median(np.maximum(np.maximum(lo - q, q - hi), 0).max(axis=(1, 2)))
        path = np.cumsum(
            np.linalg.norm(
                np.diff(np.concatenate([np.tile(s0[1:4], (SEQS, 1, 1)), rp], 1), axis=1), axis=2
            ),
            axis=1,
        )
        for h in HORIZONS:
            i = round(h / SAMPLE) - 1
            e = np.linalg.norm(p[:, i] - rp[:, i], axis=1)
            j = np.sqrt(((q[:, i] - rq[:, i]) ** 2).mean(axis=1))
            print(
                f"mujoco,{what},{dt},rk4,{ref},{SEQS},{h},{np.median(e):.5f},{np.quantile(e, 0.9):.5f},"
                f"{np.median(j):.5f},{np.median(path[:, i]):.4f},{over:.4f}"
            )


if __name__ == "__main__":
    mode = sys.argv[1] if len(sys.argv) > 1 else "throughput"
    secs = float(sys.argv[2]) if len(sys.argv) > 2 else 3.0
    {
        "throughput": lambda: throughput(secs, sys.argv[3:]),
        "gym": lambda: gym(secs),
        "accuracy": accuracy,
    }[mode]()

#!/usr/bin/env python3
"""stable-baselines3 SAC + HER on gymnasium-robotics' PointMaze_UMaze-v3 (the peer the
cluster's default run is compared with, issue 19): batch 256, [256, 256] networks, one
gradient step per environment step, one thread. Prints env+train steps per second over the
training phase (after `--learning-starts` random steps) as one JSON line.
usage: bench/sb3_her_speed.py [--steps N] [--learning-starts N] [--seed S]"""

import argparse
import json
import time

import gymnasium as gym
import gymnasium_robotics
import stable_baselines3
import torch
from sb3_pointmaze import sac_her  # bench/sb3_pointmaze.py
from stable_baselines3.common.callbacks import BaseCallback

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=int, default=3000)
ap.add_argument("--learning-starts", type=int, default=1000)
ap.add_argument("--seed", type=int, default=1)
args = ap.parse_args()
torch.set_num_threads(1)
gym.register_envs(gymnasium_robotics)


class Clock(BaseCallback):
    """Notes the wall-clock time when training starts (the first step past learning_starts)."""

    def __init__(self, start):
        super().__init__()
        self.start, self.t0 = start, None

    def _on_step(self):
        if self.t0 is None and self.num_timesteps >= self.start:
            self.t0 = time.perf_counter()
        return True


env = gym.make("PointMaze_UMaze-v3")
model = sac_her(env, args.seed, args.learning_starts)
clock = Clock(args.learning_starts)
model.learn(total_timesteps=args.steps, callback=clock)
elapsed = time.perf_counter() - clock.t0
trained = args.steps - args.learning_starts
print(
    json.dumps(
        {
            "peer": "sb3",
            "steps": trained,
            "seconds": elapsed,
            "steps_per_s": trained / elapsed,
            "torch": torch.__version__,
            "sb3": stable_baselines3.__version__,
        }
    )
)

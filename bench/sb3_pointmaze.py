#!/usr/bin/env python3
"""stable-baselines3 SAC + HER learning PointMaze_UMaze-v3, the peer of the cluster's
gymnasium run (bench/peer_pointmaze.sh, issue 20): batch 256, [256, 256] networks, one
gradient step per environment step, HER (future, 4 goals), torch on one thread.

Every `--eval-every` environment steps it runs `--eval-episodes` deterministic episodes on
a separate copy of the environment, the environment's own tasks (`reset` draws the start and
the goal) and its own success test (`info["success"]`, within 0.45 of the goal). Both copies
end an episode at success (`continuing_task=False`), as the cluster's actors do. One CSV row
per evaluation: unix time, env steps, success rate.
usage: bench/sb3_pointmaze.py --out CSV [--steps N] [--seed S] [--eval-every N]"""

import argparse
import csv
import time

import gymnasium as gym
import gymnasium_robotics
import numpy as np
import torch
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback

ENV_ID = "PointMaze_UMaze-v3"
HORIZON = 300  # gymnasium-robotics' own limit for the U-maze


def make_env():
    return gym.make(ENV_ID, continuing_task=False, max_episode_steps=HORIZON)


def sac_her(env, seed, learning_starts):
    """The settings both peer benchmarks share: SAC + HER (future, 4 goals), batch 256,
    [256, 256], one gradient step per environment step, on the CPU."""
    return SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        batch_size=256,
        policy_kwargs={"net_arch": [256, 256]},
        train_freq=1,
        gradient_steps=1,
        learning_starts=learning_starts,
        seed=seed,
        device="cpu",
        verbose=0,
    )


def success_rate(model, env, episodes, seed):
    """Deterministic episodes on the environment's own tasks; success is its own test."""
    successes = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        while True:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                successes += bool(info["success"])
                break
    return successes / episodes


class Evaluate(BaseCallback):
    def __init__(self, every, episodes, writer, out):
        super().__init__()
        self.every, self.episodes = every, episodes
        self.writer, self.out = writer, out
        self.env = make_env()
        self.rounds = 0

    def _on_step(self):
        if self.num_timesteps % self.every == 0:
            # Each round its own tasks, the same across seeds' runs.
            rate = success_rate(self.model, self.env, self.episodes, 10_000 * self.rounds)
            self.rounds += 1
            self.writer.writerow([f"{time.time():.3f}", self.num_timesteps, f"{rate:.4f}"])
            self.out.flush()
            print(f"env_steps={self.num_timesteps} success={rate:.2f}", flush=True)
        return True


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--eval-every", type=int, default=5000)
    ap.add_argument("--eval-episodes", type=int, default=20)
    ap.add_argument("--learning-starts", type=int, default=1000)
    args = ap.parse_args()
    if args.steps <= 0 or args.eval_every <= 0 or args.eval_episodes <= 0:
        ap.error("--steps, --eval-every and --eval-episodes must be positive")
    torch.set_num_threads(1)
    gym.register_envs(gymnasium_robotics)
    np.random.seed(args.seed)
    model = sac_her(make_env(), args.seed, args.learning_starts)
    with open(args.out, "w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(["unix_s", "env_steps", "success"])
        callback = Evaluate(args.eval_every, args.eval_episodes, writer, out)
        model.learn(total_timesteps=args.steps, callback=callback)


if __name__ == "__main__":
    main()

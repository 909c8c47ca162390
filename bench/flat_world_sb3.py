#!/usr/bin/env python3
"""stable-baselines3 SAC on the project's own Flat World single-object task with the oracle
reward (`gcrl.make("flat_world", flat_world="first_object", reward="distance")`): an
independent learner on the same environment, to tell a defect in this project's SAC
pipeline from a task SAC does not learn in the budget. The policy sees the state and the
desired goal concatenated (as the project's SAC does); networks, batch, target speed,
learning rates and initial temperature are those of `deploy/configs/flat-world-single-sac.toml`
with the `[sac]` defaults ([128, 128], 256, 0.005, 1e-3, 0.1; target entropy -3 in both),
one gradient step per environment step after 1000 random steps, one thread.
Every `--eval-every` steps, 20 deterministic episodes: the score (object 0 within 1 of the
target at the end) and object 0's final distance, written as CSV
(env_steps,hard_score,hard_final_distance) to `--out`.
usage: bench/flat_world_sb3.py --out CSV [--steps N] [--seed S] [--eval-every N]"""

import argparse
import csv
import time

import gcrl
import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

TARGET = np.array([2.0, 2.0], np.float32)


class StateAndGoal(gym.ObservationWrapper):
    """The observation and the desired goal as one vector."""

    def __init__(self, env):
        super().__init__(env)
        o = env.observation_space
        low = np.concatenate([o["observation"].low, o["desired_goal"].low])
        high = np.concatenate([o["observation"].high, o["desired_goal"].high])
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float32)

    def observation(self, obs):
        return np.concatenate([obs["observation"], obs["desired_goal"]])


def make():
    return StateAndGoal(gcrl.make("flat_world", flat_world="first_object", reward="distance"))


class Evaluate(BaseCallback):
    def __init__(self, every, episodes, out, seed):
        super().__init__()
        self.every, self.episodes, self.seed = every, episodes, seed
        self.env = make()
        self.file = open(out, "w", newline="")  # noqa: SIM115 (closed in _on_training_end)
        self.csv = csv.writer(self.file)
        self.csv.writerow(["env_steps", "hard_score", "hard_final_distance"])
        self.started = time.perf_counter()

    def _on_step(self):
        if self.num_timesteps % self.every:
            return True
        scores, distances = [], []
        for k in range(self.episodes):
            obs, _ = self.env.reset(seed=10_000 * self.seed + self.num_timesteps + k)
            done = False
            while not done:
                action, _ = self.model.predict(obs, deterministic=True)
                obs, _, terminated, truncated, _ = self.env.step(action)
                done = terminated or truncated
            d = float(np.linalg.norm(obs[:2] - TARGET))
            scores.append(d < 1.0)
            distances.append(d)
        self.csv.writerow([self.num_timesteps, np.mean(scores), np.mean(distances)])
        self.file.flush()
        rate = self.num_timesteps / (time.perf_counter() - self.started)
        print(
            f"{self.num_timesteps} steps: score {np.mean(scores):.2f}, "
            f"final distance {np.mean(distances):.2f} ({rate:.0f} steps/s)",
            flush=True,
        )
        return True

    def _on_training_end(self):
        self.file.close()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--eval-every", type=int, default=2500)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = SAC(
        "MlpPolicy",
        make(),
        learning_rate=1e-3,
        ent_coef="auto_0.1",
        buffer_size=1_000_000,
        learning_starts=1000,
        batch_size=256,
        tau=0.005,
        gamma=0.99,
        train_freq=1,
        gradient_steps=1,
        policy_kwargs={"net_arch": [128, 128]},
        seed=args.seed,
        device="cpu",
    )
    model.learn(args.steps, callback=Evaluate(args.eval_every, 20, args.out, args.seed))


if __name__ == "__main__":
    main()

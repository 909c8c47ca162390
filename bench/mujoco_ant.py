"""Environment steps per second of MuJoCo's Ant-v5 (gymnasium, frame skip 5) with uniformly
random actions drawn before timing, resetting when an episode ends. Prints one CSV line:
`env,steps,seconds,steps_per_s`.   python3 bench/mujoco_ant.py [SECONDS]"""
import sys
import time

import gymnasium as gym
import numpy as np

seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 3.0
env = gym.make("Ant-v5")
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
print(f"mujoco_ant_v5,{steps},{elapsed:.3f},{steps / elapsed:.1f}")

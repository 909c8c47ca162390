#!/usr/bin/env python3
"""Probes a finished Flat World single-object run (SAC with the oracle reward) from its
checkpoints in RUN_DIR. Numpy only (the safetensors layout is read directly).

Exploration, from `replay.safetensors` (stored transitions in insertion order): per tenth of
the run, the share of steps in which object 0 moved (it only moves while held), in which any
object moved, with the grab entry positive, and the mean distance from the agent to object 0;
then where the agent spent the last 50k steps (a 4 x 4 grid over the 8 x 8 square, % of
steps, top row = largest y).

The critic, from `learner.safetensors` (min of the twin critics, inputs [s, a, g], ReLU): on
every stored transition that moved object 0, Q(s, a) against Q(s, a') with the move reversed
(same grab). The reward is minus object 0's distance to the target, so a critic that has
learned what carrying does ranks the move that brought the object closer above its reverse,
by about the slope of Q in that distance times the difference the two moves make.
usage: bench/flat_world_probe.py RUN_DIR"""

import json
import struct
import sys
from pathlib import Path

import numpy as np


def load(path):
    """The named float32 tensors of a safetensors file."""
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    out = {}
    for name, meta in header.items():
        if name == "__metadata__" or meta["dtype"] != "F32":
            continue
        start, end = meta["data_offsets"]
        out[name] = np.frombuffer(data[start:end], np.float32).reshape(meta["shape"])
    return out


def mlp(params, prefix, x):
    """The network `prefix` of a learner checkpoint (PyTorch layout, ReLU between layers)."""
    layers = 0
    while f"{prefix}.{layers}.weight" in params:
        layers += 1
    for k in range(layers):
        x = x @ params[f"{prefix}.{k}.weight"].T + params[f"{prefix}.{k}.bias"]
        if k + 1 < layers:
            x = np.maximum(x, 0.0)
    return x


def q_min(params, obs, act, goal):
    x = np.concatenate([obs, act, goal], axis=1)
    return np.minimum(mlp(params, "critic1", x), mlp(params, "critic2", x)).ravel()


def critic_probe(params, t):
    """Whether the critic tells a carried move toward the target from its reverse."""
    obs, nxt, act, goal = t["obs"], t["next_obs"], t["action"], t["desired"]
    target = goal[:, :2]
    m = moved(obs, nxt, 0)
    o, a, g, s2, tg = obs[m], act[m], goal[m], nxt[m], target[m]
    q = q_min(params, o, a, g)
    reverse = a.copy()
    reverse[:, :2] *= -1.0
    q_reverse = q_min(params, o, reverse, g)
    d = np.linalg.norm(o[:, :2] - tg, axis=1)
    d_next = np.linalg.norm(s2[:, :2] - tg, axis=1)
    # Where the reversed move takes the object (wall clipping ignored).
    d_reverse = np.linalg.norm(2.0 * o[:, :2] - s2[:, :2] - tg, axis=1)
    slope = np.polyfit(d, q, 1)[0]
    scale = float(params["reward_scale"][0]) if "reward_scale" in params else 1.0
    gap = d_reverse - d_next
    big = np.abs(gap) > 1.0
    print(
        f"critic on the {m.sum()} stored steps that moved object 0 (values in reward units "
        f"/ {scale:.2f}):"
    )
    print(f"  slope of Q(s, a) in object 0's distance: {slope:.1f} per unit")
    print(
        f"  Q(s, a) - Q(s, reversed move): mean {np.mean(q - q_reverse):.2f}; a critic that "
        f"knew carrying: about {-slope * np.mean(gap):.2f}"
    )
    print(
        f"  where the two moves differ by more than 1 in distance ({big.sum()} steps): "
        f"mean |dQ| {np.abs(q - q_reverse)[big].mean():.2f} (expected about "
        f"{np.abs(slope * gap[big]).mean():.2f}), correlation with the distance gap "
        f"{np.corrcoef((q - q_reverse)[big], gap[big])[0, 1]:.2f}"
    )


def moved(obs, nxt, k):
    return np.linalg.norm(nxt[:, 2 * k : 2 * k + 2] - obs[:, 2 * k : 2 * k + 2], axis=1) > 1e-6


def main():
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    run = Path(sys.argv[1])
    for name in ("replay.safetensors", "learner.safetensors"):
        if not (run / name).exists():
            sys.exit(f"{run / name} does not exist: the run has written no checkpoint")
    path = run / "replay.safetensors"
    t = load(path)
    obs, nxt, act = t["obs"], t["next_obs"], t["action"]
    objects = (obs.shape[1] - 2) // 2
    if obs.shape[1] not in (4, 6, 8, 10):
        sys.exit(f"{path}: states have {obs.shape[1]} values, not a Flat World's 2 x objects + 2")
    agent = slice(2 * objects, 2 * objects + 2)
    n = len(obs)
    print(f"{n} stored steps, {objects} objects")
    print("steps           | object 0 moves | any object moves | grab > 0 | agent to object 0")
    tenth = max(n // 10, 1)
    for lo in range(0, n - tenth + 1, tenth):
        s = slice(lo, lo + tenth)
        any_moved = np.any([moved(obs[s], nxt[s], k) for k in range(objects)], axis=0)
        reach = np.linalg.norm(obs[s, agent] - obs[s, :2], axis=1).mean()
        print(
            f"{lo:>7}-{lo + tenth:<7} | {moved(obs[s], nxt[s], 0).mean():>13.2%} "
            f"| {any_moved.mean():>15.2%} | {(act[s, 2] > 0).mean():>7.1%} | {reach:>16.2f}"
        )
    late = obs[max(n - 50_000, 0) :, agent]
    grid, _, _ = np.histogram2d(late[:, 0], late[:, 1], bins=4, range=[[-4, 4], [-4, 4]])
    print("where the agent was in the last 50k steps (% of steps; rows from y = 4 down):")
    for row in (grid.T[::-1] / grid.sum() * 100).round(1):
        print("  " + " ".join(f"{v:5.1f}" for v in row))
    critic_probe(load(run / "learner.safetensors"), t)


if __name__ == "__main__":
    main()

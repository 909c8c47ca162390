"""The project's Rust environments as gymnasium environments (`gcrl.make`): GoalEnv dict
observations (`observation`, `achieved_goal`, `desired_goal`), actions in [-1, 1]^A, and a
vectorised `compute_reward(achieved_goal, desired_goal, info)` that is the replay server's
own (the RIS convention: -1 per step, or minus the distance with `reward="distance"`).
An episode terminates at success where the environment ends there (the mazes, push-and-reach)
and is truncated at its horizon."""

import json
import re

import gymnasium as gym
import numpy as np

from . import _native
from ._arrays import integer, real_array

KINDS = ("point_maze", "ant_maze", "push_and_reach", "box_2d", "flat_world")


def _toml_value(key, v):
    """`v` as a TOML value; NumPy scalars count as the Python number they hold."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        try:
            v.encode("utf-8")
        except UnicodeEncodeError:  # a lone surrogate: no TOML text can hold it
            raise ValueError(f"option {key}={v!r}: not valid Unicode text") from None
        return json.dumps(v, ensure_ascii=False)  # a TOML basic string: the same escapes
    raise ValueError(f"option {key}={v!r}: expected a number, a bool or a string")


class RustGoalEnv(gym.Env):
    """One of the project's environments; `options` are the run config's `[env]` keys."""

    metadata = {"render_modes": []}

    def __init__(self, kind, hard_test=False, **options):
        if kind not in KINDS:
            raise ValueError(f"unknown environment kind {kind!r}, expected one of {KINDS}")
        if not isinstance(hard_test, (bool, np.bool_)):
            raise TypeError(f"hard_test must be True or False, got {hard_test!r}")
        for key in options:
            if not re.fullmatch(r"[A-Za-z0-9_]+", key):
                raise ValueError(f"option {key!r} is not an [env] key")
        table = "\n".join(
            f"{k} = {_toml_value(k, v)}" for k, v in {"kind": kind, **options}.items()
        )
        self._env = _native.Env(table)
        self.kind, self.hard_test = kind, bool(hard_test)
        obs, goal, act, self.max_episode_steps = self._env.spec()
        bounds = np.array(self._env.goal_bounds(), dtype=np.float32)
        goal_space = gym.spaces.Box(bounds[:, 0] - 1.0, bounds[:, 1] + 1.0, dtype=np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "observation": gym.spaces.Box(-np.inf, np.inf, (obs,), np.float32),
                "achieved_goal": goal_space,
                "desired_goal": goal_space,
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (act,), np.float32)
        self._goal_dim = goal
        self._steps = None  # until the first reset

    def _obs(self):
        return {
            "observation": np.asarray(self._env.observation(), np.float32),
            "achieved_goal": np.asarray(self._env.achieved_goal(), np.float32),
            "desired_goal": np.asarray(self._env.desired_goal(), np.float32),
        }

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            seed = integer("seed", seed, 0, 2**64)
        super().reset(seed=seed)
        if seed is not None:
            self._env.seed(seed)
        start, goal = self._env.sample_task(self.hard_test)
        self._env.reset(start, goal)
        self._steps = 0
        return self._obs(), {"is_success": self._env.is_success()}

    def step(self, action):
        if self._steps is None:
            raise RuntimeError("step() before the first reset(): call reset() to start an episode")
        action = real_array("the action", action)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"the action has shape {action.shape}, expected {self.action_space.shape}"
            )
        self._env.step(action.tolist())
        self._steps += 1
        obs = self._obs()
        success = self._env.is_success()
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], {}))
        terminated = bool(success and self._env.ends_at_success())
        truncated = self._steps >= self.max_episode_steps
        return obs, reward, terminated, truncated, {"is_success": success}

    def compute_reward(self, achieved_goal, desired_goal, info):
        achieved = real_array("the achieved goal", achieved_goal)
        desired = real_array("the desired goal", desired_goal)
        g = self._goal_dim
        for what, arr in (("achieved", achieved), ("desired", desired)):
            if arr.ndim == 0 or arr.shape[-1] != g:
                raise ValueError(
                    f"the {what} goals have shape {arr.shape}: their last axis must hold the "
                    f"goal's {g} values"
                )
        try:
            shape = np.broadcast_shapes(achieved.shape, desired.shape)[:-1]
        except ValueError:
            raise ValueError(
                f"the achieved goals' shape {achieved.shape} and the desired goals' "
                f"{desired.shape} do not broadcast together"
            ) from None
        a = np.broadcast_to(achieved, shape + achieved.shape[-1:]).reshape(-1)
        d = np.broadcast_to(desired, shape + desired.shape[-1:]).reshape(-1)
        reward, _ = self._env.compute_reward(a.tolist(), d.tolist())
        reward = np.asarray(reward, np.float32).reshape(shape)
        return reward if shape else reward[()]


def make(kind, **options):
    """`gcrl.make("point_maze", maze="U")`, `gcrl.make("ant_maze", maze="U", frame_skip=3)`,
    `gcrl.make("box_2d", reward="distance")`; `hard_test=True` draws the hard test's tasks."""
    return RustGoalEnv(kind, **options)

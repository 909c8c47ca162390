"""An actor of a run whose environment is a gymnasium one (`[env] kind = "gymnasium"`):

    python -m gcrl.actor --config CONFIG --run RUN [--run-dir DIR] --id N [--eval]

takes the Rust `actor` binary's arguments. The environment steps here, in Python; the rest
is the Rust actor's own loop, run through the extension: the policy and its weights, whole
episodes over the run's shared-memory channels with their validation, resend and
acknowledgements, the evaluation rounds. The launcher starts these processes (with
`[env.gymnasium] python`) and supervises them like the Rust actors.

The environment must be a goal environment: dict observations with `observation`,
`achieved_goal` and `desired_goal`, and a box action space; their sizes must be the config's
`obs_dim`, `goal_dim` and `act_dim` (a mismatch is an error naming both). Actions in [-1, 1]
are scaled to the box's bounds. With `[env.gymnasium] goal = "state"` the agent's goals are
states: its state is `[achieved_goal; observation]`, its desired goal `[desired_goal; the
rest of the state at reset]` (see `config::GymnasiumGoal`).
"""

import argparse
import importlib
import sys

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib


class ConfigError(Exception):
    """A gymnasium environment that does not fit the run's config."""


class GymnasiumAdapter:
    """The gymnasium environment as the Rust actor calls it: `reset(seed)` and
    `step(action)` return flat lists (observation, achieved goal, desired goal[, done])."""

    def __init__(self, env, obs_dim, goal_dim, act_dim, goal="achieved"):
        import gymnasium

        if goal not in ("achieved", "state"):
            raise ConfigError(f'[env.gymnasium] goal must be "achieved" or "state", got {goal!r}')

        spaces = getattr(env.observation_space, "spaces", None)
        if not isinstance(env.observation_space, gymnasium.spaces.Dict) or not all(
            k in spaces for k in ("observation", "achieved_goal", "desired_goal")
        ):
            raise ConfigError(
                "not a goal environment: its observation space must be a Dict with "
                f"observation, achieved_goal and desired_goal, got {env.observation_space}"
            )
        for what, space in [
            ("observation", spaces["observation"]),
            ("achieved_goal", spaces["achieved_goal"]),
            ("desired_goal", spaces["desired_goal"]),
            ("action", env.action_space),
        ]:
            # The actor exchanges real vectors: a Discrete, an integer Box or a nested space
            # would be flattened into something else than the environment means.
            name = "action space" if what == "action" else f"observation space's {what}"
            if not isinstance(space, gymnasium.spaces.Box) or space.dtype.kind != "f":
                raise ConfigError(f"its {name} must be a Box of floats, got {space}")
        for what, space, expected in [
            ("observation", spaces["observation"], obs_dim),
            ("achieved_goal", spaces["achieved_goal"], goal_dim),
            ("desired_goal", spaces["desired_goal"], goal_dim),
            ("action", env.action_space, act_dim),
        ]:
            got = int(np.prod(space.shape))
            if got != expected:
                key = {"observation": "obs_dim", "action": "act_dim"}.get(what, "goal_dim")
                raise ConfigError(
                    f"its {what} has {got} values, but the config's [env.gymnasium] "
                    f"{key} is {expected}"
                )
        self.env = env
        low, high = (
            env.action_space.low.astype(np.float64),
            env.action_space.high.astype(np.float64),
        )
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ConfigError("its action space must be bounded")
        self.low, self.scale = low, (high - low) / 2.0
        self.goal_states = goal == "state"
        self.goal_rest = None
        self.exit_code = None  # a SystemExit the environment raised: the actor's exit code

    def _flat(self, obs):
        observation, achieved, desired = (
            np.asarray(obs[k], dtype=np.float64).ravel()
            for k in ("observation", "achieved_goal", "desired_goal")
        )
        if self.goal_states:
            state = np.concatenate([achieved, observation])
            if self.goal_rest is None:  # at reset: the goal state's posture is the start's
                self.goal_rest = observation
            desired = np.concatenate([desired, self.goal_rest])
            observation = achieved = state
        return observation.tolist(), achieved.tolist(), desired.tolist()

    def _call(self, call):
        """`call()`, keeping the code of a SystemExit it raises for `main` (the Rust loop
        sees only a failed call)."""
        try:
            return call()
        except SystemExit as e:
            self.exit_code = e.code if isinstance(e.code, int) else 1
            raise

    def reset(self, seed):
        obs, _ = self._call(lambda: self.env.reset(seed=int(seed)))
        self.goal_rest = None
        return self._flat(obs)

    def step(self, action):
        a = self.low + (np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) + 1.0) * self.scale
        shaped = a.reshape(self.env.action_space.shape)
        obs, _, terminated, truncated, _ = self._call(lambda: self.env.step(shaped))
        return (*self._flat(obs), bool(terminated or truncated))


def make_env(config):
    """The gymnasium environment of a run config (a parsed TOML table), checked against it."""
    env = config.get("env", {})
    if env.get("kind") != "gymnasium":
        raise ConfigError(f'[env] kind must be "gymnasium", got {env.get("kind")!r}')
    g = env.get("gymnasium")
    if g is None:
        raise ConfigError("the config has no [env.gymnasium] table")
    import gymnasium

    for module in g.get("modules", ["gymnasium_robotics"]):  # importing registers their ids
        try:
            importlib.import_module(module)
        except ImportError as e:
            raise ConfigError(f"[env.gymnasium] modules: cannot import {module!r}: {e}") from e
    try:
        made = gymnasium.make(
            g["id"], max_episode_steps=env["max_episode_steps"], **g.get("kwargs", {})
        )
    except gymnasium.error.Error as e:
        raise ConfigError(f"[env.gymnasium] id {g['id']!r}: {e}") from e
    except (TypeError, ValueError) as e:  # e.g. a keyword the environment does not take
        raise ConfigError(
            f"[env.gymnasium] id {g['id']!r} with kwargs {g.get('kwargs', {})}: {e}"
        ) from e
    return GymnasiumAdapter(
        made, g["obs_dim"], g["goal_dim"], g["act_dim"], g.get("goal", "achieved")
    )


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if "-h" in argv or "--help" in argv:
        print(__doc__)
        return 0
    parser = argparse.ArgumentParser(prog="python -m gcrl.actor", add_help=False)
    parser.add_argument("--config", required=True)
    known, _ = parser.parse_known_args(argv)
    from . import _native

    try:
        # The Rust roles' own validation first: types and ranges, each error naming its key.
        _native.check_config(known.config)
        with open(known.config, "rb") as f:
            config = tomllib.load(f)
        adapter = make_env(config)
    except KeyError as e:
        print(f"gcrl.actor: {known.config}: [env] or [env.gymnasium] lacks {e}", file=sys.stderr)
        return 2
    except (OSError, ValueError, tomllib.TOMLDecodeError, ConfigError) as e:
        print(f"gcrl.actor: {known.config}: {e}", file=sys.stderr)
        return 2
    try:
        _native.run_actor(argv, adapter)
    except (ValueError, RuntimeError) as e:
        print(f"gcrl.actor: {e}", file=sys.stderr)
        return 1 if adapter.exit_code is None else adapter.exit_code
    except KeyboardInterrupt:  # Ctrl-C during a Python call: the actor has stopped
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())

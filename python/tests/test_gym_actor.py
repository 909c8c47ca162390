"""Gymnasium environments as actors: `python -m gcrl.actor` steps gymnasium-robotics'
PointMaze_UMaze-v3 (MuJoCo) in Python and sends its episodes through the Rust actor's
channels to a real replay server, which stores them, and a learner, which trains on them; a
SIGKILLed Python actor started again loses nothing it reported as durable; a config that
does not fit the environment (dimensions, id) is refused with a clear error."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("gymnasium_robotics")

ROOT = Path(__file__).resolve().parents[2]
BIN = ROOT / os.environ.get("CARGO_TARGET_DIR", "target") / "release"

CONFIG = """
[run]
name = "{name}"
env_steps = 1000000
[env]
kind = "gymnasium"
max_episode_steps = 100
[env.gymnasium]
id = "{id}"
obs_dim = {obs_dim}
goal_dim = 2
act_dim = 2
success_threshold = 0.45
python = "{python}"
goal = "{goal}"
[algorithm]
name = "{algorithm}"
hidden = [32, 32]
[learner]
batch_size = 64
publish_every = 5
log_every_s = 0.5
[replay]
samples_per_insert = 64.0
min_size_to_sample = 300
error_buffer = 12800.0
checkpoint_every_s = 1.0
[actor]
random_steps = 300
[eval]
interval_env_steps = 1000
hard_episodes = {eval_episodes}
train_goal_episodes = {eval_episodes}
"""


def write_config(
    tmp_path,
    name,
    obs_dim=4,
    env_id="PointMaze_UMaze-v3",
    algorithm="sac",
    goal="achieved",
    eval_episodes=3,
):
    path = tmp_path / f"{name}.toml"
    path.write_text(
        CONFIG.format(
            name=name,
            id=env_id,
            obs_dim=obs_dim,
            python=sys.executable,
            algorithm=algorithm,
            goal=goal,
            eval_episodes=eval_episodes,
        )
    )
    return path


def role_args(config, name, tmp_path):
    return ["--config", str(config), "--run", name, "--run-dir", str(tmp_path)]


def rows(path):
    if not path.exists():
        return []
    with open(path) as f:
        return list(csv.DictReader(f))


def wait_until(what, condition, timeout=90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.2)
    pytest.fail(f"waited {timeout:.0f} s for {what}")


class Roles:
    """Role processes of one run, stopped (SIGTERM, then SIGKILL) at the end."""

    def __init__(self, tmp_path):
        self.tmp_path, self.procs, self.logs = tmp_path, [], []

    def start(self, argv, log):
        out = open(self.tmp_path / log, "ab")  # noqa: SIM115 (closed in close())
        self.logs.append(out)
        p = subprocess.Popen(argv, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
        self.procs.append(p)
        return p

    def stop(self, p, timeout=20):
        p.send_signal(signal.SIGTERM)
        return p.wait(timeout=timeout)

    def close(self):
        for p in self.procs:
            if p.poll() is None:
                p.kill()
                p.wait()
        for out in self.logs:
            out.close()


@pytest.fixture
def roles(tmp_path):
    if not (BIN / "replay-server").exists():
        pytest.fail(f"{BIN}/replay-server is missing: build the binaries (cargo build --release)")
    r = Roles(tmp_path)
    yield r
    r.close()


def test_a_python_actor_feeds_the_replay_server_and_the_learner_and_a_kill_loses_nothing(
    roles, tmp_path
):
    name = f"gym-{os.getpid()}"
    config = write_config(tmp_path, name)
    args = role_args(config, name, tmp_path)
    run = tmp_path / name
    replay = roles.start([str(BIN / "replay-server"), *args], "replay.log")
    learner = roles.start([str(BIN / "learner"), *args], "learner.log")
    report = tmp_path / "report.csv"
    actor = [sys.executable, "-m", "gcrl.actor", *args, "--id", "1", "--report", str(report)]
    first = roles.start(actor, "actor.log")
    wait_until("acknowledged episodes", lambda: len(rows(report)) >= 10)
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=10)
    killed_at = len(rows(report))
    second = roles.start(actor, "actor.log")
    wait_until("the restarted actor's episodes", lambda: len(rows(report)) >= killed_at + 10)
    wait_until(
        "learner updates", lambda: any(int(r["updates"]) >= 200 for r in rows(run / "learner.csv"))
    )
    assert roles.stop(second) == 0, (tmp_path / "actor.log").read_text()
    time.sleep(2.0)
    reported = rows(report)
    assert len({r["incarnation"] for r in reported}) == 2
    assert roles.stop(learner) == 0
    assert roles.stop(replay) == 0, (tmp_path / "replay.log").read_text()
    # Everything reported as durable is stored, exactly once per (incarnation, sequence);
    # beyond it only the killed incarnation's unacknowledged window may be stored.
    assert len({(r["incarnation"], r["sequence"]) for r in reported}) == len(reported)
    last = rows(run / "replay.csv")[-1]
    stored_episodes, stored = int(last["inserted_episodes"]), int(last["inserted_transitions"])
    reported_transitions = sum(int(r["transitions"]) for r in reported)
    assert stored >= reported_transitions, (stored, reported_transitions)
    assert stored_episodes <= len(reported) + 16, (stored_episodes, len(reported))
    # Episodes are the environment's: at most its 100 steps, shorter where it reached the goal.
    assert all(1 <= int(r["transitions"]) <= 100 for r in reported)


def test_ris_trains_on_goal_states_of_a_python_actor(roles, tmp_path):
    """With goal = "state" RIS (subgoals are states) trains on a gymnasium environment."""
    name = f"gym-ris-{os.getpid()}"
    config = write_config(tmp_path, name, algorithm="ris", goal="state")
    args = role_args(config, name, tmp_path)
    run = tmp_path / name
    replay = roles.start([str(BIN / "replay-server"), *args], "replay.log")
    learner = roles.start([str(BIN / "learner"), *args], "learner.log")
    actor = roles.start([sys.executable, "-m", "gcrl.actor", *args, "--id", "1"], "actor.log")
    wait_until(
        "RIS updates",
        lambda: any(int(r["updates"]) >= 100 for r in rows(run / "learner.csv")),
        timeout=120,
    )
    last = rows(run / "learner.csv")[-1]
    assert float(last["high_loss"]) == float(last["high_loss"]), last  # not NaN
    for p in (actor, learner, replay):
        assert roles.stop(p) == 0, (tmp_path / "learner.log").read_text()


def test_goal_states_are_the_position_then_the_observation():
    """goal = "state": the state is [achieved_goal; observation], the desired goal the
    goal's position with the state's rest at reset, and the environment's own success is
    the distance of the leading goal_dim values."""
    import gymnasium
    import gymnasium_robotics
    import numpy as np
    from gcrl.actor import ConfigError, GymnasiumAdapter

    gymnasium.register_envs(gymnasium_robotics)
    env = gymnasium.make("PointMaze_UMaze-v3", continuing_task=False, max_episode_steps=300)
    adapter = GymnasiumAdapter(env, 4, 2, 2, goal="state")
    obs, achieved, desired = adapter.reset(seed=3)
    assert len(obs) == len(desired) == 6 and obs == achieved
    assert obs[:2] == obs[2:4]  # PointMaze's observation starts with the position
    assert np.allclose(desired[:2], env.unwrapped.goal)
    assert desired[2:] == obs[2:]
    goal = desired
    for _ in range(50):
        obs, achieved, desired, done = adapter.step([0.5, -0.3])
        assert obs == achieved and obs[:2] == obs[2:4]
        assert desired == goal  # the goal state keeps the start's rest
        if done:
            break
    assert not np.allclose(obs[2:], goal[2:])  # the state moved; its goal did not
    with pytest.raises(ConfigError, match="goal must be"):
        GymnasiumAdapter(env, 4, 2, 2, goal="states")


@pytest.mark.parametrize(
    "where, bad",
    [
        ("observation", "discrete"),
        ("achieved_goal", "integer box"),
        ("desired_goal", "nested dict"),
        ("action", "integer box"),
    ],
)
def test_spaces_that_are_not_float_boxes_are_refused_by_name(where, bad):
    import gymnasium
    import numpy as np
    from gcrl.actor import ConfigError, GymnasiumAdapter

    spaces = gymnasium.spaces
    box = spaces.Box(-1.0, 1.0, (2,), np.float32)
    made = {
        "discrete": spaces.Discrete(2),
        "integer box": spaces.Box(-1, 1, (2,), np.int64),
        "nested dict": spaces.Dict({"xy": box}),
    }[bad]
    obs = {"observation": box, "achieved_goal": box, "desired_goal": box}
    action = made if where == "action" else box
    if where != "action":
        obs[where] = made

    class Env:
        observation_space = spaces.Dict(obs)
        action_space = action

    with pytest.raises(ConfigError, match=f"{where}( space)? must be a Box of floats"):
        GymnasiumAdapter(Env(), 2, 2, 2)


def test_an_environment_that_exits_keeps_its_exit_code():
    import gymnasium
    import gymnasium_robotics
    from gcrl.actor import GymnasiumAdapter

    gymnasium.register_envs(gymnasium_robotics)
    env = gymnasium.make("PointMaze_UMaze-v3", max_episode_steps=300)
    adapter = GymnasiumAdapter(env, 4, 2, 2)
    adapter.reset(seed=0)

    def exits(action):
        raise SystemExit(9)

    env.step = exits
    with pytest.raises(SystemExit):
        adapter.step([0.0, 0.0])
    assert adapter.exit_code == 9


def refused(tmp_path, **config):
    """Starts an actor of a config that does not fit its environment: (exit code, stderr)."""
    name = f"gym-bad-{os.getpid()}"
    path = write_config(tmp_path, name, **config)
    p = subprocess.run(
        [sys.executable, "-m", "gcrl.actor", *role_args(path, name, tmp_path), "--id", "1"],
        cwd=ROOT,
        capture_output=True,
        check=False,
        text=True,
        timeout=120,
    )
    return p.returncode, p.stderr


def test_dimensions_that_do_not_fit_the_environment_are_refused(tmp_path):
    code, stderr = refused(tmp_path, obs_dim=6)
    assert code == 2
    assert "observation has 4 values" in stderr and "obs_dim is 6" in stderr, stderr


def test_a_config_of_the_wrong_types_is_refused_by_the_roles_own_validation(tmp_path):
    code, stderr = refused(tmp_path, obs_dim='"4"')
    assert code == 2
    assert "obs_dim" in stderr and "Traceback" not in stderr, stderr


def test_help_prints_the_usage():
    p = subprocess.run(
        [sys.executable, "-m", "gcrl.actor", "--help"],
        cwd=ROOT,
        capture_output=True,
        check=False,
        text=True,
        timeout=60,
    )
    assert p.returncode == 0 and "--config" in p.stdout, p.stderr


def test_an_unknown_environment_id_is_refused(tmp_path):
    code, stderr = refused(tmp_path, env_id="PointMaze_Nowhere-v9")
    assert code == 2
    assert "PointMaze_Nowhere-v9" in stderr, stderr


def test_the_launcher_starts_python_actors_and_restarts_a_killed_one(tmp_path):
    cluster = BIN / "cluster"
    if not cluster.exists():
        pytest.fail(f"{cluster} is missing: build the binaries (cargo build --release)")
    name = f"gym-launch-{os.getpid()}"
    # Evaluation rounds of 60 Python episodes take longer than training from one 1000-step
    # mark to the next, so the budget comes before its evaluation. The budget leaves time
    # for the killed actor's restart (the kill waits for the replay server's first reports,
    # about 2 s) also where training runs at 3000 environment steps/s (a Zen 5 EPYC).
    budget = 30000
    config = write_config(tmp_path, name, eval_episodes=30)
    log = tmp_path / "cluster.log"
    with open(log, "wb") as out:
        launcher = subprocess.Popen(
            [str(cluster), *role_args(config, name, tmp_path), "--env-steps", str(budget)],
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
        try:
            run = tmp_path / name

            def actor_pid():
                for line in log.read_text().splitlines():
                    if 'role="actor-1"' in line and "restart=false" in line:
                        return int(line.split("pid=")[1].split()[0])
                return None

            wait_until("the Python actor", lambda: actor_pid() is not None)
            wait_until(
                "stored episodes",
                lambda: any(int(r["inserted_episodes"]) >= 5 for r in rows(run / "replay.csv")),
            )
            pid = actor_pid()
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            assert b"gcrl.actor" in cmdline, cmdline
            os.kill(pid, signal.SIGKILL)
            assert launcher.wait(timeout=240) == 0, log.read_text()[-3000:]
        finally:
            if launcher.poll() is None:
                launcher.kill()
    text = log.read_text()
    assert "role died; restarting it" in text and "role=actor-1" in text, text[-3000:]
    assert int(rows(run / "replay.csv")[-1]["inserted_transitions"]) >= budget
    evals = rows(run / "eval.csv")
    assert evals and all(0.0 <= float(r["hard_success"]) <= 1.0 for r in evals)
    # The evaluation at the budget is in: the launcher stopped the training actor and waited
    # for the round that starts at the budget's stored steps or later.
    assert max(int(r["env_steps"]) for r in evals) >= budget, evals
    assert "final evaluation reported" in text, text[-3000:]

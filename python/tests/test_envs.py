"""The Rust environments as gymnasium environments (`gcrl.make`, the compiled gcrl._native):
gymnasium's own checker passes on every kind, the vectorised compute_reward is the replay
server's reward, and bad arguments raise errors naming what is wrong."""

import gcrl
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

ENVS = [
    ("point_maze", {"maze": "U"}),
    ("point_maze", {"maze": "S"}),
    ("point_maze", {"maze": "Pi"}),
    ("point_maze", {"maze": "omega"}),
    ("ant_maze", {"maze": "U", "max_episode_steps": 50}),
    ("push_and_reach", {}),
    ("box_2d", {}),
    ("flat_world", {}),
]


@pytest.mark.filterwarnings("ignore:.*Box observation space m")
@pytest.mark.parametrize("kind,options", ENVS, ids=[f"{k}-{o.get('maze', '')}" for k, o in ENVS])
def test_gymnasiums_checker_passes(kind, options):
    env = gcrl.make(kind, **options)
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"}
    assert "is_success" in info


def test_compute_reward_is_vectorised_and_matches_the_step_reward():
    env = gcrl.make("point_maze", maze="U", reward="distance")
    obs, _ = env.reset(seed=1)
    total_steps = 0
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total_steps += 1
        expected = -np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])
        assert reward == pytest.approx(expected, rel=1e-5)
        assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], {})
    batch_a = np.stack([obs["achieved_goal"]] * 4)
    batch_d = np.stack(
        [obs["desired_goal"], obs["achieved_goal"], obs["desired_goal"], obs["achieved_goal"]]
    )
    r = env.compute_reward(batch_a, batch_d, {})
    assert r.shape == (4,) and r[1] == 0.0 and r[0] == pytest.approx(reward)
    sparse = gcrl.make("point_maze", maze="U")
    assert (sparse.compute_reward(batch_a, batch_d, {}) == -1.0).all()


def test_the_point_moves_by_its_step_size_and_episodes_truncate_at_the_horizon():
    env = gcrl.make("point_maze", maze="U", step_size=0.25, max_episode_steps=7, hard_test=True)
    obs, _ = env.reset(seed=0)
    before = obs["observation"].copy()
    obs, *_ = env.step(np.array([1.0, 0.0], np.float32))
    assert obs["observation"] - before == pytest.approx([0.25, 0.0], abs=1e-6)
    truncated = False
    for _ in range(6):
        _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
        assert not terminated
    assert truncated
    # Box 2D gives no termination: episodes run the whole horizon even at the goal.
    assert not gcrl.make("box_2d")._env.ends_at_success()


def test_bad_arguments_name_what_is_wrong():
    with pytest.raises(ValueError, match="unknown environment kind"):
        gcrl.make("cart_pole")
    with pytest.raises(ValueError, match="step_size"):
        gcrl.make("point_maze", step_size=-1.0)
    with pytest.raises(ValueError, match="nowhere"):
        gcrl.make("point_maze", maze="nowhere.toml")
    with pytest.raises(ValueError, match="unknown field|colour"):
        gcrl.make("point_maze", colour="red")
    env = gcrl.make("box_2d")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3,\), expected \(2,\)"):
        env.step(np.zeros(3, np.float32))
    with pytest.raises(ValueError, match="goal's 2 values"):
        env.compute_reward(np.zeros(3), np.zeros(3), {})


def test_actions_goals_seeds_and_options_of_the_wrong_kind_are_refused():
    env = gcrl.make("point_maze", maze="U")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2))
    env.reset(seed=0)
    for action, error, reason in [
        (np.full(2, np.nan), ValueError, "finite"),
        (np.full(2, 1e300), ValueError, "finite"),  # inf as float32
        (["0.5", "0.5"], TypeError, "real numbers"),
        (np.ones(2, bool), TypeError, "real numbers"),
        (np.ones(2, complex), TypeError, "real numbers"),
        (None, TypeError, "numbers"),
        (np.zeros((2, 1)), ValueError, "shape"),
    ]:
        with pytest.raises(error, match=reason):
            env.step(action)
    with pytest.raises(ValueError, match="finite"):
        env.compute_reward(np.full(2, np.nan), np.zeros(2), {})
    with pytest.raises(ValueError, match="rectangular"):
        env.step([[0.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="do not broadcast"):
        env.compute_reward(np.zeros((3, 2)), np.zeros((4, 2)), {})
    for seed, error in [(2**64, ValueError), (-1, ValueError), (1.5, TypeError), (True, TypeError)]:
        with pytest.raises(error, match="seed must be an integer"):
            env.reset(seed=seed)
    env.reset(seed=np.int64(5))  # a NumPy integer is an integer
    with pytest.raises(TypeError, match="hard_test"):
        gcrl.make("point_maze", hard_test="no")
    # NumPy scalars are numbers; a string's quotes and newlines are escaped, not TOML.
    gcrl.make("point_maze", step_size=np.float32(0.5), max_episode_steps=np.int64(50))
    with pytest.raises(ValueError, match="maze"):
        gcrl.make("point_maze", maze='U"\nstep_size = 3')
    with pytest.raises(ValueError, match="option maze=.*not valid Unicode"):
        gcrl.make("point_maze", maze="\ud800")
    with pytest.raises(ValueError, match="not an \\[env\\] key"):
        gcrl.make("point_maze", **{"x = 1\nstep_size": 3})


def test_an_environment_works_from_another_thread():
    import threading

    env = gcrl.make("point_maze", maze="U")
    env.reset(seed=0)
    done = []
    worker = threading.Thread(target=lambda: done.append(env.step(np.zeros(2))))
    worker.start()
    worker.join()
    assert len(done) == 1

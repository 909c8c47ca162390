"""The benchmark scripts' pooling rules (bench/curves.py, bench/goal_sets.py): one evaluation
per seed and bucket, and "solved" as >= 0.9 from then on."""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "bench"))

import curves  # noqa: E402
import goal_sets  # noqa: E402


def test_a_bucket_holds_one_evaluation_per_seed_the_later_one():
    # Seed 1 was evaluated twice near 5000 steps (before training, then on time).
    points = [
        ("1", 4188, 0.1),
        ("1", 5017, 0.4),
        ("2", 5003, 0.2),
        ("1", 7510, 0.6),
        ("2", 7490, 0.8),
    ]
    buckets = curves.bucketed(points, 2500)
    assert list(buckets) == [5000, 7500]
    assert sorted(buckets[5000]) == [0.2, 0.4]
    assert sorted(buckets[7500]) == [0.6, 0.8]


def test_pooled_means_and_bands_are_over_seeds():
    per_seed = {"1": [(5000, 0.0), (7500, 1.0)], "2": [(5100, 0.5), (7400, 0.5)]}
    xs, mean, lo, hi = curves.pooled(per_seed, 2500)
    assert xs == [5000, 7500]
    assert mean == [0.25, 0.75]
    assert (lo, hi) == ([0.0, 0.5], [0.5, 1.0])


def test_a_goal_is_solved_from_the_bucket_after_which_it_stays_at_or_above_0_9():
    rows = [
        {"seed": s, "env_steps": str(step), "goal_set_success": goals}
        for s, step, goals in [
            (1, 5000, "0.90;0.00"),
            (2, 5000, "1.00;0.00"),
            (1, 7500, "0.80;0.90"),
            (2, 7500, "1.00;1.00"),
            (1, 10000, "1.00;1.00"),
            (2, 10000, "0.90;1.00"),
        ]
    ]
    buckets = goal_sets.by_bucket(rows, 2500)
    # Goal 1: mean 0.95, 0.90, 0.95 -> solved from 5000; goal 2: 0.0, 0.95, 1.0 -> 7500.
    assert goal_sets.solved_from(buckets) == [5000, 7500]
    step, last = goal_sets.last_per_seed(rows)
    assert step == 10000
    assert sorted(last) == [[0.9, 1.0], [1.0, 1.0]]


def test_a_maze_without_a_goal_set_has_no_buckets():
    rows = [{"seed": 1, "env_steps": "5000", "goal_set_success": ""}]
    assert goal_sets.by_bucket(rows, 2500) == []
    assert goal_sets.last_per_seed(rows) is None

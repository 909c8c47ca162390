"""Increasing-horizon goal sets (RIS Figure 7) in merged learning-curve rows: the
`goal_set_success` column holds one success rate per goal ("1.00;0.40;..."), goal 1 closest
to the start. Shared by plot_learning_curve.py and compare_goal_sets.py."""

import statistics

from curves import bucketed_rows  # bench/curves.py


def by_bucket(rows, interval):
    """[(env-step bucket, [per-seed list of per-goal success])], sorted by bucket, one
    evaluation per seed and bucket (`curves.bucketed`); empty when the maze has no goal set."""
    rows = [r for r in rows if r.get("goal_set_success")]
    return list(bucketed_rows(rows, interval, per_goal).items())


def per_goal(row):
    """A row's per-goal success rates."""
    return [float(v) for v in row["goal_set_success"].split(";")]


def last_per_seed(rows):
    """(the earliest of the seeds' last goal-set evaluations' steps, [each seed's last
    per-goal success]), or None when the maze has no goal set."""
    last = {
        r["seed"]: (int(r["env_steps"]), per_goal(r)) for r in rows if r.get("goal_set_success")
    }
    if not last:
        return None
    return min(x for x, _ in last.values()), [goals for _, goals in last.values()]


def mean_per_goal(per_seed):
    return [statistics.mean(s[i] for s in per_seed) for i in range(len(per_seed[0]))]


def spread_per_goal(per_seed):
    """(mean, mean - min, max - mean) per goal over seeds: bar heights and error bars."""
    mean = mean_per_goal(per_seed)
    lo = [m - min(s[i] for s in per_seed) for i, m in enumerate(mean)]
    hi = [max(s[i] for s in per_seed) - m for i, m in enumerate(mean)]
    return mean, lo, hi


def solved_from(buckets, threshold=0.9):
    """Per goal: the first bucket from which the mean success over seeds stays >= threshold
    to the end, or None."""
    solved = []
    for i in range(len(buckets[0][1][0])):
        at = None
        for b, per_seed in buckets:
            ok = statistics.mean(s[i] for s in per_seed) >= threshold
            at = (b if at is None else at) if ok else None
        solved.append(at)
    return solved

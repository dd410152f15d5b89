"""The replicated-study statistics (lavaman_rl.evaluate.study_stats) on simulated studies whose true
difference is known: the interval covers it about 95 % of the time, detects a small true lift and
finds none where none exists, and P(improvement) separates a better method from an equal one."""

import numpy as np
import pytest

from lavaman_rl.evaluate import study_stats as ss

TASK_RATES = np.array([0.35, 0.45, 0.55, 0.6])  # per-task success rates of the baseline


def simulated_pair(rng, lift: float, runs: int = 3, episodes: int = 40, run_sd: float = 0.05, scene_sd: float = 0.05):
    """Paired episode scores ``[R, T, E]`` (× 100) of two methods: Bernoulli episodes whose rate is the
    task's rate + the method's lift + a run effect (each run its own network) + a scene effect shared
    by both methods (the same test scene). The true mean difference is ``100 · lift``."""
    n_tasks = len(TASK_RATES)
    scene = rng.normal(0, scene_sd, (1, n_tasks, episodes))

    def method(offset):
        run = rng.normal(0, run_sd, (runs, n_tasks, 1))
        p = np.clip(TASK_RATES[None, :, None] + offset + run + scene, 0, 1)
        return 100.0 * rng.binomial(1, p)

    return method(lift), method(0.0)


def _delta_intervals(lift: float, trials: int, seed: int, **kw):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(trials):
        a, b = simulated_pair(rng, lift, **kw)
        out.append(ss.interval(a - b, lambda d: float(d.mean()), reps=300, seed=i))
    return np.array(out)


def test_interval_covers_the_true_difference_about_95_percent():
    ci = _delta_intervals(0.0, trials=160, seed=1)
    coverage = np.mean((ci[:, 0] <= 0.0) & (0.0 <= ci[:, 1]))
    assert 0.88 <= coverage <= 0.995, coverage


def test_small_true_lift_is_detected_and_no_lift_is_not():
    detected = _delta_intervals(0.12, trials=60, seed=2)
    null = _delta_intervals(0.0, trials=60, seed=3)
    power = np.mean(detected[:, 0] > 0)
    false_alarm = np.mean((null[:, 0] > 0) | (null[:, 1] < 0))
    assert power >= 0.6, power
    assert false_alarm <= 0.15, false_alarm


def test_run_only_resampling_would_be_too_narrow():
    """The two-level draw is wider than resampling (run, episode) rows as if independent when runs differ."""
    rng = np.random.default_rng(4)
    a, b = simulated_pair(rng, 0.0, run_sd=0.1)
    d = a - b
    two_level = np.diff(ss.interval(d, lambda x: float(x.mean()), reps=1000))[0]
    flat = d.transpose(1, 0, 2).reshape(1, d.shape[1], -1)  # one "run" of R*E episodes
    rows_only = np.diff(ss.interval(flat, lambda x: float(x.mean()), reps=1000))[0]
    assert two_level > 1.2 * rows_only


def test_probability_of_improvement_separates_better_from_equal():
    rng = np.random.default_rng(5)
    better = [ss.paired_difference(*simulated_pair(rng, 0.15), reps=200)["p_improvement"] for _ in range(4)]
    equal = [ss.paired_difference(*simulated_pair(rng, 0.0), reps=200)["p_improvement"] for _ in range(4)]
    assert np.mean(better) > 0.75
    assert 0.25 < np.mean(equal) < 0.75


def test_aggregate_mean_and_iqm_of_known_scores():
    x = np.zeros((3, 2, 4))
    x[:, 1] = 100.0  # task 0 always fails, task 1 always succeeds
    agg = ss.aggregate(x, reps=200)
    assert agg["mean"] == 50.0 and agg["mean_interval"] == [50.0, 50.0]
    assert [t["mean"] for t in agg["per_task"]] == [0.0, 100.0]
    assert agg["n_runs"] == 3 and agg["n_episodes"] == 4


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match=r"runs, tasks, episodes"):
        ss.aggregate(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="shapes differ"):
        ss.paired_difference(np.zeros((3, 2, 5)), np.zeros((2, 2, 5)))

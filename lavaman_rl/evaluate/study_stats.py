"""Statistics of a replicated study, with ``rliable`` (Agarwal et al., NeurIPS 2021).

Scores of one method are an array ``[R, T, E]``: R runs (each its own demonstration set and
fine-tuning seed), T tasks, E test episodes per run and task (episode score = total reward × 100).
Two methods compared are *paired*: run r of both trained on the same demonstrations with the same
seed, and episode e of both is the same test scene, so a difference is taken per episode
(``[R, T, E]`` of differences) before any resampling.

Intervals come from ``RunEpisodeBootstrap``: rliable's ``StratifiedBootstrap`` (strata = tasks)
taken one level down: each replicate draws R runs with replacement within each task, then E episodes
with replacement within each drawn run. Drawing only runs treats a run's mean as exact (with 3 runs
its intervals are too narrow); drawing only (run, episode) rows ignores that the episodes of a run
share one trained network. ``tests/test_study_stats.py`` measures the coverage of the result.

- ``aggregate(scores)``: mean and IQM over tasks with 95 % intervals (IQM, rliable's
  ``aggregate_iqm``, of the per-run task scores ``[R, T]``).
- ``paired_difference(a, b)``: mean of ``a − b`` with its interval, and P(a > b), rliable's
  ``probability_of_improvement`` on the per-run task scores with its stratified interval.
"""

from __future__ import annotations

import numpy as np
from rliable import library as rly
from rliable import metrics as rly_metrics

__all__ = ["RunEpisodeBootstrap", "interval", "aggregate", "paired_difference", "check_scores"]

REPS = 5000  # bootstrap replicates: the interval ends move by < 0.3 points between seeds at this count


def check_scores(scores, name: str = "scores") -> np.ndarray:
    """``scores`` as a float array ``[R, T, E]`` with R, T, E ≥ 1 and no NaN."""
    x = np.asarray(scores, dtype=np.float64)
    if x.ndim != 3 or min(x.shape) < 1:
        raise ValueError(f"{name}: expected [runs, tasks, episodes] with every size >= 1, got shape {x.shape}")
    if np.isnan(x).any():
        raise ValueError(f"{name}: contains NaN")
    return x


class RunEpisodeBootstrap(rly.StratifiedBootstrap):
    """Stratified two-level bootstrap of ``[R, T, E]`` scores: per task, R runs drawn with replacement,
    then E episodes drawn with replacement within each drawn run (``update_indices``); everything
    else (replicates, percentile / BCa intervals) is rliable's and arch's."""

    _name = "Stratified run-episode bootstrap"

    def update_indices(self):
        n_runs, n_tasks, n_eps = self._args_shape
        g = self.generator
        draw = g.integers if hasattr(g, "integers") else g.randint
        runs = draw(0, n_runs, size=(n_runs, n_tasks, 1))
        episodes = draw(0, n_eps, size=(n_runs, n_tasks, n_eps))
        return (np.broadcast_to(runs, (n_runs, n_tasks, n_eps)), self._strata_indices[0], episodes)


def _run_task(x: np.ndarray) -> np.ndarray:
    """Per-run task scores ``[R, T]`` of ``[R, T, E]``."""
    return x.mean(axis=2)


def _mean(x: np.ndarray) -> float:
    return float(x.mean())


def _iqm(x: np.ndarray) -> float:
    return float(rly_metrics.aggregate_iqm(_run_task(x)))


def interval(x: np.ndarray, func, reps: int = REPS, seed: int = 0, level: float = 0.95) -> list[float]:
    """Percentile interval of ``func(x)`` under ``RunEpisodeBootstrap`` (``x``: ``[R, T, E]``)."""
    bs = RunEpisodeBootstrap(x, seed=np.random.default_rng(seed))
    ci = bs.conf_int(lambda d: np.array([func(d)]), reps=reps, size=level, method="percentile")
    return [float(ci[0, 0]), float(ci[1, 0])]


def aggregate(scores, reps: int = REPS, seed: int = 0) -> dict:
    """``{mean, mean_interval, iqm, iqm_interval, per_task: [{mean, interval}], n_runs, n_episodes}`` of
    one method's ``[R, T, E]`` scores (the mean is over tasks of the mean over runs and episodes)."""
    x = check_scores(scores)
    per_task = [{"mean": float(x[:, t].mean()), "interval": interval(x[:, t:t + 1], _mean, reps, seed)}
                for t in range(x.shape[1])]
    return {"mean": _mean(x), "mean_interval": interval(x, _mean, reps, seed),
            "iqm": _iqm(x), "iqm_interval": interval(x, _iqm, reps, seed),
            "per_task": per_task, "n_runs": int(x.shape[0]), "n_episodes": int(x.shape[2])}


def paired_difference(a, b, reps: int = REPS, seed: int = 0) -> dict:
    """``a − b`` for paired ``[R, T, E]`` scores: ``{delta, delta_interval, per_task: [{delta,
    interval}], p_improvement, p_improvement_interval}``. ``p_improvement`` is rliable's
    ``probability_of_improvement`` of the per-run task scores (P(a's run > b's run), averaged over
    tasks), its interval rliable's ``StratifiedIndependentBootstrap`` over runs."""
    x, y = check_scores(a, "a"), check_scores(b, "b")
    if x.shape != y.shape:
        raise ValueError(f"paired scores: shapes differ, {x.shape} vs {y.shape} (runs, tasks, episodes)")
    d = x - y
    per_task = [{"delta": float(d[:, t].mean()), "interval": interval(d[:, t:t + 1], _mean, reps, seed)}
                for t in range(d.shape[1])]
    out = {"delta": _mean(d), "delta_interval": interval(d, _mean, reps, seed), "per_task": per_task}
    rx, ry = _run_task(x), _run_task(y)
    out["p_improvement"] = float(rly_metrics.probability_of_improvement(rx, ry))
    if rx.shape[0] > 1:
        state = np.random.get_state()  # rliable's independent bootstrap draws from numpy's global generator
        np.random.seed(seed)
        try:
            _, ci = rly.get_interval_estimates(
                {"p": [rx, ry]}, lambda u, v: np.array([rly_metrics.probability_of_improvement(u, v)]),
                reps=max(reps // 5, 200))
        finally:
            np.random.set_state(state)
        out["p_improvement_interval"] = [float(ci["p"][0, 0]), float(ci["p"][1, 0])]
    else:
        out["p_improvement_interval"] = None  # one run: no spread between runs to resample
    return out

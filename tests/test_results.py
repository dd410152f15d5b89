"""The one results shape (lavaman_rl.evaluate.results): records → scores → summary → table and plot."""

import numpy as np
import pytest

from lavaman_rl.evaluate import results, study_stats


def _entries(rng, rows: dict[str, float], runs=3, tasks=("a", "b"), episodes=40):
    return [(row, r, t, list(100.0 * (rng.random(episodes) < p))) for row, p in rows.items()
            for r in range(runs) for t in tasks]


def test_summary_separates_a_better_row_pairs_the_runs_and_renders(tmp_path):
    rng = np.random.default_rng(0)
    entries = _entries(rng, {"good": 0.85, "scratch": 0.35})
    entries = [e for e in entries if not (e[0] == "scratch" and e[1] == 2 and e[2] == "b")]  # run 2 lacks task b
    scores = results.collect(entries, ["a", "b"])
    assert sorted(scores["scratch"]) == [0, 1] and sorted(scores["good"]) == [0, 1, 2]
    res = results.summarise(scores, ["a", "b"], baseline="scratch", reps=500)
    good, base = res["rows"]["good"], res["rows"]["scratch"]
    assert good["runs"] == [0, 1, 2] and base["runs"] == [0, 1] and good["n_episodes"] == [40, 40]
    assert good["interval"][0] > base["interval"][1]
    d = res["differences"]["good-scratch"]
    assert d["runs"] == [0, 1] and d["interval"][0] > 0 and d["p_improvement"] == 1.0
    # the same numbers as study_stats on the paired [R, T, E] arrays
    x = np.asarray([scores["good"][r] for r in (0, 1)])
    y = np.asarray([scores["scratch"][r] for r in (0, 1)])
    assert d["delta"] == pytest.approx(study_stats.paired_difference(x, y, 500)["delta"])
    assert good["per_run"][0] == pytest.approx([np.mean(scores["good"][0][0]), np.mean(scores["good"][0][1])])
    md = results.markdown(res, results.fraction, {"a": "Task A"}, extra=["| paper | | 0.90 | 0.80 | 0.85 |"])
    assert "| good | 3 | " in md and "| Task A |" in md and "| good − scratch (paired) | 2 | +" in md
    assert md.rstrip().endswith("| paper | | 0.90 | 0.80 | 0.85 |")
    results.plot_bars(res, tmp_path / "bars.png", "score")
    assert (tmp_path / "bars.png").stat().st_size > 1000


def test_tasks_with_different_episode_counts_pool_every_episode():
    """Grounding's clutter levels hold different numbers of expressions: the row's mean is over all of them."""
    scores = {"m": {0: [[100, 0, 0, 0], [100, 100]], 1: [[0, 0, 0, 0], [100, 0]]}}
    res = results.summarise(scores, ["few", "many"], reps=200)
    row = res["rows"]["m"]
    assert row["mean"] == pytest.approx(100 * 4 / 12)  # 4 hits of 12 episodes, not the mean of task means
    assert row["per_task"]["few"]["mean"] == pytest.approx(100 / 8) and row["n_episodes"] == [4, 2]


def test_inconsistent_scores_are_refused_by_name():
    with pytest.raises(ValueError, match="row 'm': task 0 has episode arrays of shapes"):
        results.summarise({"m": {0: [[1.0, 0.0]], 1: [[1.0]]}}, ["a"])
    with pytest.raises(ValueError, match="row 'm': run 0 has 1 tasks, expected 2"):
        results.summarise({"m": {0: [[1.0]]}}, ["a", "b"])
    with pytest.raises(ValueError, match="not paired"):
        results.summarise({"a": {0: [[1.0, 0.0]]}, "b": {0: [[1.0]]}}, ["t"], baseline="b")

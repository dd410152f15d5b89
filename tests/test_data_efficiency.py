"""The data-efficiency study's aggregation: averages, lifts and targets from finished cells on disk."""

import json
import random

import pytest

from lavaman_rl.studies.data_efficiency import aggregate, cell_dir, check_targets, markdown, read_cell
from lavaman_rl.evaluate.tables import average_interval, difference_interval

TASKS = ["put-block-in-bowl", "packing-objects-seq"]


def _write_cell(root, n, backbone, task, rewards, val_score=50.0):
    """A finished cell in the layout of ``finetune_and_evaluate``: results, episodes, val, metrics."""
    d = cell_dir(root, n, backbone, task)
    d.mkdir(parents=True)
    score = 100.0 * sum(rewards) / len(rewards)
    res = {task: {"score": score, "success_rate": sum(r > 0.99 for r in rewards) / len(rewards),
                  "n_episodes": len(rewards)}, "checkpoint": "step_000300"}
    (d / "results.json").write_text(json.dumps(res))
    with open(d / "episodes.jsonl", "w") as f:
        for i, r in enumerate(rewards):
            f.write(json.dumps({"task": task, "split": "test", "seed": i, "total_reward": r}) + "\n")
    (d / "val.json").write_text(json.dumps({"step_000300": {"average": {"score": val_score},
                                                            task: {"n_episodes": 50}}}))
    (d / "metrics.jsonl").write_text(json.dumps({"step": 300, "loss": 2.5}) + "\n")


def _rewards(p, n=60, seed=0):
    rng = random.Random(seed)
    return [1.0 if rng.random() < p else 0.0 for _ in range(n)]


def _study(tmp_path, p_pre, p_scr, n=10):
    rows = []
    for i, t in enumerate(TASKS):
        _write_cell(tmp_path, n, "pretrained", t, _rewards(p_pre, seed=i))
        _write_cell(tmp_path, n, "scratch", t, _rewards(p_scr, seed=10 + i))
        rows += [read_cell(tmp_path, n, "pretrained", t), read_cell(tmp_path, n, "scratch", t)]
    res = aggregate(rows, TASKS)
    res["targets"] = check_targets(res)
    return res


def test_average_and_lift_separate_a_better_backbone(tmp_path):
    res = _study(tmp_path, 0.8, 0.2)
    avg = res["average"]["10"]
    cells = {(c["backbone"], c["task"]): c for c in res["cells"]}
    assert avg["pretrained"]["score"] == pytest.approx(
        sum(cells[("pretrained", t)]["score"] for t in TASKS) / len(TASKS))
    lo, hi = avg["pretrained"]["score_interval"]
    assert lo < avg["pretrained"]["score"] < hi
    lift = res["lift"]["10"]["pretrained"]["average"]
    assert lift["delta"] == pytest.approx(avg["pretrained"]["score"] - avg["scratch"]["score"])
    assert lift["delta_interval"][0] > 0  # a 60-point gap on 120 episodes per backbone is seen
    met = {t["name"]: t["met"] for t in res["targets"]}
    assert met["10 demos: pretrained ≥ scratch + 15 on the average, intervals apart"] is True
    assert met["1 demo: pretrained above scratch on every task"] is None  # no 1-demo cells
    table = markdown(res)
    assert "lift pretrained − scratch" in table and "| 10 | pretrained | put-block-in-bowl |" in table


def test_equal_backbones_show_no_lift(tmp_path):
    res = _study(tmp_path, 0.5, 0.5)
    lo, hi = res["lift"]["10"]["pretrained"]["average"]["delta_interval"]
    assert lo < 0 < hi
    met = {t["name"]: t["met"] for t in res["targets"]}
    assert met["10 demos: pretrained ≥ scratch + 15 on the average, intervals apart"] is False


def test_average_needs_every_task(tmp_path):
    _write_cell(tmp_path, 1, "pretrained", TASKS[0], _rewards(0.5))
    res = aggregate([read_cell(tmp_path, 1, "pretrained", TASKS[0])], TASKS)
    assert res["average"] == {} and res["lift"] == {}


def test_read_cell_rejects_inconsistent_episode_counts(tmp_path):
    _write_cell(tmp_path, 10, "scratch", TASKS[0], _rewards(0.5))
    d = cell_dir(tmp_path, 10, "scratch", TASKS[0])
    lines = (d / "episodes.jsonl").read_text().splitlines()
    (d / "episodes.jsonl").write_text("\n".join(lines[:-3]) + "\n")
    with pytest.raises(ValueError, match="episodes.jsonl"):
        read_cell(tmp_path, 10, "scratch", TASKS[0])
    assert read_cell(tmp_path, 10, "scratch", TASKS[1]) is None


def test_average_interval_narrows_with_episodes():
    many = [_rewards(0.5, n=400, seed=s) for s in range(3)]
    few = [g[:40] for g in many]
    w_many = (lambda iv: iv[1] - iv[0])(average_interval([[100 * r for r in g] for g in many]))
    w_few = (lambda iv: iv[1] - iv[0])(average_interval([[100 * r for r in g] for g in few]))
    assert w_many < 0.5 * w_few
    lo, hi = difference_interval([[100.0] * 30], [[0.0] * 30])
    assert lo == hi == 100.0


@pytest.mark.slow
def test_recipe_runs_cells_in_workers_and_resumes(tmp_path):
    """The recipe end to end on one task and two backbones at 1 demo (2 workers), then a rerun that
    trains nothing and rebuilds the same outputs."""
    import importlib.util
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    recipes = Path(__file__).resolve().parents[1] / "recipes"
    spec = importlib.util.spec_from_file_location("data_efficiency_recipe", recipes / "data_efficiency.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with initialize_config_dir(config_dir=str(recipes / "config"), version_base=None):
        cfg = compose("data_efficiency", overrides=[
            f"out={tmp_path}", "tasks=[put-block-in-bowl]", "budgets=[{n_demos: 1, steps: 4, save_every: 2}]",
            "eval.n_val=2", "eval.n_test=3", "eval.n_train_scenes=1", "workers=2", "train.batch_size=2"])
    res = mod.run(cfg)
    assert sorted(c["backbone"] for c in res["cells"]) == ["pretrained", "scratch"]
    assert all(c["n_episodes"] == 3 and c["checkpoint"] in ("step_000002", "step_000004") for c in res["cells"])
    assert all(c["train_scenes_score"] is not None and c["val_score"] is not None for c in res["cells"])
    assert (tmp_path / "data_efficiency.png").stat().st_size > 0
    mtime = (cell_dir(tmp_path, 1, "scratch", "put-block-in-bowl") / "results.json").stat().st_mtime
    again = mod.run(cfg)
    assert (cell_dir(tmp_path, 1, "scratch", "put-block-in-bowl") / "results.json").stat().st_mtime == mtime
    assert [c["score"] for c in again["cells"]] == [c["score"] for c in res["cells"]]

"""The data-efficiency study's aggregation: averages, lifts and targets from finished cells on disk."""

import json
import random

import numpy as np
import pytest

import torch
from tensordict import TensorDict

from lavaman_rl.data.demos import DemoStore
from lavaman_rl.studies.data_efficiency import (Cell, aggregate, cell_dir, check_targets, markdown, merge, read_cell,
                                               shared_trainings)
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


def test_merge_keeps_only_the_averages_and_lifts_whose_cells_it_keeps(tmp_path):
    ten = _study(tmp_path / "a", 0.8, 0.2)  # pretrained and scratch, 10 demos
    one = _study(tmp_path / "b", 0.6, 0.4, n=1)
    _write_cell(tmp_path / "c", 10, "scratch", TASKS[0], _rewards(0.9, seed=7))  # a rerun of one 10-demo cell
    rerun = aggregate([read_cell(tmp_path / "c", 10, "scratch", TASKS[0])], TASKS)
    res = merge({"a": ten, "b": one, "c": rerun})
    by = {(c["n_demos"], c["backbone"], c["task"]): c for c in res["cells"]}
    assert len(by) == len(res["cells"]) == 8
    assert by[(10, "scratch", TASKS[0])]["source"] == "c" and by[(10, "scratch", TASKS[0])]["score"] == rerun["cells"][0]["score"]
    assert by[(10, "pretrained", TASKS[0])]["source"] == "a" and by[(1, "scratch", TASKS[1])]["source"] == "b"
    # the 10-demo pretrained average is still all "a"'s; scratch's now mixes "a" and "c", so it and
    # every 10-demo lift that reads the replaced cell are gone; the 1-demo study is whole
    assert res["average"]["10"] == {"pretrained": ten["average"]["10"]["pretrained"]}
    assert set(res["lift"]["10"]["pretrained"]) == {TASKS[1]}
    assert res["average"]["1"] == one["average"]["1"] and res["lift"]["1"] == one["lift"]["1"]
    assert [c["n_demos"] for c in res["cells"]] == [1] * 4 + [10] * 4
    assert "| source |" in markdown({**res, "targets": check_targets(res)})
    with pytest.raises(ValueError, match="tasks"):
        merge({"a": ten, "d": {**one, "tasks": TASKS[:1]}})


def test_average_interval_narrows_with_episodes():
    many = [_rewards(0.5, n=400, seed=s) for s in range(3)]
    few = [g[:40] for g in many]
    w_many = (lambda iv: iv[1] - iv[0])(average_interval([[100 * r for r in g] for g in many]))
    w_few = (lambda iv: iv[1] - iv[0])(average_interval([[100 * r for r in g] for g in few]))
    assert w_many < 0.5 * w_few
    lo, hi = difference_interval([[100.0] * 30], [[0.0] * 30])
    assert lo == hi == 100.0


def test_difference_interval_pairs_the_episodes():
    """Two methods that differ by 10 points on every scene, scenes of very different difficulty: paired,
    the difference is exact; resampled independently it would be as wide as the scenes' spread."""
    scenes = [float(x) for x in np.random.default_rng(0).uniform(0, 90, 60)]
    lo, hi = difference_interval([[s + 10 for s in scenes]], [scenes])
    assert lo == pytest.approx(10.0) and hi == pytest.approx(10.0)
    with pytest.raises(ValueError, match="paired episodes"):
        difference_interval([[1.0, 2.0]], [[1.0]])


def _store(root, task, seeds, offset=0.0):
    store = DemoStore(root / task)
    for seed in seeds:
        store.append(TensorDict({"x": torch.full((2, 3), seed + offset)}, [2]), {"seed": seed, "task": task})


def test_cells_with_the_same_demonstrations_share_one_fine_tuning(tmp_path):
    demos, out = tmp_path / "demos", tmp_path / "out"
    _store(demos, "packing-objects-seq", [0, 2])
    _store(demos, "packing-objects-inter-seq", [0, 2])  # the same episodes, collected under another task
    _store(demos, "put-block-in-bowl", [0, 2], offset=0.5)  # other episodes
    tasks = ["packing-objects-seq", "packing-objects-inter-seq", "put-block-in-bowl"]
    grid = [Cell(2, b, t, init, 4, 2) for b, init in (("pretrained", "tiny-tabletop"), ("scratch", None)) for t in tasks]
    seq, inter = Cell(2, "scratch", tasks[0], None, 4, 2), Cell(2, "scratch", tasks[1], None, 4, 2)
    assert shared_trainings(grid, grid, out, demos) == {
        Cell(2, "pretrained", tasks[1], "tiny-tabletop", 4, 2): Cell(2, "pretrained", tasks[0], "tiny-tabletop", 4, 2),
        inter: seq}
    longer = Cell(2, "scratch", tasks[1], None, 8, 2)  # another schedule trains another network
    assert shared_trainings([longer], [*grid, longer], out, demos) == {}
    # a finished cell that recorded these demonstrations leads a later run of its twin...
    d = cell_dir(out, 2, "scratch", tasks[0])
    (d / "checkpoints" / "step_000004").mkdir(parents=True)
    (d / "checkpoints" / "step_000004" / "train_state.pt").write_bytes(b"")
    (d / "demos.json").write_text(json.dumps({"fingerprint": DemoStore(demos / tasks[0]).fingerprint(2)}))
    assert shared_trainings([inter], grid, out, demos) == {inter: seq}
    # ...not one that trained on other demonstrations (the store has changed since)
    (d / "demos.json").write_text(json.dumps({"fingerprint": DemoStore(demos / tasks[2]).fingerprint(2)}))
    assert shared_trainings([inter], grid, out, demos) == {}


def test_training_groups_put_each_follower_after_its_leader():
    from lavaman_rl.studies.data_efficiency import training_groups

    a, b, c, d = (Cell(2, "scratch", t, None, 4, 2) for t in ("t0", "t1", "t2", "t3"))
    outside = Cell(2, "pretrained", "t0", "tiny-tabletop", 4, 2)  # a leader that finished in an earlier run
    e = Cell(2, "pretrained", "t1", "tiny-tabletop", 4, 2)
    groups = training_groups([b, a, c, e, d], {b: a, d: a, e: outside})
    assert groups == [[(a, None), (b, a), (d, a)], [(c, None)], [(e, outside)]]
    flat = [cell for g in groups for cell, _ in g]
    assert len(flat) == 5 and set(flat) == {a, b, c, d, e}  # every cell exactly once


def _recipe(overrides: list[str]):
    """recipes/data_efficiency.py as a module, and its config composed with ``overrides``."""
    import importlib.util
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    recipes = Path(__file__).resolve().parents[1] / "recipes"
    spec = importlib.util.spec_from_file_location("data_efficiency_recipe", recipes / "data_efficiency.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with initialize_config_dir(config_dir=str(recipes / "config"), version_base=None):
        return mod, compose("data_efficiency", overrides=overrides)


@pytest.mark.slow
def test_recipe_runs_cells_in_workers_and_resumes(tmp_path):
    """The recipe end to end on one task and two backbones at 1 demo (2 workers), then a rerun that
    trains nothing and rebuilds the same outputs."""
    mod, cfg = _recipe([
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


@pytest.mark.slow
def test_recipe_tests_an_unseen_class_task_with_the_seen_task_s_fine_tuning(tmp_path):
    """packing-objects-inter-seq trains on the seen classes' demonstrations, so its cell reuses the
    packing-objects-seq cell's fine-tuning (the same weights) and chooses and tests its own checkpoint."""
    tasks = ["packing-objects-seq", "packing-objects-inter-seq"]
    mod, cfg = _recipe([
        f"out={tmp_path}", f"tasks=[{','.join(tasks)}]", "~backbones.pretrained",
        "budgets=[{n_demos: 1, steps: 4, save_every: 2}]", "eval.n_val=2", "eval.n_test=2",
        "eval.n_train_scenes=1", "workers=2", "train.batch_size=2"])
    res = mod.run(cfg)
    rows = {c["task"]: c for c in res["cells"]}
    assert rows[tasks[1]]["trained_in"] == tasks[0] and rows[tasks[0]]["trained_in"] is None
    seq, inter = (cell_dir(tmp_path, 1, "scratch", t) for t in tasks)
    for ckpt in ("step_000002", "step_000004"):
        a, b = (d / "checkpoints" / ckpt / "model.safetensors" for d in (seq, inter))
        assert a.read_bytes() == b.read_bytes()
    for d, t in ((seq, tasks[0]), (inter, tasks[1])):  # each cell chose and tested on its own task
        val = json.loads((d / "val.json").read_text())
        assert all(set(v) - {"average"} == {t} for v in val.values())
        assert t in json.loads((d / "results.json").read_text())
    mtime = (inter / "results.json").stat().st_mtime
    again = mod.run(cfg)
    assert (inter / "results.json").stat().st_mtime == mtime
    assert {c["task"]: c["trained_in"] for c in again["cells"]} == {tasks[0]: None, tasks[1]: tasks[0]}

"""The replicated lift study: cells write committed records, the tables come from the records alone,
paired runs share demonstrations and test seeds, and a better backbone shows a lift that an equal one
does not."""

import json
import shutil
from dataclasses import asdict, replace

import numpy as np
import pytest

from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies import lift_study
from lavaman_rl.studies.replicates import Replicate, read_record, record_path, run_replicate, weights_sha256

TASKS = ["task-a", "task-b"]


def _fake_record(records, cell, rng, rate, n_test=30):
    eps = [{"seed": 10001 + 2 * i, "total_reward": float(rng.random() < rate), "success": False} for i in range(n_test)]
    rec = {"cell": asdict(cell), "init_sha256": None, "test": {"episodes": eps},
           "demos": {"seeds": [2 * (cell.run * cell.n_demos + i) for i in range(cell.n_demos)]},
           "val": {"scores": {"step_000002": 50.0}}, "checkpoint": "step_000002",
           "machine": {"cpu": "test CPU", "precision": "fp32"}, "wall_s": {"train_s": 60.0, "val_s": 30.0, "test_s": 30.0}}
    write_json(rec, record_path(records, cell))


def _study(tmp_path, rates: dict, runs=3, seed=0):
    cells = lift_study.cells({b: None for b in rates}, TASKS, {}, runs, 10, 2, 1)
    rng = np.random.default_rng(seed)
    for c in cells:
        _fake_record(tmp_path, c, rng, rates[c.backbone] + rng.normal(0, 0.03))
    return cells


def test_better_backbone_shows_a_paired_lift_and_an_equal_one_does_not(tmp_path):
    cells = _study(tmp_path / "a", {"good": 0.8, "scratch": 0.4})
    res = lift_study.summarise(cells, tmp_path / "a", TASKS, reps=500)
    d = res["differences"]["good-scratch"]
    assert d["interval"][0] > 20 and d["p_improvement"] > 0.9 and d["runs"] == [0, 1, 2]
    assert res["targets"]["good"] == {"lift": True, "interval_above": True, "p_improvement": True, "runs": True}
    cells = _study(tmp_path / "b", {"same": 0.5, "scratch": 0.5}, seed=1)
    d = lift_study.summarise(cells, tmp_path / "b", TASKS, reps=500)["differences"]["same-scratch"]
    assert d["interval"][0] < 0 < d["interval"][1]
    assert not lift_study.summarise(cells, tmp_path / "b", TASKS, reps=500)["targets"]["same"]["lift"]


def test_a_comparison_between_two_pretrained_backbones_is_paired_and_tabulated(tmp_path):
    cells = _study(tmp_path, {"goal": 0.8, "mae": 0.5, "scratch": 0.4})
    res = lift_study.summarise(cells, tmp_path, TASKS, reps=500, compare=[("goal", "mae"), ("goal", "absent")])
    assert list(res["differences"]) == ["goal-scratch", "mae-scratch", "goal-mae"]  # a pair without runs is left out
    d = res["differences"]["goal-mae"]
    assert d["interval"][0] > 15 and d["p_improvement"] > 0.9 and d["runs"] == [0, 1, 2]
    assert "| goal − mae (paired) | 3 |" in lift_study.markdown(res)


def test_incomplete_runs_are_left_out_and_status_estimates_the_rest(tmp_path):
    cells = _study(tmp_path, {"good": 0.8, "scratch": 0.4})
    record_path(tmp_path, next(c for c in cells if c.backbone == "scratch" and c.run == 2 and c.task == "task-b")).unlink()
    res = lift_study.summarise(cells, tmp_path, TASKS, reps=200)
    assert res["rows"]["scratch"]["runs"] == [0, 1] and res["rows"]["good"]["runs"] == [0, 1, 2]
    assert res["differences"]["good-scratch"]["runs"] == [0, 1]  # paired: only the runs both have
    st = lift_study.status(cells, tmp_path)
    assert (st["done"], st["left"]) == (len(cells) - 1, 1)
    assert st["estimate_s_left"] == pytest.approx(120.0)


def test_records_of_other_demonstrations_are_not_paired(tmp_path):
    cells = _study(tmp_path, {"good": 0.8, "scratch": 0.4}, runs=1)
    c = next(c for c in cells if c.backbone == "good")
    rec = json.loads(record_path(tmp_path, c).read_text())
    rec["demos"]["seeds"] = [999]
    write_json(rec, record_path(tmp_path, c))
    with pytest.raises(ValueError, match="different demonstrations"):
        lift_study.summarise(cells, tmp_path, TASKS, reps=100)


def test_a_record_of_other_weights_is_superseded(tmp_path):
    from lavaman_rl.modules.zoo import shipped_dir

    weights = tmp_path / "w"
    shutil.copytree(shipped_dir("tiny-tabletop"), weights)
    cell = Replicate("mine", str(weights), "task-a", "task-a", 0, 10, 2, 1)
    rng = np.random.default_rng(0)
    _fake_record(tmp_path, cell, rng, 0.5)
    rec = json.loads(record_path(tmp_path, cell).read_text())
    rec["init_sha256"] = weights_sha256(str(weights))
    write_json(rec, record_path(tmp_path, cell))
    assert read_record(tmp_path, cell) is not None
    (weights / "model.safetensors").write_bytes((weights / "model.safetensors").read_bytes()[:-4] + b"\0\0\0\0")
    with pytest.raises(ValueError, match="superseded"):
        read_record(tmp_path, cell)
    with pytest.raises(ValueError, match="recorded for"):
        read_record(tmp_path, replace(cell, steps=3))


def test_a_record_of_other_fine_tuning_settings_is_refused(tmp_path):
    """A record measured with a full-resolution head is not read as a cell of a half-resolution study."""
    from lavaman_rl.studies.replicates import cell_config

    cell = Replicate("scratch", None, "task-a", "task-a", 1, 10, 2, 1)
    _fake_record(tmp_path, cell, np.random.default_rng(0), 0.5)
    model = {"preset": "tiny", "image_size": [160, 80]}
    rec = json.loads(record_path(tmp_path, cell).read_text())
    rec["train"] = asdict(cell_config(cell, {"map_stride": 1, "seed": 5}))
    rec["model"] = model
    write_json(rec, record_path(tmp_path, cell))
    assert rec["train"]["seed"] == 6 and rec["train"]["steps"] == 2  # the cell's own seed and schedule
    assert read_record(tmp_path, cell, {"map_stride": 1, "seed": 5}, model) is not None
    assert read_record(tmp_path, cell) is not None  # no settings given: not checked
    with pytest.raises(ValueError, match=r"other train settings.*'map_stride': \(1, 2\)"):
        read_record(tmp_path, cell, {"map_stride": 2, "seed": 5}, model)
    with pytest.raises(ValueError, match="other model settings"):
        read_record(tmp_path, cell, {"map_stride": 1, "seed": 5}, {**model, "image_size": [320, 160]})


def test_cells_train_on_disjoint_demonstrations_and_write_their_record(tmp_path):
    """Two runs of one scratch cell on the real harness (tiny budgets): own demonstrations, own seed,
    a record with every test episode; a second call reads the record instead of running."""
    from lavaman_rl.data.collect import collect_oracle_demos

    collect_oracle_demos("put-block-in-bowl", "train", 2, tmp_path / "demos" / "put-block-in-bowl", progress=False)
    model = {"preset": "tiny", "image_size": [160, 80], "overrides": {"goal_residual": True}}
    kw = dict(records=tmp_path / "records", work=tmp_path / "work", demos_root=tmp_path / "demos",
              train={"batch_size": 2, "warmup_steps": 1, "augment": False, "amp": "fp32"}, model=model,
              n_val=1, n_test=2, threads=1)
    recs = [run_replicate(Replicate("scratch", None, "put-block-in-bowl", "put-block-in-bowl", r, 1, 2, 1), **kw)
            for r in (0, 1)]
    assert recs[0]["demos"]["seeds"] != recs[1]["demos"]["seeds"]
    assert (recs[0]["train"]["seed"], recs[1]["train"]["seed"]) == (0, 1)
    assert [e["seed"] for e in recs[0]["test"]["episodes"]] == [e["seed"] for e in recs[1]["test"]["episodes"]]
    assert set(recs[0]["val"]["scores"]) == {"step_000001", "step_000002"}
    shutil.rmtree(tmp_path / "work")  # the record alone answers from now on
    again = run_replicate(Replicate("scratch", None, "put-block-in-bowl", "put-block-in-bowl", 0, 1, 2, 1), **kw)
    assert again == recs[0]


@pytest.mark.slow
def test_recipe_runs_cell_groups_in_a_pool_and_resumes(tmp_path):
    """recipes/lift_study.py's run on two backbone columns (two groups, two workers, tiny budgets):
    a record per cell, then a rerun that trains nothing."""
    import importlib.util
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    recipes = Path(__file__).resolve().parents[1] / "recipes"
    spec = importlib.util.spec_from_file_location("lift_study_recipe", recipes / "lift_study.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    with initialize_config_dir(config_dir=str(recipes / "config"), version_base=None):
        cfg = compose("lift_study", overrides=[
            f"records={tmp_path / 'records'}", f"work={tmp_path / 'work'}", "tasks=[put-block-in-bowl]",
            "backbones.shipped=null", "~backbones.no_language", "runs=1", "n_demos=1", "steps=2", "save_every=1",
            "eval.n_val=1", "eval.n_test=1", "workers=2", "train.batch_size=2", "train.augment=false", "train.amp=fp32"])
    mod.run(cfg)
    paths = sorted((tmp_path / "records").rglob("run0.json"))
    assert [p.parent.parent.name for p in paths] == ["scratch", "shipped"]
    mtimes = [p.stat().st_mtime_ns for p in paths]
    mod.run(cfg)
    assert [p.stat().st_mtime_ns for p in paths] == mtimes

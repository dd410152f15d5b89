"""recipes/reproduce.py: table cells write committed records, status counts what is left, the tables come
from the records alone (byte-identical on a rerun), and a better backbone shows a paired lift."""

import json
import subprocess
import sys
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import pytest

from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies import reproduce
from lavaman_rl.studies.replicates import cell_config

ROOT = Path(__file__).resolve().parents[1]
BUDGETS = [{"n_demos": 10, "runs": 3, "steps": 2, "save_every": 1}, {"n_demos": 100, "runs": 1, "steps": 4, "save_every": 2}]


def _recipe_settings() -> dict:
    """The recipe's own ``train`` and ``model`` settings (what its records must have been measured with)."""
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from lavaman_rl.train.configs import register_configs

    register_configs()
    with initialize_config_dir(str(ROOT / "recipes" / "config"), version_base=None):
        cfg = compose("reproduce")
    return {"train": OmegaConf.to_container(cfg.train), "model": OmegaConf.to_container(cfg.model)}


def _fake_record(records, cell, rng, rate, n_test=20, settings=None):
    tgt = reproduce.target(cell.table)
    test = {t: {"score": 0.0, "episodes": [{"seed": 10001 + 2 * i, "total_reward": float(rng.random() < rate),
                                            "success": False} for i in range(n_test)]} for t in tgt.tasks}
    for t in test.values():
        t["score"] = 100.0 * float(np.mean([e["total_reward"] for e in t["episodes"]]))
    rec = {"cell": asdict(cell), "init_sha256": None, "test": test,
           "demos": {t: {"seeds": [2 * (cell.first_episode + i) for i in range(cell.n_demos)]} for t in tgt.train_tasks},
           "val": {"scores": {"step_000002": {t: 50.0 for t in tgt.tasks}}}, "checkpoint": "step_000002",
           "machine": {"cpu": "test CPU", "precision": "fp32"}, "wall_s": {"train_s": 600.0, "val_s": 60.0, "test_s": 60.0},
           "train": asdict(cell_config(cell, (settings or {}).get("train", {"map_stride": 2}))),
           "model": (settings or {}).get("model", {"preset": "tiny"})}
    write_json(rec, reproduce.record_path(records, cell))


def _table(records, rates, seed=0, table="2", settings=None):
    cells = reproduce.cells(table, {b: None for b in rates}, BUDGETS)
    rng = np.random.default_rng(seed)
    for c in cells:
        _fake_record(records, c, rng, rates[c.backbone], settings=settings)
    return cells


def test_targets_train_on_the_seen_tasks_and_carry_the_papers_rows():
    t1, t2 = reproduce.target("1"), reproduce.target(2)
    assert len(t1.tasks) == 10 and len(t2.tasks) == 6
    assert "packing-unseen-objects-seq" not in t1.train_tasks and len(t1.train_tasks) == 8
    assert t2.train_tasks == ["packing-objects-seq", "packing-objects-group"]
    for t in (t1, t2):  # every published row: one value per task and the average, which is their mean
        for row, vals in t.paper.items():
            assert len(vals) == len(t.tasks) + 1
            assert vals[-1] == pytest.approx(np.mean(vals[:-1]), abs=0.011), row
    with pytest.raises(ValueError, match="table: expected one of"):
        reproduce.target("3c")


def test_a_better_backbone_shows_a_paired_lift_from_the_records_alone(tmp_path):
    cells = _table(tmp_path, {"shipped": 0.8, "scratch": 0.4})
    res = reproduce.summarise(cells, tmp_path, reps=300)
    b10 = res["budgets"]["10"]
    assert b10["rows"]["shipped"]["runs"] == [0, 1, 2] and res["budgets"]["100"]["rows"]["shipped"]["runs"] == [0]
    d = b10["differences"]["shipped-scratch"]
    assert d["interval"][0] > 20 and d["p_improvement"] > 0.9
    md = reproduce.markdown(res)
    assert "paper: LaVA-Man" in md and "gap: shipped − paper LaVA-Man" in md and "Packing obj-inter-seq" in md
    same = _table(tmp_path / "same", {"shipped": 0.5, "scratch": 0.5}, seed=1)
    d = reproduce.summarise(same, tmp_path / "same", reps=300)["budgets"]["10"]["differences"]["shipped-scratch"]
    assert d["interval"][0] < 0 < d["interval"][1]


def test_status_of_a_half_finished_table_and_records_of_other_settings(tmp_path):
    cells = _table(tmp_path, {"shipped": 0.8, "scratch": 0.4})
    gone = [c for c in cells if c.run == 2 or c.n_demos == 100]
    for c in gone:
        reproduce.record_path(tmp_path, c).unlink()
    st = reproduce.status(cells, tmp_path)
    assert (st["done"], st["left"]) == (len(cells) - len(gone), len(gone))
    assert st["estimate_s_left"] == pytest.approx(720.0 * len(gone))  # the done cells' mean wall time
    res = reproduce.summarise(cells, tmp_path, reps=200)
    assert res["budgets"]["10"]["differences"]["shipped-scratch"]["runs"] == [0, 1] and not res["budgets"]["100"]["rows"]
    c = cells[0]
    assert reproduce.read_record(tmp_path, c, {"map_stride": 2}, {"preset": "tiny"}) is not None
    with pytest.raises(ValueError, match="other train settings"):
        reproduce.read_record(tmp_path, c, {"map_stride": 1}, {"preset": "tiny"})
    with pytest.raises(ValueError, match="recorded for"):
        write_json({**json.loads(reproduce.record_path(tmp_path, c).read_text()), "cell": asdict(replace(c, steps=9))},
                   reproduce.record_path(tmp_path, c))
        reproduce.read_record(tmp_path, c)


def test_recipe_aggregate_is_byte_identical_on_a_rerun(tmp_path):
    _table(tmp_path, {"shipped": 0.7, "scratch": 0.5}, settings=_recipe_settings())
    cmd = [sys.executable, str(ROOT / "recipes" / "reproduce.py"), "table=2", "action=aggregate", f"records={tmp_path}",
           "budgets=[{n_demos:10,runs:3,steps:2,save_every:1},{n_demos:100,runs:1,steps:4,save_every:2}]",
           "backbones={shipped:null,scratch:null}", "~backbones.no_language", "~backbones.mae"]
    outs = []
    for _ in range(2):
        subprocess.run(cmd, check=True, cwd=ROOT, capture_output=True, text=True)
        outs.append({p.name: p.read_bytes() for p in (tmp_path / "table2").iterdir() if p.is_file()})
    assert outs[0] == outs[1] and {"results.json", "table.md", "table2_10demos.png"} <= set(outs[0])
    status = subprocess.run(cmd[:3] + ["action=status"] + cmd[4:], check=True, cwd=ROOT, capture_output=True, text=True)
    assert "8 done" in status.stdout and "0 left" in status.stdout


@pytest.mark.slow
def test_one_tiny_table2_cell_on_the_real_harness(tmp_path):
    """One scratch cell of table 2 end to end (1 demonstration per training task, 2 steps, one val and
    one test episode per task): a record with every task's test episode, read back instead of rerun."""
    from lavaman_rl.data.collect import collect_oracle_demos

    tgt = reproduce.target("2")
    for task in tgt.train_tasks:
        collect_oracle_demos(task, "train", 1, tmp_path / "demos" / task, progress=False)
    model = {"preset": "tiny", "image_size": [160, 80], "overrides": {"goal_residual": True}}
    kw = dict(records=tmp_path / "records", work=tmp_path / "work", demos_root=tmp_path / "demos",
              train={"batch_size": 2, "warmup_steps": 1, "augment": False, "amp": "fp32", "map_stride": 2},
              model=model, n_val=1, n_test=1, threads=1)
    cell = reproduce.TableCell("2", "scratch", None, 1, 0, 2, 1)
    rec = reproduce.run_cell(cell, **kw)
    assert set(rec["test"]) == set(tgt.tasks) and all(len(t["episodes"]) == 1 for t in rec["test"].values())
    assert set(rec["demos"]) == set(tgt.train_tasks) and rec["checkpoint"] in rec["val"]["scores"]
    assert rec["train"]["map_stride"] == 2 and rec["train"]["seed"] == 0
    assert reproduce.run_cell(cell, **kw) == rec

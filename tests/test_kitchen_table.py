"""Table 3(b) as committed per-cell records (``lavaman_rl.studies.kitchen_table``): val and test seeds
away from every demonstration, a summary that separates a better row and pairs runs, records checked
against the study's settings, and one real tiny cell through the recipe."""

import json
from dataclasses import asdict
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lavaman_rl.data.kitchen_demos import demo_seed
from lavaman_rl.envs.kitchen import TASKS
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies import kitchen_table as kt

ROOT = Path(__file__).resolve().parents[1]
BC = {"steps": 20, "eval_every": 10}
PROTOCOL = {"per_task": 2, "n_val": 2, "n_test": 3, "pool": "mean", "scratch_like": "tiny-tabletop"}


def test_val_and_test_seeds_are_no_demonstration_seeds():
    demo = {demo_seed(t, i, s) for t in TASKS for i in range(4 * 25) for s in (0,)}  # 4 attempts per demo (default)
    val = set(range(kt.KITCHEN_VAL_SEED, kt.KITCHEN_VAL_SEED + 1000))
    test = set(range(kt.KITCHEN_TEST_SEED, kt.KITCHEN_TEST_SEED + 1000))
    assert not demo & val and not demo & test and not val & test
    assert max(demo) < 50_000 <= kt.KITCHEN_VAL_SEED


def test_cells_are_seed_major_and_names_are_checked():
    cells = kt.cells({"shipped": "tiny-tabletop", "scratch": None}, ["turn_knob", "slide_door"], ["left_cap"], 2)
    assert [c.name for c in cells[:4]] == ["shipped/left_cap/seed0/turn_knob", "shipped/left_cap/seed0/slide_door",
                                           "scratch/left_cap/seed0/turn_knob", "scratch/left_cap/seed0/slide_door"]
    assert {c.seed for c in cells[:4]} == {0} and len(cells) == 8
    with pytest.raises(ValueError, match="kitchen.tasks.*'open_oven'"):
        kt.cells({"scratch": None}, ["open_oven"], ["left_cap"], 1)
    with pytest.raises(ValueError, match="kitchen.views.*'top'"):
        kt.cells({"scratch": None}, ["turn_knob"], ["top"], 1)


def _record(records, cell, successes):
    rec = {"version": 1, "cell": {"backbone": cell.backbone, "init": cell.init, "view": cell.view, "seed": cell.seed,
                                  "task": cell.task},
           "init_sha256": None, "bc": asdict(kt._bc_config(BC)), "protocol": PROTOCOL,
           "test": [{"seed": kt.KITCHEN_TEST_SEED + i, "success": int(s)} for i, s in enumerate(successes)],
           "wall_s": {"features": 1.0, "train_and_val": 2.0, "test": 3.0}}
    write_json(rec, kt.record_path(records, cell))


def test_summary_separates_a_better_row_and_pairs_the_runs(tmp_path):
    rng = np.random.default_rng(0)
    cells = kt.cells({"good": None, "scratch": None}, ["turn_knob", "open_door"], ["left_cap", "right_cap"], 3)
    for c in cells:
        _record(tmp_path, c, rng.random(40) < (0.85 if c.backbone == "good" else 0.35))
    res = kt.summarise(cells, tmp_path, "scratch", BC, PROTOCOL)
    good, base = res["rows"]["good"], res["rows"]["scratch"]
    assert good["n_runs"] == 6 and good["n_episodes"] == [40, 40]  # runs = views × seeds
    assert good["runs"][0] == "left_cap/seed0" and good["interval"][0] > base["interval"][1]
    d = res["differences"]["good-scratch"]
    assert len(d["runs"]) == 6 and d["interval"][0] > 0 and d["p_improvement"] == 1.0
    assert all(d["per_task"][t]["delta"] > 0 for t in res["tasks"])
    md = kt.markdown(res)
    assert "| good | 6 |" in md and "Turn knob" in md and "paper: LaVA-Man" in md
    # a run missing one task leaves that row's run out; the difference keeps the runs both rows have
    kt.record_path(tmp_path, cells[-1]).unlink()
    res = kt.summarise(cells, tmp_path, "scratch", BC, PROTOCOL)
    assert res["rows"]["scratch"]["n_runs"] == 5 and res["rows"]["good"]["n_runs"] == 6
    assert len(res["differences"]["good-scratch"]["runs"]) == 5 and res["status"] == {"done": len(cells) - 1, "left": 1}


def test_a_record_of_other_settings_is_refused(tmp_path):
    cell = kt.KitchenCell("scratch", None, "left_cap", 0, "turn_knob")
    _record(tmp_path, cell, [1, 0])
    assert kt.read_record(tmp_path, cell, BC, PROTOCOL) is not None
    with pytest.raises(ValueError, match="other protocol settings.*n_test"):
        kt.read_record(tmp_path, cell, BC, {**PROTOCOL, "n_test": 50})
    with pytest.raises(ValueError, match="other bc settings.*steps"):
        kt.read_record(tmp_path, cell, {**BC, "steps": 21}, PROTOCOL)


@pytest.mark.slow
def test_one_tiny_cell_through_the_recipe(tmp_path):
    """Two demonstrations, 20 BC steps with val at 10 and 20, three test rollouts: a record with every
    test episode, the chosen step one of the val steps, read back instead of rerun; then status."""
    common = [sys.executable, str(ROOT / "recipes" / "reproduce.py"), "table=3b", f"records={tmp_path / 'records'}",
              f"work={tmp_path / 'work'}", "kitchen.tasks=[flip_switch]", "kitchen.seeds=1", "kitchen.views=[left_cap]",
              "kitchen.demos.per_task=2", "kitchen.bc.steps=20", "kitchen.bc.eval_every=10", "kitchen.n_val=2",
              "kitchen.n_test=3", "workers=1", "threads=2"]
    run = subprocess.run(common + ["only=['shipped/*']"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    path = tmp_path / "records" / "table3b" / "shipped" / "left_cap" / "seed0" / "flip_switch.json"
    rec = json.loads(path.read_text())
    assert [v["step"] for v in rec["val"]] == [10, 20] and rec["checkpoint"] in (10, 20)
    assert [e["seed"] for e in rec["test"]] == [kt.KITCHEN_TEST_SEED + i for i in range(3)]
    assert rec["score"] == pytest.approx(100 * np.mean([e["success"] for e in rec["test"]]))
    assert len(rec["demo_seeds"]) == 2 and rec["init_sha256"] is not None
    status = subprocess.run(common + ["action=status"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert status.returncode == 0, status.stderr[-3000:]
    assert "done  table 3b shipped/left_cap/seed0/flip_switch" in status.stdout
    assert "left  table 3b scratch/left_cap/seed0/flip_switch" in status.stdout

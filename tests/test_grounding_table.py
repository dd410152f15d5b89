"""Table 3(a) as committed per-cell records (``lavaman_rl.studies.grounding_table``): a real tiny cell,
the text-only row's grey images, the summary separating a better row, and records checked against
the study's settings."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from lavaman_rl import keys
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies import grounding_table as gt

ROOT = Path(__file__).resolve().parents[1]
DATA = {"train_scenes": 3, "eval_scenes": 3, "per_scene": 2, "object_split": "train", "scratch_like": "tiny-tabletop"}
TRAIN = {"head": "token", "steps": 6, "batch_size": 4, "log_every": 3}  # the head of the config's Table 3a


def test_cells_add_a_text_only_row_with_the_named_weights():
    cells = gt.cells({"shipped": "tiny-tabletop", "scratch": None}, 2, text_only="shipped")
    assert [c.name for c in cells] == ["shipped/seed0", "scratch/seed0", "text_only/seed0",
                                       "shipped/seed1", "scratch/seed1", "text_only/seed1"]
    assert cells[2].init == "tiny-tabletop" and cells[2].text_only and not cells[0].text_only
    with pytest.raises(ValueError, match="text_only: 'nope'"):
        gt.cells({"scratch": None}, 1, text_only="nope")


def test_grey_images_keep_everything_but_the_image():
    class Two(torch.utils.data.Dataset):
        def __len__(self):
            return 2

        def __getitem__(self, i):
            from tensordict import TensorDict
            return TensorDict({keys.OBS_IMAGE: torch.randint(0, 256, (3, 4, 5), dtype=torch.uint8),
                               keys.GROUNDING_BOX: torch.tensor([0.1, 0.2, 0.3, 0.4]) + i}, [])

    grey = gt.GreyImages(Two())
    assert len(grey) == 2
    assert torch.equal(grey[1].get(keys.OBS_IMAGE), torch.full((3, 4, 5), 128, dtype=torch.uint8))
    assert torch.equal(grey[1].get(keys.GROUNDING_BOX), torch.tensor([1.1, 1.2, 1.3, 1.4]))


def _record(records, cell, hits, clutter):
    rec = {"version": 1, "cell": {"backbone": cell.backbone, "init": cell.init, "seed": cell.seed,
                                  "text_only": cell.text_only},
           "init_sha256": None, "train": gt._train_config(TRAIN), "data": DATA,
           "expressions": [{"clutter": c, "iou": float(h), "hit": bool(h)} for h, c in zip(hits, clutter)]}
    write_json(rec, gt.record_path(records, cell))


def test_summary_separates_a_better_row_and_pairs_the_difference(tmp_path):
    rng = np.random.default_rng(0)
    clutter = [i % 3 for i in range(60)]
    cells = gt.cells({"good": None, "scratch": None}, 3)
    for c in cells:
        p = 0.9 if c.backbone == "good" else 0.4
        _record(tmp_path, c, rng.random(60) < p, clutter)
    res = gt.summarise(cells, tmp_path, "scratch", TRAIN, DATA)
    good, base = res["rows"]["good"], res["rows"]["scratch"]
    assert good["n_runs"] == 3 and good["n_episodes"] == [20, 20, 20]  # expressions per clutter level
    assert good["interval"][0] > base["interval"][1]  # the Total's intervals separate
    d = res["differences"]["good-scratch"]
    assert d["interval"][0] > 0 and d["p_improvement"] == 1.0
    assert all(good["per_task"][lvl]["mean"] > base["per_task"][lvl]["mean"] for lvl in ("Minimum", "Medium", "Maximum"))
    md = gt.markdown(res)
    assert "| good | 3 |" in md and "paper: LaVA-Man" in md
    # a row missing a seed has one run fewer, the difference is over the seeds both have, the seed counts as left
    gt.record_path(tmp_path, cells[-1]).unlink()
    res = gt.summarise(cells, tmp_path, "scratch", TRAIN, DATA)
    assert res["rows"]["scratch"]["runs"] == [0, 1] and res["differences"]["good-scratch"]["runs"] == [0, 1]
    assert res["status"] == {"done": 5, "left": 1}


def test_a_record_of_other_settings_is_refused(tmp_path):
    cell = gt.GroundingCell("scratch", None, 0)
    _record(tmp_path, cell, [True, False], [0, 1])
    assert gt.read_record(tmp_path, cell, TRAIN, DATA) is not None
    with pytest.raises(ValueError, match="other data settings.*train_scenes"):
        gt.read_record(tmp_path, cell, TRAIN, {**DATA, "train_scenes": 30})
    with pytest.raises(ValueError, match="other train settings.*steps"):
        gt.read_record(tmp_path, cell, {**TRAIN, "steps": 7}, DATA)


def test_one_tiny_cell_on_the_real_pipeline_and_the_recipe(tmp_path):
    """A shipped-weights cell end to end (3 + 3 rendered scenes, 6 head steps): a record with every
    evaluation expression, read back instead of rerun; then the recipe's status and aggregate on it."""
    cell = gt.GroundingCell("shipped", "tiny-tabletop", 0)
    kw = dict(records=tmp_path / "records", work=tmp_path / "work", train=TRAIN, data=DATA, workers=1)
    rec = gt.run_cell(cell, **kw)
    n = len(rec["expressions"])
    assert n == 3 * 2 and rec["accuracy"]["Total"]["n"] == n
    assert rec["init_sha256"] is not None and {e["clutter"] for e in rec["expressions"]} <= {0, 1, 2}
    assert all(e["hit"] == (e["iou"] >= 0.25) for e in rec["expressions"])
    assert gt.run_cell(cell, **kw) == rec
    common = [sys.executable, str(ROOT / "recipes" / "reproduce.py"), "table=3a", f"records={tmp_path / 'records'}",
              "~backbones.no_language", "~backbones.mae",  # scratch (null) stays: its cell is left undone
              "grounding.seeds=1", "grounding.text_only=null",
              "grounding.data.train_scenes=3", "grounding.data.eval_scenes=3", "grounding.data.per_scene=2",
              "grounding.train.steps=6", "grounding.train.batch_size=4", "grounding.train.log_every=3"]
    status = subprocess.run(common + ["action=status"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert status.returncode == 0, status.stderr
    assert "done  table 3a shipped/seed0" in status.stdout and "left  table 3a scratch/seed0" in status.stdout
    assert "1 done (" in status.stdout and "1 left" in status.stdout
    agg = subprocess.run(common + ["action=aggregate"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert agg.returncode == 0, agg.stderr
    res = json.loads((tmp_path / "records" / "table3a" / "results.json").read_text())
    assert res["rows"]["shipped"]["mean"] == pytest.approx(100 * rec["accuracy"]["Total"]["acc"])

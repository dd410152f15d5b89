"""Fig. 6 as a reproduce target (``lavaman_rl.studies.fig6_table``): the kept checkpoint is the lowest
held-out loss, a pretraining cell exports its weights and is read back (and refused once its settings
or weights change), the summary pairs every variant with the base and ranks the better one first, and
``table=fig6`` reports a half-finished target from the committed lift-study records; (slow) one tiny
pretraining cell and its fine-tuning cell through the recipe."""

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from conftest import write_square_pairs
from lavaman_rl.studies import ablations, fig6_table
from lavaman_rl.studies.ablations import BASE, OOPP_SOURCE
from lavaman_rl.studies.replicates import Replicate

ROOT = Path(__file__).resolve().parents[1]
RECIPES = ROOT / "recipes"
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
TINY_PRETRAIN = ["pretrain.steps=4", "pretrain.batch_size=4", "pretrain.warmup_steps=1", "pretrain.eval_every=2",
                 "pretrain.viz_every=2", "pretrain.save_every=2", "pretrain.log_every=1", "pretrain.eval_batches=1"]


def _pretrain_config(overrides=()):
    with initialize_config_dir(config_dir=str(RECIPES / "config"), version_base=None):
        cfg = compose("pretrain_goal_image", overrides=[*TINY_PRETRAIN, *overrides])
    return OmegaConf.to_object(cfg.pretrain)


def _fake_run(run_dir: Path, losses: dict[int, float], saved: list[int]) -> None:
    (run_dir / "checkpoints").mkdir(parents=True)
    with open(run_dir / "metrics.jsonl", "w") as f:
        for s, v in losses.items():
            f.write(json.dumps({"step": s, "loss": 1.0}) + "\n" + json.dumps({"step": s, "heldout_loss": v}) + "\n")
    for s in saved:
        d = run_dir / "checkpoints" / f"step_{s:08d}"
        d.mkdir()
        (d / "train_state.pt").write_bytes(b"x")


def test_the_kept_checkpoint_is_the_lowest_heldout_loss_up_to_end_at(tmp_path):
    _fake_run(tmp_path / "a", {2: 0.5, 4: 0.3, 6: 0.1}, [2, 4, 6])
    step, losses = fig6_table.lowest_heldout_checkpoint(tmp_path / "a", end_at=4)
    assert step == 4 and losses == {2: 0.5, 4: 0.3}  # step 6 lies past the end of the schedule's use
    _fake_run(tmp_path / "b", {2: 0.5, 4: 0.3}, [2])  # the best step's checkpoint was not kept
    assert fig6_table.lowest_heldout_checkpoint(tmp_path / "b", end_at=4)[0] == 2
    _fake_run(tmp_path / "c", {2: 0.3, 4: 0.3}, [2, 4])  # ties: the later
    assert fig6_table.lowest_heldout_checkpoint(tmp_path / "c", end_at=4)[0] == 4
    _fake_run(tmp_path / "d", {}, [2])
    with pytest.raises(RuntimeError, match="no checkpoint up to step 4"):
        fig6_table.lowest_heldout_checkpoint(tmp_path / "d", end_at=4)


def test_a_pretraining_cell_exports_its_lowest_loss_weights_scores_them_and_is_read_back(tmp_path, one_thread):
    write_square_pairs(tmp_path / "pairs", 16, 0)
    write_square_pairs(tmp_path / "heldout", 4, 1)
    roots = {"train": str(tmp_path / "pairs"), "heldout": str(tmp_path / "heldout")}
    records, work = str(tmp_path / "records"), str(tmp_path / "work")
    pcfg = _pretrain_config(["pretrain.fusion=false"])
    kw = dict(records=records, work=work, pcfg=pcfg, pair_roots=roots, end_at=4, pretext={"batch_size": 4},
              generate={"train": {"synthetic": 16}}, threads=1, switches={"pretrain.fusion": False})
    cell = fig6_table.PretrainCell("no_fusion")
    rec = fig6_table.run_pretrain_cell(cell, **kw)

    run_dir = tmp_path / "work" / "variants" / "no_fusion" / "pretrain"
    losses = {int(r["step"]): r["heldout_loss"] for r in map(json.loads, (run_dir / "metrics.jsonl").read_text().splitlines())
              if "heldout_loss" in r}
    assert rec["pretrain"]["checkpoint"] == min(losses, key=lambda s: (losses[s], -s))
    wdir = fig6_table.weights_dir(records, "no_fusion")
    ckpt = run_dir / "checkpoints" / f"step_{rec['pretrain']['checkpoint']:08d}" / "model.safetensors"
    assert (wdir / "model.safetensors").read_bytes() == ckpt.read_bytes()
    assert rec["weights"]["sha256"] == hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert rec["pretext"]["heldout"]["n_pairs"] == 4 and rec["pretext"]["heldout"]["mask_ratio"] == 0.95
    assert rec["data"] == {"train": {"tabletop": 8, OOPP_SOURCE: 8}, "heldout": {"tabletop": 2, OOPP_SOURCE: 2}}
    assert rec["settings"]["pretrain"]["fusion"] is False and "threads" not in rec["settings"]["pretrain"]

    # the base scores given weights without pretraining
    base = fig6_table.run_pretrain_cell(fig6_table.PretrainCell(BASE, str(wdir)), **{**kw, "pcfg": _pretrain_config()})
    assert base["pretrain"] == {} and not (tmp_path / "work" / "variants" / BASE / "pretrain").exists()
    assert base["pretext"]["heldout"]["changed_model_mse"] == pytest.approx(rec["pretext"]["heldout"]["changed_model_mse"])

    # read back, not rerun; other settings or other weights are refused
    path = fig6_table.pretrain_record_path(records, cell)
    stamp = path.stat().st_mtime_ns
    assert fig6_table.run_pretrain_cell(cell, **kw) == rec and path.stat().st_mtime_ns == stamp
    with pytest.raises(ValueError, match="end_at"):
        fig6_table.run_pretrain_cell(cell, **{**kw, "end_at": 2})
    (wdir / "model.safetensors").write_bytes(b"other weights")
    with pytest.raises(ValueError, match="holds other weights"):
        fig6_table.read_pretrain_record(records, cell)


def _ft_record(cell: Replicate, p: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    eps = [{"seed": 300 + i, "total_reward": float(rng.random() < p), "success": True} for i in range(40)]
    return {"cell": {"n_demos": cell.n_demos}, "test": {"episodes": eps}, "demos": {"seeds": [cell.run]},
            "val": {"scores": {"step_2": 50.0}}, "checkpoint": "step_2", "machine": {"cpu": "cpu", "precision": "fp32"},
            "wall_s": {"train_s": 1.0}}


def _pre_record(gain: float, mask_ratio: float = 0.95) -> dict:
    pt = {"changed_model_mse": 0.1, "changed_copy_start_mse": 0.3, "changed_gain_vs_copy_start": gain,
          "changed_gain_vs_copy_start_ci95": [gain - 0.02, gain + 0.02], "changed_gain_vs_shuffled": 0.1,
          "changed_gain_vs_shuffled_ci95": [0.05, 0.15], "loc_model": 0.5, "loc_chance": 0.05}
    return {"settings": {"pretrain": {"mask_ratio": mask_ratio}}, "switches": {}, "pretrain": {"checkpoint": 4},
            "weights": {"sha256": "x"}, "wall_s": {"pretext_s": 1.0}, "pretext": {"heldout": pt}}


def test_the_summary_pairs_each_variant_with_the_base_and_ranks_the_better_one_first(tmp_path):
    variants = ablations.fig6_variants((0.5, 0.95))
    tasks = ["put-block-in-bowl", "packing-boxes-pairs"]
    fcells = fig6_table.finetune_cells(variants, tmp_path, "tiny-tabletop", tasks, {}, 3, 10, 4, 2)
    p = {BASE: 0.6, "no_fusion": 0.9, "no_oopp": 0.3, "mask_0.5": 0.6}  # symmetric_mask: not pretrained yet
    frecs = {c: (_ft_record(c, p[fig6_table.variant_of(c)], seed=i) if fig6_table.variant_of(c) in p else None)
             for i, c in enumerate(fcells)}
    precs = {BASE: _pre_record(0.6), "no_fusion": _pre_record(0.5), "no_oopp": _pre_record(0.4),
             "symmetric_mask": None, "mask_0.5": _pre_record(0.55, 0.5)}
    res = fig6_table.summarise(variants, tasks, precs, frecs, reps=200)

    assert res["ranking"]["strategy"][0] == "no_fusion" and res["ranking"]["strategy"][-1] == "no_oopp"
    rows = {r["name"]: r for r in res["variants"]}
    assert rows["no_fusion"]["lift"]["delta_interval"][0] > 0 and rows["no_fusion"]["lift"]["p_improvement"] > 0.9
    assert rows["no_oopp"]["lift"]["delta_interval"][1] < 0 and rows["no_oopp"]["lift"]["runs"] == [0, 1, 2]
    assert rows[BASE]["lift"] is None and res["missing"] == ["symmetric_mask"]
    assert rows["no_fusion"]["finetune"]["tasks"]["put-block-in-bowl"]["n_episodes"] == 120
    md = ablations.markdown(res)
    assert "w/o asym. mask | not run" in md and "Ranked by fine-tuning average score: no_fusion" in md
    ablations.plot(res, tmp_path / "fig6.png")
    assert (tmp_path / "fig6.png").stat().st_size > 10_000


def _reproduce(*args, cwd=ROOT, timeout=600):
    return subprocess.run([sys.executable, str(RECIPES / "reproduce.py"), "table=fig6", *args], check=True,
                          capture_output=True, text=True, env=ENV, cwd=cwd, timeout=timeout)


def test_a_half_finished_fig6_reads_the_base_from_the_lift_study_records(tmp_path):
    out = _reproduce("action=status", f"records={tmp_path}").stdout
    assert "done  fig 6 10demos/shipped/put-block-in-bowl/run0" in out  # the lift study's committed record
    assert "left  fig 6 pretrain/no_fusion" in out and "left  fig 6 10demos/mask_0.9/packing-boxes-pairs/run2" in out
    assert out.strip().splitlines()[-1].startswith("12 done")
    _reproduce("action=aggregate", f"records={tmp_path}")
    res = json.loads((tmp_path / "fig6" / "results.json").read_text())
    assert res["status"]["done"] == 12 and set(res["missing"]) == {v.name for v in ablations.fig6_variants()}
    table = (tmp_path / "fig6" / "table.md").read_text()
    assert "| w/o fusion module | not run" in table and "| 0.5 | not run" in table  # a ratio's row is placed before it runs


@pytest.mark.slow
def test_one_tiny_fig6_pretraining_cell_and_its_fine_tuning_cell_through_the_recipe(tmp_path):
    write_square_pairs(tmp_path / "pairs", 16, 0)
    write_square_pairs(tmp_path / "heldout", 4, 1)
    pre = ",".join(f'"{o}"' for o in [f"data.pairs={tmp_path / 'pairs'}", f"data.heldout={tmp_path / 'heldout'}",
                                       "pretrain_preset=tiny_cpu", *TINY_PRETRAIN])
    ft = ",".join(f'"{o}"' for o in ["tasks=[put-block-in-bowl]", "runs=1", "n_demos=1", "steps=2", "save_every=1",
                                      "eval.n_val=1", "eval.n_test=2", "train.batch_size=2", "train.warmup_steps=1",
                                      f"records={tmp_path / 'lift'}"])
    args = [f"records={tmp_path / 'rec'}", f"work={tmp_path / 'work'}", "workers=1", f"fig6.pretrain_overrides=[{pre}]",
            "fig6.end_at=4", "fig6.pretext.batch_size=4", f"fig6.finetune_overrides=[{ft}]",
            "only=[pretrain/no_fusion,1demos/no_fusion/*]"]
    out = _reproduce(*args, cwd=tmp_path, timeout=1800).stdout
    rec = json.loads((tmp_path / "rec" / "fig6" / "pretrain" / "no_fusion.json").read_text())
    assert rec["settings"]["pretrain"]["fusion"] is False and rec["settings"]["end_at"] == 4
    ft_rec = json.loads((tmp_path / "rec" / "fig6" / "finetune" / "1demos" / "no_fusion" / "put-block-in-bowl" / "run0.json").read_text())
    assert ft_rec["init_sha256"] == rec["weights"]["sha256"] and len(ft_rec["test"]["episodes"]) == 2
    assert "fig 6 1demos/no_fusion/put-block-in-bowl/run0: test" in out
    status = _reproduce(*args, "action=status", cwd=tmp_path).stdout
    assert "done  fig 6 pretrain/no_fusion" in status and "done  fig 6 1demos/no_fusion/put-block-in-bowl/run0" in status

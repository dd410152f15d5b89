"""Pretraining: optimiser groups and schedule, exact resume, DDP on 2 CPU processes, Rerun read-back,
pretext evaluation schema and CLI."""

import json
import os
import socket

import pytest
import torch
import torch.multiprocessing as mp
from safetensors.torch import load_file

from lavaman_rl.data.pairs import PairWriter
from lavaman_rl.evaluate.pretext_metrics import shuffled_instructions
from lavaman_rl.core.schedules import warmup_cosine
from lavaman_rl.evaluate import pretext
from lavaman_rl.train.pretrain import PretrainConfig, no_decay, param_groups, pretrain
from lavaman_rl.viz.rerun_log import entities, scalars

COLORS = ("red", "green", "blue")


def write_bar_pairs(root, n=24, size=32, seed=0):
    """Synthetic pairs: a coloured bar moves left or right as the instruction says."""
    g = torch.Generator().manual_seed(seed)
    with PairWriter(root, shard_size=10) as w:
        for i in range(n):
            base = torch.full((3, size, size), 30, dtype=torch.uint8)
            c = int(torch.randint(0, 3, (1,), generator=g))
            x = int(torch.randint(8, size - 12, (1,), generator=g))
            d = ("left", "right")[i % 2]
            x2 = x - 6 if d == "left" else x + 6
            s, t = base.clone(), base.clone()
            s[c, 8:16, x:x + 4] = 250
            t[c, 8:16, x2:x2 + 4] = 250
            w.add(s, t, f"move the {COLORS[c]} bar {d}", "synth", pick=[x, 12, 0], place=[x2, 12, 0])


def small_cfg(**kw):
    base = dict(image_size=(32, 32), batch_size=4, steps=6, warmup_steps=2, base_lr=1e-3, log_every=1,
                eval_every=3, viz_every=3, save_every=3, amp="fp32", final_eval=False, eval_batches=1, threads=1)
    base.update(kw)
    return PretrainConfig(**base)


def losses(run):
    rows = [json.loads(l) for l in open(run / "metrics.jsonl")]
    return {r["step"]: r["loss"] for r in rows if "loss" in r}


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    root = tmp_path_factory.mktemp("pairs")
    write_bar_pairs(root)
    return root


@pytest.fixture(scope="module")
def full_run(pairs, tmp_path_factory):
    run = tmp_path_factory.mktemp("full")
    summary = pretrain(small_cfg(final_eval=True), pairs, run)
    return run, summary


def test_param_groups_and_schedule():
    from lavaman_rl.modules import make_lavaman

    m = make_lavaman("tiny", image_size=(32, 32))
    plain = {n for n, p in m.named_parameters() if p.requires_grad and no_decay(n, p)}
    assert any(n.endswith("mask_token") for n in plain)
    assert all(not n.endswith(".weight") or "norm" in n for n in plain if n.endswith(".weight"))
    assert all(p.requires_grad for g in param_groups(m, 0.05) for p in g["params"])
    groups = param_groups(m, 0.05)
    assert groups[0]["weight_decay"] == 0.05 and groups[1]["weight_decay"] == 0.0
    assert sum(len(g["params"]) for g in groups) == len(m.trainable_parameters())
    f = warmup_cosine(10, 110, 0.1)
    assert f(0) == pytest.approx(0.1) and f(9) == pytest.approx(1.0) and f(10) == pytest.approx(1.0)
    assert f(60) == pytest.approx(0.55) and f(110) == pytest.approx(0.1)


def test_run_outputs_and_rerun(full_run):
    run, summary = full_run
    assert summary["finished"] and summary["step"] == 6
    for name in ("metrics.jsonl", "summary.json", "run.json", "loss.png", "pretrain.rrd", "model/model.safetensors",
                 "pretext/results.json", "pretext/grid.png", "checkpoints/latest"):
        assert (run / name).exists(), name
    ents = entities(run / "pretrain.rrd")
    for e in ("/loss/train", "/loss/heldout", "/pairs/0/start", "/pairs/0/goal_masked", "/pairs/0/goal_pred",
              "/pairs/0/goal_true", "/pairs/0/instruction"):
        assert e in ents, (e, sorted(ents))
    curve = scalars(run / "pretrain.rrd", "/loss/train")
    assert [s for s, _ in curve] == list(range(1, 7))
    assert curve[0][1] == pytest.approx(losses(run)[1], rel=1e-6)
    for pred in ("model", "copy_start", "shuffled_instruction"):  # the final pretext metrics, as scalars
        got = scalars(run / "pretrain.rrd", f"/pretext/changed_mse/{pred}")
        assert got == [(6, pytest.approx(summary["pretext"][f"changed_{pred}_mse"]))]


def test_resume_reproduces_losses(pairs, full_run, tmp_path):
    run, _ = full_run
    part = tmp_path / "part"
    s1 = pretrain(small_cfg(stop_after=3), pairs, part)
    assert s1["step"] == 3 and not s1["finished"] and not (part / "model").exists()
    s2 = pretrain(small_cfg(), pairs, part)  # same out dir: resumes from step 3
    assert s2["finished"]
    a, b = losses(run), losses(part)
    assert sorted(b) == list(range(1, 7))
    for k in range(1, 7):
        assert b[k] == pytest.approx(a[k], rel=1e-5, abs=1e-6), (k, a, b)
    assert (part / "pretrain_resume_00000003.rrd").exists()


def test_pretext_schema_and_cli(pairs, full_run, tmp_path):
    run, summary = full_run
    res = json.loads((run / "pretext" / "results.json").read_text())
    for k in ("model_mse", "copy_start_mse", "shuffled_instruction_mse", "n_pairs", "mask_ratio"):
        assert k in res
    assert res["n_pairs"] >= 1 and res["shuffled_same_text"] < res["n_pairs"]
    out = pretext.main([f"ckpt={run}", f"data={pairs}", f"out={tmp_path / 'ev'}", "amp=fp32"])
    assert out["n_pairs"] == res["n_pairs"] and out["model_mse"] == pytest.approx(res["model_mse"], rel=1e-4)
    assert (tmp_path / "ev" / "grid.png").is_file()
    assert shuffled_instructions(["a", "b", "c"], 0) != ["a", "b", "c"]


def test_bf16_and_fp32_losses_agree(pairs, full_run, tmp_path):
    run, _ = full_run
    pretrain(small_cfg(amp="bf16", steps=4), pairs, tmp_path / "bf16")
    a, b = losses(run), losses(tmp_path / "bf16")
    for k in range(1, 5):
        assert b[k] == pytest.approx(a[k], rel=0.03), (k, a[k], b[k])


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ddp_worker(rank, world, port, pairs, out):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    pretrain(small_cfg(batch_size=2, steps=3, save_every=3, device="cpu"), pairs, out)


def test_ddp_two_processes(pairs, tmp_path):
    out = tmp_path / "ddp"
    mp.spawn(_ddp_worker, args=(2, _free_port(), str(pairs), str(out)), nprocs=2, join=True)
    run = json.loads((out / "run.json").read_text())
    assert run["world_size"] == 2 and run["lr"] == pytest.approx(1e-3 * 4 / 256)
    assert sorted(losses(out)) == [1, 2, 3]  # rank 0 logs
    w0 = load_file(str(out / "checkpoints" / "step_00000003" / "model.safetensors"))
    w1 = load_file(str(out / "checkpoints" / "rank1" / "step_00000003" / "model.safetensors"))
    assert w0.keys() == w1.keys()
    for k in w0:  # gradients were averaged: both ranks hold the same weights
        assert torch.equal(w0[k], w1[k]), k


def test_sim_pairs_resumable(tmp_path):
    from lavaman_rl.data.pairs import PairDataset
    from lavaman_rl.data.sim_pairs import generate_sim_pairs

    rep = generate_sim_pairs(tmp_path / "pairs", tmp_path / "demos", {"put-block-in-bowl": 2})
    n = rep["put-block-in-bowl"]["new_pairs"]
    record = json.loads((tmp_path / "pairs" / "seeds.json").read_text())  # which seeds the root holds
    assert record["purpose"] == "pretrain" and record["tasks"]["put-block-in-bowl"]["spans"] == [[1_000_000, 1_000_001]]
    ds = PairDataset(tmp_path / "pairs")
    assert n >= 2 and len(ds) == n and ds.summary() == {"tabletop": n}
    x = ds[0]
    assert x["observation", "image"].shape == (3, 320, 160) and bool(x["has_pick"])
    assert "bowl" in ds.instruction(0)
    again = generate_sim_pairs(tmp_path / "pairs", tmp_path / "demos", {"put-block-in-bowl": 2})
    assert again["put-block-in-bowl"]["new_pairs"] == 0 and len(PairDataset(tmp_path / "pairs")) == n


def test_recipe_config_maps_to_pretrain_config():
    import importlib.util
    from pathlib import Path

    from hydra import compose, initialize_config_dir

    rdir = Path(__file__).resolve().parents[1] / "recipes"
    spec = importlib.util.spec_from_file_location("pretrain_goal_image", rdir / "pretrain_goal_image.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    cdir = str(rdir / "config")
    with initialize_config_dir(config_dir=cdir, version_base=None):
        cfg = compose("pretrain_goal_image", overrides=["pretrain.fusion=false", "pretrain.asymmetric_mask=false"])
        ref = compose("pretrain_goal_image", overrides=["pretrain_preset=ref"])
    p = recipe.pretrain_config(cfg)
    assert p.preset == "tiny" and p.image_size == (160, 80) and p.model_overrides == {"goal_residual": True} and p.steps == 3000
    assert not p.fusion and not p.asymmetric_mask and p.mask_ratio == 0.95 and p.betas == (0.9, 0.95)
    assert recipe.pretrain_config(ref).preset == "ref" and recipe.pretrain_config(ref).image_size == (224, 224)


def test_mae_inputs_hide_the_same_patches_of_one_image_per_sample():
    from lavaman_rl.train.pretrain import mae_inputs

    start = torch.zeros(64, 3, 32, 32, dtype=torch.uint8)
    goal = torch.full((64, 3, 32, 32), 255, dtype=torch.uint8)
    a, b, texts, hidden = mae_inputs(start, goal, 0.75, 8, torch.Generator().manual_seed(0))
    assert a is b and texts == [""] * 64 and hidden.shape == (64, 16) and bool((hidden.sum(1) == 12).all())
    picked_goal = a.flatten(1).float().mean(1) == 255
    assert 10 < int(picked_goal.sum()) < 54  # each image is its pair's start or goal, both occur
    assert bool(((a.flatten(1) == 0).all(1) | picked_goal).all())
    again = mae_inputs(start, goal, 0.75, 8, torch.Generator().manual_seed(0))
    assert torch.equal(again[0], a) and torch.equal(again[3], hidden)


def test_mae_prediction_ignores_the_hidden_patches_and_its_loss_falls(pairs, tmp_path):
    """The masked autoencoder rebuilds an image from its visible patches only: changing the pixels of
    hidden patches leaves the prediction unchanged, changing a visible one does not; and on the bar
    pairs its training loss falls."""
    from lavaman_rl.data.pairs import make_batch
    from lavaman_rl import keys
    from lavaman_rl.train.pretrain import build_model, mae_inputs

    cfg = small_cfg(pretext="mae", language=False, mask_ratio=0.75)
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    x = torch.randint(0, 256, (2, 3, 32, 32), dtype=torch.uint8)
    _, _, texts, hidden = mae_inputs(x, x, 0.75, model.config.patch_size, torch.Generator().manual_seed(1))

    def predict(img):
        td = make_batch(img, img, texts, hidden)
        td.set(keys.START_HIDDEN, hidden)
        with torch.no_grad():
            return model(td).get(keys.GOAL_PATCH_PRED)

    p = model.config.patch_size
    grid_w = 32 // p
    h_idx, v_idx = int(hidden[0].nonzero()[0]), int((~hidden[0]).nonzero()[0])
    changed_hidden, changed_visible = x.clone(), x.clone()
    for img, idx in ((changed_hidden, h_idx), (changed_visible, v_idx)):
        r, c = divmod(idx, grid_w)
        img[0, :, r * p:(r + 1) * p, c * p:(c + 1) * p] = 255 - img[0, :, r * p:(r + 1) * p, c * p:(c + 1) * p]
    base = predict(x)
    assert torch.allclose(predict(changed_hidden), base, atol=1e-6)
    assert not torch.allclose(predict(changed_visible)[0], base[0], atol=1e-4)

    summary = pretrain(small_cfg(pretext="mae", language=False, mask_ratio=0.75, steps=40, eval_every=40,
                                 viz_every=40, save_every=40, base_lr=3e-3), pairs, tmp_path / "mae")
    ls = losses(tmp_path / "mae")
    assert summary["finished"] and sum(ls[k] for k in range(31, 41)) < 0.85 * sum(ls[k] for k in range(1, 11))


def test_mae_config_refuses_what_would_leak_or_read_language():
    with pytest.raises(ValueError, match="pretext: expected one of"):
        small_cfg(pretext="bert")
    with pytest.raises(ValueError, match="language=False"):
        small_cfg(pretext="mae")
    with pytest.raises(ValueError, match="goal_residual"):
        small_cfg(pretext="mae", language=False, model_overrides={"goal_residual": True})

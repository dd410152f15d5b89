"""One checkpoint module for every trainer (lavaman_rl.core.checkpoint): fine-tuning writes the same
``train_state.pt`` layout as pretraining, an interrupted fine-tuning run resumes to the same weights
and losses as an uninterrupted one, and checkpoints of the earlier fine-tuning layout still resume."""

import shutil

import pytest
import torch

from lavaman_rl.core.checkpoint import LEGACY_STATE, STATE, list_checkpoints, save_checkpoint


@pytest.fixture(scope="module")
def demos(tmp_path_factory, one_thread):
    from lavaman_rl.data.collect import collect_oracle_demos
    from lavaman_rl.data.affordance_samples import AffordanceDemos

    store = collect_oracle_demos("put-block-in-bowl", "train", 1, tmp_path_factory.mktemp("demos"), progress=False)
    return AffordanceDemos([store])


def _finetune(demos, out, steps=4):
    from lavaman_rl.core.metrics_log import read_metrics
    from lavaman_rl.train.affordance import FinetuneConfig, build_model, finetune

    torch.manual_seed(0)
    model = build_model(None, "tiny", image_size=(160, 80))
    cfg = FinetuneConfig(steps=steps, batch_size=2, save_every=2, log_every=1, warmup_steps=1, amp="fp32")
    finetune(model, demos, cfg, out, progress=False)
    return {k: v.clone() for k, v in model.state_dict().items()}, [r["loss"] for r in read_metrics(out)]


@pytest.fixture(scope="module")
def uninterrupted(demos, tmp_path_factory):
    out = tmp_path_factory.mktemp("full")
    weights, losses = _finetune(demos, out)
    return out, weights, losses


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def _interrupted_copy(run, tmp_path):
    """The run as if it had been killed after its step-2 checkpoint."""
    out = tmp_path / "run"
    shutil.copytree(run, out)
    shutil.rmtree(out / "checkpoints" / "step_000004")
    return out


def test_finetuning_checkpoints_have_the_pretraining_train_state(uninterrupted):
    out, _, losses = uninterrupted
    ckpts = list_checkpoints(out / "checkpoints")
    assert [c.name for c in ckpts] == ["step_000002", "step_000004"] and len(losses) == 4
    state = torch.load(ckpts[-1] / STATE, weights_only=False)
    assert set(state) == {"step", "optimizer", "scheduler", "rng", "extra"} and state["step"] == 4
    assert set(state["rng"]) >= {"python", "numpy", "torch", "generators"} and "sample" in state["rng"]["generators"]
    assert state["extra"]["config"]["steps"] == 4
    assert (out / "checkpoints" / "latest").read_text().strip() == "step_000004"


def test_interrupted_finetuning_resumes_to_the_same_weights(demos, uninterrupted, tmp_path):
    run, weights, losses = uninterrupted
    out = _interrupted_copy(run, tmp_path)
    resumed, resumed_losses = _finetune(demos, out)
    assert resumed_losses == losses  # steps 3-4 retrained from the step-2 state, metrics truncated and rewritten
    assert _same(resumed, weights)


def test_a_checkpoint_of_the_earlier_layout_resumes_the_same(demos, uninterrupted, tmp_path):
    run, weights, losses = uninterrupted
    out = _interrupted_copy(run, tmp_path)
    ckpt = out / "checkpoints" / "step_000002"
    st = torch.load(ckpt / STATE, weights_only=False)
    torch.save({"step": st["step"], "optimizer": st["optimizer"], "torch_rng": st["rng"]["torch"],
                "gen_rng": st["rng"]["generators"]["sample"], "py_rng": st["rng"]["python"],
                "np_rng": st["rng"]["numpy"], "config": st["extra"]["config"]}, ckpt / LEGACY_STATE)
    (ckpt / STATE).unlink()
    assert list_checkpoints(out / "checkpoints") == [ckpt]
    resumed, resumed_losses = _finetune(demos, out)
    assert resumed_losses == losses and _same(resumed, weights)


def test_keep_bounds_the_checkpoints_and_skips_incomplete_ones(tmp_path):
    model = torch.nn.Linear(2, 2)
    for step in (1, 2, 3):
        save_checkpoint(tmp_path, step, model, keep=2)
    (tmp_path / "step_00000009").mkdir()  # a directory without a train state is no checkpoint
    assert [c.name for c in list_checkpoints(tmp_path)] == ["step_00000002", "step_00000003"]

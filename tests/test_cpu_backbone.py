"""One CPU backbone shape: the default pretraining output fine-tunes under the default fine-tuning config."""

import importlib.util
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from lavaman_rl.modules import load_lavaman, make_lavaman, save_lavaman
from lavaman_rl.modules.heads.affordance import load_affordance, native_cell_size
from lavaman_rl.core.checkpoint import list_checkpoints
from lavaman_rl.core.metrics_log import read_metrics
from lavaman_rl.data.affordance_samples import AffordanceDemos
from lavaman_rl.train.affordance import FinetuneConfig, build_model, finetune

torch.set_num_threads(1)
RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def _recipe(name: str):
    spec = importlib.util.spec_from_file_location(name, RECIPES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _shape(sd: dict) -> dict:
    return {k: tuple(v.shape) for k, v in sd.items()}


def test_native_cell_size_puts_the_backbone_at_its_own_resolution():
    cfg = lambda size, patch: make_lavaman("tiny", image_size=size, patch_size=patch).config  # noqa: E731
    assert native_cell_size(cfg((160, 80), 16)) == 32  # the CPU backbone: 10x5 tokens over the 320x160 map
    assert native_cell_size(cfg((160, 80), 8)) == 16
    assert native_cell_size(cfg((320, 160), 16)) == 16
    assert native_cell_size(cfg((224, 224), 16)) == 16  # other aspect: the full map, position grid interpolated


def test_default_finetune_config_fine_tunes_the_default_pretraining_output(tmp_path):
    from lavaman_rl.data.collect import collect_oracle_demos

    with initialize_config_dir(config_dir=str(RECIPES / "config"), version_base=None):
        pre_cfg = compose("pretrain_goal_image")
        ft_cfg = compose("finetune_tabletop", overrides=["train.steps=3", "train.batch_size=2", "train.save_every=3",
                                                          "train.log_every=1", "train.warmup_steps=1"])
    p = _recipe("pretrain_goal_image").pretrain_config(pre_cfg)
    assert (p.preset, p.image_size, p.model_overrides) == ("tiny", (160, 80), {"goal_residual": True})
    m = ft_cfg.model
    assert (m.preset, tuple(m.image_size), OmegaConf.to_container(m.overrides)) == (p.preset, p.image_size, p.model_overrides)

    # the default pretraining output (the shape pretraining builds, written as it writes its model)
    pretrained = make_lavaman(p.preset, image_size=p.image_size, **p.model_overrides)
    assert pretrained.config.patch_size == 16 and pretrained.config.goal_residual
    save_lavaman(pretrained, tmp_path / "pretrain" / "model")
    init = tmp_path / "pretrain" / "model"

    train = FinetuneConfig(**OmegaConf.to_container(ft_cfg.train))
    scratch = build_model(None, m.preset, m.text_encoder, tuple(m.image_size),
                          model_overrides=OmegaConf.to_container(m.overrides), place_head=train.place_head)
    model = build_model(str(init), place_head=train.place_head)
    assert _shape(scratch.state_dict()) == _shape(model.state_dict())  # the same network, weight for weight
    assert model.backbone_size == scratch.backbone_size == (160, 80)  # the size it was pretrained at

    store = collect_oracle_demos("put-block-in-bowl", "train", 1, tmp_path / "demos", progress=False)
    finetune(model, AffordanceDemos([store]), train, tmp_path / "ft", progress=False)
    metrics = read_metrics(tmp_path / "ft")
    assert [r["step"] for r in metrics] == [1, 2, 3] and all(r["loss"] == r["loss"] for r in metrics)
    tuned = load_affordance(list_checkpoints(tmp_path / "ft" / "checkpoints")[-1])
    assert tuned.backbone.config == load_lavaman(init).config
    before = load_lavaman(init).state_dict()
    moved = [k for k, v in tuned.backbone.state_dict().items() if not torch.equal(v, before[k])]
    assert moved  # the pretrained backbone itself was fine-tuned, not replaced or frozen

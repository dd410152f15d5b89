"""Affordance fine-tuning on tabletop demonstrations (paper: Ravens / OOPP fine-tuning, appendix
"Affordance head").

Each demonstration step gives an observation (RGB + height), an instruction and the oracle's pick and
place poses; the labels are one-hot ``(u, v)`` for the pick and ``(θ, u, v)`` for the place (θ = the
10° bin of ``place_yaw - pick_yaw``). The loss is the cross-entropy of the pick logits over ``H·W`` plus
that of the place logits over ``R·H·W`` (the expanded map or CLIPort's transport, ``place_head``); the
place map is conditioned on the demonstrated pick (teacher forcing). Batches hold several samples
(CLIPort trains with batch 1), drawn across all tasks given (multi-task), each with a random SE(2)
transform applied to image, height and labels alike.

The goal image that the affordance head receives is the backbone's own prediction (goal fully
masked). The affordance loss alone gives the decoder and goal head no reason to keep predicting a goal,
so two options keep that prediction meaningful: ``goal_loss > 0`` adds the pretext loss (the backbone's
masked-goal MSE, ``LavaMan.loss``) on each sampled step's (observation, next observation, instruction),
the next observation transformed with the same SE(2) augmentation, weighted by ``goal_loss``;
``freeze_goal=True`` keeps the pretrained decoder and goal-image head frozen.
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from tensordict import TensorDict
from tqdm import tqdm

from lavaman_rl import keys
from lavaman_rl.core.checkpoint import list_checkpoints, load_train_state, save_checkpoint
from lavaman_rl.core.metrics_log import MetricsLog
from lavaman_rl.core.device import resolve_device, to_device
from lavaman_rl.core.precision import autocast_dtype
from lavaman_rl.core.sampling import uniform_buffer
from lavaman_rl.core.schedules import warmup_cosine
from lavaman_rl.images import resize_uint8
from lavaman_rl.modules import load_lavaman, make_lavaman
from lavaman_rl.modules.zoo import check_backbone_source
from lavaman_rl.modules.heads.affordance import (
    PLACE_HEADS,
    LavaManAffordance,
    load_affordance,
    make_affordance_model,
    save_affordance,
)
from lavaman_rl.train.augment import augment_batch

if TYPE_CHECKING:
    from lavaman_rl.data.affordance_samples import AffordanceDemos


__all__ = [
    "FinetuneConfig",
    "build_model",
    "affordance_loss",
    "goal_image_loss",
    "augment_demo_batch",
    "finetune",
]


@dataclass
class FinetuneConfig:
    """Fine-tuning settings (defaults sized for 2 CPU cores and the ``tiny`` preset); the ``train`` node
    of the fine-tuning recipes' configs (ConfigStore ``finetune/base``, :mod:`lavaman_rl.train.configs`)."""

    steps: int = 1000
    batch_size: int = 8
    lr: float = 5e-4  # head
    backbone_lr: float = 1e-4  # pretrained (or scratch) transformer
    weight_decay: float = 1e-4
    warmup_steps: int = 50
    grad_clip: float = 1.0
    augment: bool = True
    max_angle: float = math.pi
    max_shift: float = 0.1
    freeze_backbone: bool = False
    amp: str = "auto"  # "auto" (bf16 where the CPU has AVX512-BF16 / AMX, 1.5× faster there; fp32 elsewhere,
    #                    where bf16 is emulated: 11× slower on an AVX2-only CPU) | "bf16" | "fp32"
    save_every: int = 250
    keep_last: int = 0  # 0: keep every saved checkpoint (CLIPort protocol picks one on val seeds)
    log_every: int = 10
    seed: int = 0
    place_head: str = "expanded"  # "expanded" (the paper's 36-channel map) | "transport" (CLIPort's)
    map_stride: int = 1  # pixels per side of an affordance-map cell: 1 full resolution (the paper's), 2 half
    goal_loss: float = 0.0  # weight of the auxiliary pretext loss on (observation, next observation); 0: off
    freeze_goal: bool = False  # keep the backbone's decoder and goal-image head frozen
    device: str = "auto"  # "auto" (CUDA when present), "cpu", "cuda[:i]" (lavaman_rl.core.device)

    def __post_init__(self):
        if self.place_head not in PLACE_HEADS:
            raise ValueError(f"place_head: expected one of {PLACE_HEADS}, got {self.place_head!r}")
        if self.amp not in ("auto", "bf16", "fp32"):
            raise ValueError(f"amp: expected 'auto', 'bf16' or 'fp32', got {self.amp!r}")
        if self.map_stride < 1:
            raise ValueError(f"map_stride: expected a positive integer, got {self.map_stride}")
        if self.goal_loss < 0:
            raise ValueError(f"goal_loss: expected a weight >= 0, got {self.goal_loss}")

    def head_options(self) -> dict:
        """The ``AffordanceHeadConfig`` fields this config sets (``build_model(..., **cfg.head_options())``)."""
        return {"place_head": self.place_head, "map_stride": self.map_stride}


def build_model(
    init: str | None = None,
    preset: str = "tiny",
    text_encoder: str = "minilm",
    image_size: tuple[int, int] = (320, 160),
    freeze_backbone: bool = False,
    model_overrides: dict | None = None,
    **head_kwargs,
) -> LavaManAffordance:
    """Backbone from a pretraining checkpoint directory (``init``, written by ``save_lavaman``, or the name
    of shipped weights, e.g. ``"tiny-tabletop"``) or a
    random init of ``preset`` with ``image_size`` (the position-grid size) and ``model_overrides`` (e.g.
    ``{"goal_residual": True}`` with ``image_size=(160, 80)``, matching a pretraining run), plus a fresh
    affordance head (``head_kwargs``: ``AffordanceHeadConfig`` fields, e.g. ``place_head="transport"``).
    The backbone sees the observation resized to the size it was built for when the 320×160 map is an
    integer multiple of it, else the full map (``native_cell_size``)."""
    if init:
        check_backbone_source(init, "init")
        backbone = load_lavaman(init)
    else:
        backbone = make_lavaman(preset, text_encoder=text_encoder, image_size=tuple(image_size), **(model_overrides or {}))
    return make_affordance_model(backbone, freeze_backbone=freeze_backbone, **head_kwargs)


def affordance_loss(td: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
    """Cross-entropy of pick logits over the map's cells and place logits over R × the cells against the
    labels in ``td`` (pixels; a map ``s`` times smaller than ``OBS_IMAGE`` takes cell ``pixel // s``)."""
    pick = td.get(keys.AFFORD_PICK).float()
    place = td.get(keys.AFFORD_PLACE).float()
    b, r, h, w = place.shape
    stride = td.get(keys.OBS_IMAGE).shape[-2] // h
    lp, lq, rot = td.get(keys.LABEL_PICK) // stride, td.get(keys.LABEL_PLACE) // stride, td.get(keys.LABEL_ROT)
    pick_t = lp[:, 0] * w + lp[:, 1]
    place_t = rot * (h * w) + lq[:, 0] * w + lq[:, 1]
    return F.cross_entropy(pick.reshape(b, -1), pick_t), F.cross_entropy(place.reshape(b, -1), place_t)


def augment_demo_batch(td: TensorDict, max_angle: float, max_shift: float, generator: torch.Generator) -> TensorDict:
    """One random SE(2) transform per sample applied in place to ``OBS_IMAGE``, ``OBS_HEIGHT``, the pick
    and place labels and, when present, ``LABEL_GOAL_IMAGE`` (warped with the image as 6 channels)."""
    img = td.get(keys.OBS_IMAGE)
    with_goal = keys.LABEL_GOAL_IMAGE in td.keys(include_nested=True)
    if with_goal:
        img = torch.cat([img, td.get(keys.LABEL_GOAL_IMAGE)], dim=1)
    img, hgt, (pp, qp), _ = augment_batch(
        img, td.get(keys.OBS_HEIGHT), [td.get(keys.LABEL_PICK), td.get(keys.LABEL_PLACE)],
        max_angle, max_shift, generator=generator,
    )
    if with_goal:
        td.set(keys.LABEL_GOAL_IMAGE, img[:, 3:])
    td.set(keys.OBS_IMAGE, img[:, :3])
    td.set(keys.OBS_HEIGHT, hgt)
    td.set(keys.LABEL_PICK, pp)
    td.set(keys.LABEL_PLACE, qp)
    return td


def goal_image_loss(model: LavaManAffordance, td: TensorDict) -> torch.Tensor:
    """The backbone's pretext loss (masked-goal MSE, ``LavaMan.loss``) with ``OBS_IMAGE`` as the start
    and ``LABEL_GOAL_IMAGE`` as the goal, both resized to the backbone's input size."""
    size = model.backbone_size
    inp = TensorDict({keys.OBS_IMAGE: resize_uint8(td.get(keys.OBS_IMAGE), size), keys.INSTRUCTION: td.get(keys.INSTRUCTION),
                      keys.GOAL_IMAGE: resize_uint8(td.get(keys.LABEL_GOAL_IMAGE), size)}, batch_size=td.batch_size)
    return model.backbone.loss(inp)


def _optimizer(model: LavaManAffordance, cfg: FinetuneConfig) -> torch.optim.Optimizer:
    groups = [{"params": list(model.head.parameters()), "lr": cfg.lr}]
    bb = [p for p in model.backbone.parameters() if p.requires_grad]
    if bb and not cfg.freeze_backbone:
        groups.append({"params": bb, "lr": cfg.backbone_lr})
    for g in groups:
        g["base_lr"] = g["lr"]
    return torch.optim.AdamW(groups, weight_decay=cfg.weight_decay)


def _save(model, opt, step: int, out: Path, cfg: FinetuneConfig, gen: torch.Generator) -> Path:
    return save_checkpoint(out / "checkpoints", step, model, opt, generators={"sample": gen},
                           extra={"config": asdict(cfg)}, keep=cfg.keep_last if cfg.keep_last > 0 else None,
                           write_model=save_affordance, name=f"step_{step:06d}")


def finetune(
    model: LavaManAffordance,
    data: AffordanceDemos,
    cfg: FinetuneConfig,
    out_dir: str | os.PathLike,
    resume: bool = True,
    progress: bool = True,
    desc: str = "finetune",
    logger=None,
) -> LavaManAffordance:
    """Train ``model`` on ``data`` for ``cfg.steps``; checkpoints every ``cfg.save_every`` steps and at the
    end under ``out_dir/checkpoints/step_XXXXXX`` (:func:`lavaman_rl.core.checkpoint.save_checkpoint` with
    ``save_affordance``'s directory and ``train_state.pt``), metrics as JSON
    lines in ``out_dir/metrics.jsonl`` (:class:`~lavaman_rl.core.metrics_log.MetricsLog`, mirrored to ``logger``,
    a ``torchrl.record.loggers.Logger``, when given). With ``resume``, continues from the newest checkpoint (model,
    optimiser, step and RNG state) and returns immediately when it is already at ``cfg.steps``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if len(data) < 1:
        raise ValueError("data: no demonstration steps to train on")
    torch.manual_seed(cfg.seed)
    random.seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    for name, want in cfg.head_options().items():
        if getattr(model.head.cfg, name) != want:
            raise ValueError(f"cfg.{name}={want!r} but the model's head is {getattr(model.head.cfg, name)!r}; "
                             "build the model with build_model(..., **cfg.head_options())")
    if cfg.freeze_backbone and not model.freeze_backbone:
        model.freeze_backbone = True
        model.backbone.requires_grad_(False)
    if cfg.freeze_goal:
        model.backbone.decoder.requires_grad_(False)
        model.backbone.head.requires_grad_(False)
    device = resolve_device(cfg.device)
    model.to(device)
    opt = _optimizer(model, cfg)
    params = [p for g in opt.param_groups for p in g["params"]]
    lr_factor = warmup_cosine(cfg.warmup_steps, cfg.steps, 0.1)
    amp_dtype = autocast_dtype(cfg.amp, device)
    step = 0
    ckpts = list_checkpoints(out / "checkpoints") if resume else []
    if ckpts:
        last = ckpts[-1]
        model.load_state_dict(load_affordance(last).state_dict())
        step = int(load_train_state(last, opt, generators={"sample": gen})["step"])
    (out / "finetune_config.json").write_text(json.dumps(
        {**asdict(cfg), "autocast": "bf16" if amp_dtype is torch.bfloat16 else "fp32", "device_used": str(device)},
        indent=2))
    if step >= cfg.steps:
        return model
    model.train()
    with_goal = cfg.goal_loss > 0
    bar = tqdm(total=cfg.steps, initial=step, desc=desc, disable=not progress, dynamic_ncols=True)
    t0 = time.time()
    # the steps stay memory-mapped in their stores; the buffer samples their indices (from ``gen``, checkpointed)
    steps = uniform_buffer(TensorDict({"step": torch.arange(len(data))}, batch_size=[len(data)]), cfg.batch_size, gen)
    with MetricsLog(out / "metrics.jsonl", resume_step=step if ckpts else None, logger=logger) as mf:
        while step < cfg.steps:
            for g in opt.param_groups:
                g["lr"] = g["base_lr"] * lr_factor(step)
            idx = steps.sample()["step"].tolist()
            td = data.batch(idx, goal=with_goal)
            if cfg.augment:
                augment_demo_batch(td, cfg.max_angle, cfg.max_shift, gen)
            td.set(keys.AFFORD_PICK_PIX, td.get(keys.LABEL_PICK))
            td = to_device(td, device)  # augmented on the host (its generator is checkpointed), then moved
            with torch.autocast(device.type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None):
                model(td)
                l_goal = goal_image_loss(model, td).float() if with_goal else None
            l_pick, l_place = affordance_loss(td)
            loss = l_pick + l_place + (cfg.goal_loss * l_goal if with_goal else 0.0)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip if cfg.grad_clip > 0 else float("inf"))
            opt.step()
            step += 1
            bar.update(1)
            if step % cfg.log_every == 0 or step == cfg.steps:
                rec = {
                    "step": step,
                    "loss": float(loss.detach()),
                    "pick_loss": float(l_pick.detach()),
                    "place_loss": float(l_place.detach()),
                    "grad_norm": float(gnorm),
                    "lr": opt.param_groups[0]["lr"],
                    "seconds": time.time() - t0,
                }
                if with_goal:
                    rec["goal_loss"] = float(l_goal.detach())
                mf.log(rec)
                bar.set_postfix(loss=f"{rec['loss']:.3f}")
            if step % cfg.save_every == 0 or step == cfg.steps:
                _save(model, opt, step, out, cfg, gen)
    bar.close()
    return model

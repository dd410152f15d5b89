"""Referring-expression grounding on a LaVA-Man backbone (paper Table 3(a)).

The backbone is text + start encoder + fusion (``encoder_fusion``); the box head regresses the
referred object's box from the fused tokens. As in the Voltron evaluation protocol the paper uses,
the backbone is frozen by default, so its features are computed once per example and cached; with
``freeze_backbone=False`` the backbone is fine-tuned too. The head (``head``: ``pool`` or ``token``,
``lavaman_rl.modules.heads.grounding``) owns its loss (L1 + GIoU on normalised xyxy boxes; the token
head adds the cross-entropy of its token scores).
Metric: accuracy at IoU >= 0.25 per clutter level (``lavaman_rl.evaluate.grounding``).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from tensordict import TensorDict
from tqdm import tqdm

from lavaman_rl.core.metrics_log import MetricsLog
from lavaman_rl.core.sampling import uniform_buffer
from lavaman_rl.data.grounding import backbone_features, collate
from lavaman_rl.core.device import resolve_device, to_device
from lavaman_rl.modules import encoder_fusion, save_lavaman
from lavaman_rl.modules.heads.grounding import make_grounding_head, save_box_head

@dataclass
class GroundingConfig:
    steps: int = 600
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    giou_weight: float = 1.0
    head: str = "pool"  # "pool" (BoxHead: one text query pools the tokens) | "token" (TokenBoxHead: every token scored and boxed)
    hidden: int = 256
    freeze_backbone: bool = True
    seed: int = 0
    log_every: int = 50
    device: str = "auto"  # "auto" (CUDA when present) | "cpu" | "cuda[:i]"


def train_grounding(model, train_set, cfg: GroundingConfig, out_dir: str | os.PathLike | None = None):
    """Trains a box head (and, unfrozen, the backbone) on ``train_set`` (an ``OCIDRefDataset``).
    Returns ``(backbone, head)``; writes ``metrics.jsonl``, the head (``save_box_head``, loadable by
    ``load_box_head``) and, when the backbone was fine-tuned, ``backbone/`` (``save_lavaman``) to ``out_dir``."""
    torch.manual_seed(cfg.seed)
    device = resolve_device(cfg.device)
    model.to(device)
    backbone = encoder_fusion(model)
    head = make_grounding_head(cfg.head, model.config, hidden=cfg.hidden).to(device)
    params = list(head.parameters())
    if cfg.freeze_backbone:
        backbone.eval()
        feats = backbone_features(backbone, train_set, desc="backbone features (frozen)")
    else:
        params += list(model.trainable_parameters())
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=cfg.lr, total_steps=cfg.steps, pct_start=0.1)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        log = MetricsLog(out / "metrics.jsonl")
    gen = torch.Generator().manual_seed(cfg.seed)
    if cfg.freeze_backbone:  # the cached features themselves; else the examples' indices
        batches = uniform_buffer(feats, cfg.batch_size, gen)
    else:
        batches = uniform_buffer(TensorDict({"example": torch.arange(len(train_set))}, batch_size=[len(train_set)]),
                                 cfg.batch_size, gen)
    bar = tqdm(range(cfg.steps), desc="grounding head", leave=False)
    for step in bar:
        if cfg.freeze_backbone:
            td = to_device(batches.sample().exclude("index"), device)
        else:
            idx = batches.sample()["example"].tolist()
            td = backbone(to_device(collate([train_set[int(i)] for i in idx]), device))
        loss = head.module.loss(head(td), cfg.giou_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        bar.set_postfix(loss=f"{loss.item():.3f}")
        if out is not None and (step % cfg.log_every == 0 or step == cfg.steps - 1):
            log.log({"step": step, "loss": loss.item(), "lr": sched.get_last_lr()[0]})
    if out is not None:
        log.close()
        save_box_head(head, out)
        if not cfg.freeze_backbone:  # fine-tuned with the head
            save_lavaman(model, out / "backbone")
        (out / "grounding_config.json").write_text(json.dumps(asdict(cfg), indent=2))
    return backbone, head

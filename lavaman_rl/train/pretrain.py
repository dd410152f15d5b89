"""Goal-image pretraining (paper Sec. 3.1 "Learning visual-action representations").

``pretrain(cfg, pairs_root, out_dir)`` trains a LaVA-Man network to reconstruct the masked goal image
from the start image and the instruction, on a :class:`~lavaman_rl.data.pairs.PairDataset`:

- AdamW (β = 0.9, 0.95; weight decay 0.05, none on norms, biases, position and mask tokens),
  ``lr = base_lr × global_batch / 256``, linear warmup then cosine decay, optional grad clipping;
- bf16 autocast (CUDA, and CPUs with AVX512-BF16) or fp32;
- DDP when launched by ``torchrun`` (gloo on CPU, NCCL on GPU), a distributed sampler, rank-0 logging;
- checkpoints every ``save_every`` steps (weights + optimiser/scheduler/step/RNG); a run restarted in
  the same ``out_dir`` resumes and reproduces the uninterrupted run's losses (the data order is a
  function of (seed, epoch) and the position in the epoch is restored);
- ``metrics.jsonl``, tqdm, a Rerun recording (viewer 0.23.x, layout
  :func:`~lavaman_rl.viz.blueprints.pairs_blueprint`) on a ``step`` timeline: ``loss/train``,
  ``loss/heldout``, ``lr``, ``heldout/changed_mse/{model,copy_start}``, for a few held-out pairs
  ``pairs/<i>/{start, goal_masked, goal_pred, goal_true, change_pred, instruction}``, and at the last
  step the final pretext evaluation's metrics as scalars ``pretext/{mse,changed_mse,loc}/<prediction>``
  (:func:`lavaman_rl.evaluate.pretext_metrics.log_metrics`).

Run directory::

    out_dir/metrics.jsonl  checkpoints/  model/ (save_lavaman)  pretrain*.rrd  loss.png
            pretext/results.json + grid.png   summary.json   run.json
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, DistributedSampler
from tqdm import tqdm

from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write_text, save_figure
from lavaman_rl.core.metrics_log import MetricsLog, read_metrics
from lavaman_rl.core.device import resolve_device
from lavaman_rl.core.precision import autocast_dtype
from lavaman_rl.evaluate.pretext_metrics import evaluate_pretext, iterate_batches, log_metrics, patch_errors, predicted_change
from lavaman_rl.core.schedules import warmup_cosine
from lavaman_rl.data.pairs import MixtureSampler, PairDataset, collate_pairs, make_batch, resized_copy
from lavaman_rl.instructions import instructions_of
from lavaman_rl.modules import changed_patches, make_lavaman, sample_mask, save_lavaman
from lavaman_rl.modules.vit import grid_of
from lavaman_rl.viz.rerun_log import RerunLog, masked_image
from lavaman_rl.core.checkpoint import (
    checkpoint_at, checkpoint_step, latest_checkpoint, load_checkpoint, save_checkpoint,
)
from lavaman_rl.threads import set_threads


@dataclass
class PretrainConfig:
    """All knobs of a pretraining run: the ``pretrain`` node of the recipes' configs (registered in
    Hydra's ConfigStore as ``pretrain/base``, :mod:`lavaman_rl.train.configs`)."""

    preset: str = "tiny"
    text_encoder: str = "minilm"
    image_size: tuple[int, int] = (224, 224)
    model_overrides: dict = field(default_factory=dict)  # extra LavaManConfig fields
    # ablations (paper Fig. 6)
    mask_ratio: float = 0.95
    fusion: bool = True  # False: no fusion blocks, text only in the decoder
    asymmetric_mask: bool = True  # False: the start image is masked too (with start_mask_ratio)
    start_mask_ratio: float = 0.75  # used only when asymmetric_mask is False (< 1: the start needs visible patches)
    language: bool = True  # False: every instruction is the empty string (the "no-language model" baseline)
    # "goal": predict the hidden goal patches from the start image and the instruction (LaVA-Man);
    # "mae": a plain single-image masked autoencoder on the same images (the MVP / Voltron family without
    # goal or language, ``mae_inputs``): each sample is its pair's start or goal image, the same patches
    # hidden in both branches, instructions empty
    pretext: str = "goal"
    # optimisation
    batch_size: int = 8  # per process
    base_lr: float = 1.5e-4
    min_lr: float = 0.0
    weight_decay: float = 0.05
    betas: tuple[float, float] = (0.9, 0.95)
    warmup_steps: int = 50
    steps: int = 1000
    grad_clip: float = 0.0  # <= 0: off
    amp: str = "auto"  # "auto" | "bf16" | "fp32"
    seed: int = 0
    # data
    val_fraction: float = 0.1
    source_weights: dict | None = None  # {source: weight}; None = uniform over samples
    num_workers: int = 0
    # train on a copy of the pairs resized once to image_size (out_dir/cache/), not per sample
    resized_copy: bool = False
    # logging / checkpoints
    log_every: int = 10
    eval_every: int = 100  # held-out loss
    viz_every: int = 100  # Rerun images
    save_every: int = 100
    keep_last: int = 2  # checkpoints kept (>= 2 under DDP: ranks resume from the newest one they all have)
    stop_after: int | None = None  # end this invocation after this step (the run stays resumable)
    final_eval: bool = True
    eval_batches: int = 8
    device: str = "auto"
    threads: int = 0  # core.threads.set_threads (torch and BLAS); 0 = leave as is

    def __post_init__(self):
        self.image_size = tuple(int(v) for v in self.image_size)
        self.betas = tuple(float(b) for b in self.betas)
        if self.amp not in ("auto", "bf16", "fp32"):
            raise ValueError(f"amp must be 'auto', 'bf16' or 'fp32', got {self.amp!r}")
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError("steps and batch_size must be >= 1")
        if self.pretext not in PRETEXTS:
            raise ValueError(f"pretext: expected one of {PRETEXTS}, got {self.pretext!r}")
        if self.pretext == "mae" and (self.language or not self.asymmetric_mask):
            raise ValueError("pretext='mae' reads no instruction and masks both branches alike: it needs "
                             f"language=False and asymmetric_mask=True, got language={self.language}, "
                             f"asymmetric_mask={self.asymmetric_mask}")
        if self.pretext == "mae" and self.model_overrides.get("goal_residual"):
            raise ValueError("pretext='mae' with model_overrides.goal_residual=True: the residual head adds the "
                             "whole start image, hidden patches included, so the target would be copied")


# ---------------------------------------------------------------------------------------------
# pieces
# ---------------------------------------------------------------------------------------------
def no_decay(name: str, p: torch.nn.Parameter) -> bool:
    """Norm weights, biases, position embeddings and mask/cls tokens are not weight-decayed."""
    parts = name.split(".")
    return p.ndim < 2 or any(s.startswith("pos") or s.endswith("_token") or "norm" in s.lower() for s in parts)


def param_groups(model: torch.nn.Module, weight_decay: float) -> list[dict]:
    decay, plain = [], []
    for n, p in model.named_parameters():
        if p.requires_grad:
            (plain if no_decay(n, p) else decay).append(p)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": plain, "weight_decay": 0.0}]


PRETEXTS = ("goal", "mae")


def mae_inputs(start: torch.Tensor, goal: torch.Tensor, mask_ratio: float, patch: int,
               generator: torch.Generator, rule: str = "round") -> tuple[torch.Tensor, torch.Tensor, list[str], torch.Tensor]:
    """Single-image masked-autoencoder inputs from a pair batch (uint8 ``[B, 3, H, W]`` each): per sample
    its start or its goal image ``x`` (a fair coin from ``generator``), returned as ``(x, x, [""] * B,
    hidden)`` with ``hidden`` bool ``[B, N]`` hiding ``mask_ratio`` of the patches. Used as both the goal
    mask and the start mask, it leaves the decoder only ``x``'s visible patches to reconstruct the rest
    from."""
    b = start.shape[0]
    take_goal = (torch.rand(b, generator=generator) < 0.5).to(start.device)
    x = torch.where(take_goal[:, None, None, None], goal, start)
    gh, gw = grid_of(x, patch, "image")
    hidden = sample_mask(b, gh * gw, mask_ratio, generator, device=x.device, rule=rule)
    return x, x, [""] * b, hidden


class PretextLoss(torch.nn.Module):
    """``forward(start, goal, instructions[, goal_mask, start_mask]) -> loss``: tensors in, tensor out, so
    DDP can wrap it. Masks (bool ``[B, N]``, True = hidden) left None are drawn by the model's masker."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, start: torch.Tensor, goal: torch.Tensor, instructions: list[str],
                goal_mask: torch.Tensor | None = None, start_mask: torch.Tensor | None = None) -> torch.Tensor:
        td = make_batch(start, goal, instructions, goal_mask)
        if start_mask is not None:
            td.set(keys.START_HIDDEN, start_mask)
        return self.model.loss(td)


@dataclass
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    device: torch.device = torch.device("cpu")
    owns_group: bool = False

    @property
    def main(self) -> bool:
        return self.rank == 0


def init_distributed(device: str = "auto") -> DistInfo:
    """Join the ``torchrun`` process group when ``WORLD_SIZE > 1`` (NCCL on GPU, gloo on CPU)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = resolve_device(device).type == "cuda"
    dev = torch.device(f"cuda:{local}") if use_cuda else torch.device("cpu")
    if use_cuda:
        torch.cuda.set_device(dev)
    if world <= 1:
        return DistInfo(device=dev)
    owns = False
    if not dist.is_initialized():
        dist.init_process_group("nccl" if use_cuda else "gloo")
        owns = True
    return DistInfo(dist.get_rank(), dist.get_world_size(), local, dev, owns)


def build_model(cfg: PretrainConfig):
    over = dict(cfg.model_overrides)
    over.setdefault("mask_ratio", cfg.mask_ratio)
    over.setdefault("fusion", cfg.fusion)
    over.setdefault("mask_start_ratio", 0.0 if cfg.asymmetric_mask else cfg.start_mask_ratio)
    return make_lavaman(cfg.preset, text_encoder=cfg.text_encoder, image_size=cfg.image_size, **over)


def _epoch_batches(sampler, epoch: int, batch: int, skip: int) -> list[list[int]]:
    sampler.set_epoch(epoch)
    idx = list(sampler)
    n = len(idx) // batch
    return [idx[i * batch:(i + 1) * batch] for i in range(skip, n)]


def _common_checkpoint(ckpt_dir: Path, latest: Path | None, d: DistInfo) -> Path | None:
    """The checkpoint every rank resumes from: the newest step all ranks have. Ranks save their own
    checkpoints without waiting for each other (rank 0 evaluates first), so a run killed at a
    checkpoint step can leave one rank a checkpoint ahead; resuming each from its own ``latest``
    would put the ranks at different steps. The earlier checkpoint is still there while
    ``keep_last >= 2``."""
    mine = checkpoint_step(latest) if latest is not None else 0
    t = torch.tensor([mine], dtype=torch.int64, device=d.device)
    dist.all_reduce(t, op=dist.ReduceOp.MIN)
    common = int(t.item())
    if common == mine:
        return latest
    if common == 0:
        return None
    try:
        return checkpoint_at(ckpt_dir, common)
    except FileNotFoundError as err:
        raise FileNotFoundError(f"rank {d.rank}: resuming with the other ranks needs step {common}, the newest "
                                f"step all ranks have ({err}; keep_last >= 2 keeps it)") from err


def _all_mean(x: torch.Tensor, d: DistInfo) -> float:
    if d.world > 1:
        x = x.detach().clone()
        dist.all_reduce(x)
        x /= d.world
    return float(x)


@torch.no_grad()
def heldout_loss(model, ds: PairDataset, batch: int, n_batches: int, seed: int, device, amp_dtype,
                 language: bool = True, pretext: str = "goal") -> dict:
    """On the first ``n_batches`` held-out batches with seeded masks: ``heldout_loss`` (the training
    loss), ``heldout_mse`` (plain masked-patch MSE) and ``heldout_changed_mse`` with its copy-start
    reference ``heldout_changed_copy_start`` (MSE over hidden patches that truly change).
    ``language=False`` gives the model empty instructions (as a no-language run was trained);
    ``pretext="mae"`` scores the masked autoencoder's task instead: each held-out start image rebuilt from
    its visible patches (the same patches hidden in both branches; no patch changes, so the changed-patch
    entries are 0)."""
    was = model.training
    model.eval()
    head = model.head
    sums = {"heldout_loss": 0.0, "heldout_mse": 0.0, "heldout_changed_mse": 0.0, "heldout_changed_copy_start": 0.0}
    n = hidden_n = changed_n = 0
    for b, mask in iterate_batches(model, ds, batch, n_batches, seed, device):
        start, goal = b[keys.OBS_IMAGE], b[keys.GOAL_IMAGE]
        if pretext == "mae":
            goal, language = start, False
        with torch.autocast(device.type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None):
            texts = instructions_of(b) if language else [""] * mask.shape[0]
            inputs = make_batch(start, goal, texts, mask)
            if pretext == "mae":
                inputs.set(keys.START_HIDDEN, mask)
            td = model(inputs)
        target = head.target(goal)
        err = patch_errors(td.get(keys.GOAL_PATCH_PRED), target)
        changed = changed_patches(start, goal, model.config.patch_size, head.change_threshold) & mask
        sums["heldout_loss"] += float(head.loss(td)) * mask.shape[0]
        sums["heldout_mse"] += float((err * mask).sum())
        sums["heldout_changed_mse"] += float((err * changed).sum())
        sums["heldout_changed_copy_start"] += float((patch_errors(head.target(start), target) * changed).sum())
        n += mask.shape[0]
        hidden_n += int(mask.sum())
        changed_n += int(changed.sum())
    model.train(was)
    return {"heldout_loss": sums["heldout_loss"] / max(n, 1), "heldout_mse": sums["heldout_mse"] / max(hidden_n, 1),
            "heldout_changed_mse": sums["heldout_changed_mse"] / max(changed_n, 1),
            "heldout_changed_copy_start": sums["heldout_changed_copy_start"] / max(changed_n, 1)}


# ---------------------------------------------------------------------------------------------
# the loop
# ---------------------------------------------------------------------------------------------
@dataclass
class PretrainData:
    """The pair sets of a run: ``train`` and ``heldout`` (``heldout_eval``: the evenly spaced held-out
    pairs scored during training) and ``full`` (the training root as read, for its summary)."""

    full: PairDataset
    train: PairDataset
    heldout: PairDataset
    heldout_eval: PairDataset
    pairs_root: Path


def make_data(cfg: PretrainConfig, pairs_root, heldout_root, out: Path, d: DistInfo) -> PretrainData:
    """Pair sets at ``cfg.image_size`` (a resized copy under ``out/cache`` with ``cfg.resized_copy``);
    held out: ``heldout_root``, else a ``cfg.val_fraction`` split of ``pairs_root``."""
    if cfg.resized_copy:
        cached = out / "cache" / f"{Path(pairs_root).name}-{cfg.image_size[0]}x{cfg.image_size[1]}"
        if d.main:
            resized_copy(pairs_root, cached, cfg.image_size)
        if d.world > 1:
            dist.barrier()
        pairs_root = cached
    full = PairDataset(pairs_root, image_size=cfg.image_size)
    if len(full) < 2:
        raise ValueError(f"pair root {pairs_root}: need at least 2 pairs, found {len(full)}")
    if heldout_root is not None:
        train_ds, val_ds = full, PairDataset(heldout_root, image_size=cfg.image_size)
    else:
        train_ds, val_ds = full.split(cfg.val_fraction, cfg.seed)
    # the held-out pairs evaluated during training: evenly spaced over the set, so every source and task is in
    n_eval = min(len(val_ds), cfg.eval_batches * cfg.batch_size)
    val_eval = val_ds.subset(np.linspace(0, len(val_ds) - 1, n_eval).round().astype(np.int64)) if n_eval else val_ds
    return PretrainData(full, train_ds, val_ds, val_eval, Path(pairs_root))


def make_sampler(cfg: PretrainConfig, train: PairDataset, d: DistInfo):
    """The training draw, sharded over ranks: ``MixtureSampler`` with ``cfg.source_weights``, else
    ``DistributedSampler``; returns ``(sampler, steps per epoch)``."""
    if cfg.source_weights:
        sampler = MixtureSampler(train, dict(cfg.source_weights), len(train), d.rank, d.world, cfg.seed)
    else:
        sampler = DistributedSampler(train, num_replicas=d.world, rank=d.rank, shuffle=True, seed=cfg.seed,
                                     drop_last=True)
    steps_per_epoch = len(sampler) // cfg.batch_size
    if steps_per_epoch < 1:
        raise ValueError(f"{len(train)} training pairs over {d.world} process(es) give no full batch of {cfg.batch_size}")
    return sampler, steps_per_epoch


def make_optimizer(cfg: PretrainConfig, model, d: DistInfo):
    """AdamW at ``lr = base_lr × global batch / 256`` with linear warmup + cosine decay; returns
    ``(optimizer, scheduler, lr)``."""
    lr = cfg.base_lr * cfg.batch_size * d.world / 256
    opt = torch.optim.AdamW(param_groups(model, cfg.weight_decay), lr=lr, betas=cfg.betas)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, warmup_cosine(cfg.warmup_steps, cfg.steps, cfg.min_lr / lr if lr else 0.0))
    return opt, sched, lr


def restore(ckpt_dir: Path, model, opt, sched, gens: dict, d: DistInfo) -> int:
    """Resume from the newest checkpoint every rank has; returns its step (0 for a fresh run)."""
    latest = latest_checkpoint(ckpt_dir)
    if d.world > 1:
        latest = _common_checkpoint(ckpt_dir, latest, d)
    if latest is None:
        return 0
    return int(load_checkpoint(latest, model, opt, sched, gens)["step"])


def run_meta(out: Path, cfg: PretrainConfig, data: PretrainData, heldout_root, lr: float, d: DistInfo) -> dict:
    """``out/run.json`` (written once, on the first call): the recording id, config, data and sizes."""
    path = out / "run.json"
    if path.is_file():
        return json.loads(path.read_text())
    meta = {"recording_id": uuid.uuid4().hex, "config": dataclasses.asdict(cfg), "pairs_root": str(data.pairs_root),
            "heldout_root": str(heldout_root) if heldout_root is not None else None,
            "world_size": d.world, "lr": lr, "train_pairs": len(data.train), "heldout_pairs": len(data.heldout),
            "sources": data.full.summary()}
    path.write_text(json.dumps(meta, indent=1, default=str))
    return meta


def make_recording(out: Path, step: int, recording_id: str, data: PretrainData):
    """The run's Rerun recording (one file per invocation, one recording id) and the pairs it shows."""
    from lavaman_rl.viz.blueprints import pairs_blueprint, pairs_series  # rerun-sdk: the viz extra

    name = "pretrain.rrd" if step == 0 else f"pretrain_resume_{step:08d}.rrd"
    rr_log = RerunLog(out / name, app_id="lavaman_pretrain", recording_id=recording_id)
    src = data.heldout if len(data.heldout) else data.train
    batch = collate_pairs([src[i] for i in range(min(4, len(src)))])
    rr_log.send(pairs_blueprint(batch.batch_size[0], training=True), pairs_series(training=True))
    return rr_log, batch


def final_evaluation(cfg: PretrainConfig, model, data: PretrainData, extra_heldout, out: Path, d: DistInfo,
                     amp_dtype, rr_log, step: int) -> dict:
    """The pretext metrics of the finished model on the held-out pairs (``out/pretext``) and on each
    ``extra_heldout`` set (``out/pretext/<name>``), logged to the recording at ``step``."""
    model.eval()
    res = {"pretext": evaluate_pretext(model, data.heldout, out / "pretext", batch_size=cfg.batch_size,
                                       seed=cfg.seed, device=d.device, amp_dtype=amp_dtype)}
    for name, root in (extra_heldout or {}).items():
        res[f"pretext_{name}"] = evaluate_pretext(
            model, PairDataset(root, image_size=cfg.image_size), out / "pretext" / name,
            batch_size=cfg.batch_size, seed=cfg.seed, device=d.device, amp_dtype=amp_dtype)
    rr_log.step(step)
    log_metrics(rr_log, res["pretext"])
    return res


def pretrain(cfg: PretrainConfig, pairs_root: str | os.PathLike, out_dir: str | os.PathLike,
             heldout_root: str | os.PathLike | None = None,
             extra_heldout: dict[str, str | os.PathLike] | None = None, logger=None) -> dict:
    """Train (or resume) in ``out_dir``; returns a summary dict (also written to ``summary.json``).
    ``logger``: a ``torchrl.record.loggers.Logger`` that receives the scalars of ``metrics.jsonl`` too.

    Held-out pairs: ``heldout_root`` when given (e.g. other scenes), else a ``cfg.val_fraction``
    random split of ``pairs_root``. ``extra_heldout`` ({name: pair root}, e.g. OOPP held-out
    classes) are evaluated at the end only, into ``pretext/<name>/`` and ``summary["pretext_<name>"]``.
    The pieces (``make_data``, ``make_sampler``, ``make_optimizer``, ``restore``, ``make_recording``,
    ``final_evaluation``) are this module's factories."""
    out = Path(out_dir)
    d = init_distributed(cfg.device)
    if cfg.threads > 0:
        set_threads(cfg.threads)
    if d.main:
        out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    model = build_model(cfg).to(d.device)
    model.train()
    mask_gen = torch.Generator(device=d.device).manual_seed(cfg.seed * 1000 + d.rank)
    model.masker.generator = mask_gen
    amp_dtype = autocast_dtype(cfg.amp, d.device)
    data = make_data(cfg, pairs_root, heldout_root, out, d)
    sampler, steps_per_epoch = make_sampler(cfg, data.train, d)
    opt, sched, lr = make_optimizer(cfg, model, d)
    gens = {"mask": mask_gen}
    # every rank keeps its own RNG stream (masks), so each rank checkpoints; rank 0 at the top level
    ckpt_dir = out / "checkpoints" if d.rank == 0 else out / "checkpoints" / f"rank{d.rank}"
    step = restore(ckpt_dir, model, opt, sched, gens, d)
    rr_log = viz_batch = metrics_f = None
    if d.main:
        meta = run_meta(out, cfg, data, heldout_root, lr, d)
        rr_log, viz_batch = make_recording(out, step, meta["recording_id"], data)
    loss_mod = PretextLoss(model)
    if d.world > 1:
        from torch.nn.parallel import DistributedDataParallel as DDP

        loss_mod = DDP(loss_mod, device_ids=[d.device.index] if d.device.type == "cuda" else None,
                       find_unused_parameters=True)

    global_batch = cfg.batch_size * d.world
    stop = min(cfg.steps, cfg.stop_after if cfg.stop_after is not None else cfg.steps)
    if d.main:
        metrics_f = MetricsLog(out / "metrics.jsonl", resume_step=step, logger=logger)
    bar = tqdm(total=stop, initial=step, desc="pretrain", disable=not d.main, dynamic_ncols=True)
    last_loss = float("nan")
    params = model.trainable_parameters()
    while step < stop:
        epoch, skip = divmod(step, steps_per_epoch)
        batches = _epoch_batches(sampler, epoch, cfg.batch_size, skip)
        loader = DataLoader(data.train, batch_sampler=batches, collate_fn=collate_pairs, num_workers=cfg.num_workers)
        for b in loader:
            t0 = time.perf_counter()
            start, goal = b[keys.OBS_IMAGE].to(d.device), b[keys.GOAL_IMAGE].to(d.device)
            texts = instructions_of(b) if cfg.language else [""] * start.shape[0]
            masks = ()
            if cfg.pretext == "mae":  # the step's own generator: the same images and masks after a resume
                gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step)
                start, goal, texts, hidden = mae_inputs(start, goal, cfg.mask_ratio, model.config.patch_size, gen,
                                                        model.config.mask_rule)
                masks = (hidden, hidden)
            with torch.autocast(d.device.type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None):
                loss = loss_mod(start, goal, texts, *masks)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip if cfg.grad_clip > 0 else float("inf"))
            opt.step()
            sched.step()
            step += 1
            last_loss = _all_mean(loss.detach().float(), d)
            dt = time.perf_counter() - t0
            if d.main:
                bar.update(1)
                bar.set_postfix(loss=f"{last_loss:.4f}")
                if step % cfg.log_every == 0 or step == 1 or step == stop:
                    rec = {"step": step, "epoch": epoch, "loss": last_loss, "lr": sched.get_last_lr()[0],
                           "grad_norm": float(gnorm), "samples_per_s": global_batch / dt if dt > 0 else None,
                           "step_s": dt, "time": time.time()}
                    metrics_f.log(rec)
                    rr_log.step(step)
                    rr_log.scalar("loss/train", last_loss)
                    rr_log.scalar("lr", rec["lr"])
            if step % cfg.eval_every == 0 or step == stop:
                if d.main and len(data.heldout):
                    vl = heldout_loss(model, data.heldout_eval, cfg.batch_size, cfg.eval_batches, cfg.seed, d.device,
                                      amp_dtype, cfg.language, cfg.pretext)
                    metrics_f.log({"step": step, **vl})
                    rr_log.step(step)
                    rr_log.scalar("loss/heldout", vl["heldout_loss"])
                    rr_log.scalar("heldout/changed_mse/model", vl["heldout_changed_mse"])
                    rr_log.scalar("heldout/changed_mse/copy_start", vl["heldout_changed_copy_start"])
            if d.main and (step % cfg.viz_every == 0 or step == stop or step == 1):
                _log_images(rr_log, model, viz_batch, step, d.device, amp_dtype)
            if step % cfg.save_every == 0 or step == stop:
                save_checkpoint(ckpt_dir, step, model, opt, sched, gens, extra={"loss": last_loss},
                                keep=cfg.keep_last)
            if step >= stop:
                break
    bar.close()
    if metrics_f is not None:
        metrics_f.close()

    summary: dict = {"step": step, "total_steps": cfg.steps, "finished": step >= cfg.steps,
                     "last_loss": last_loss, "world_size": d.world,
                     "amp": str(amp_dtype).replace("torch.", "") if amp_dtype else "fp32"}
    if d.main:
        if summary["finished"]:
            save_lavaman(model, out / "model")
            _plot_losses(out / "metrics.jsonl", out / "loss.png")
            if cfg.final_eval and len(data.heldout):
                summary.update(final_evaluation(cfg, model, data, extra_heldout, out, d, amp_dtype, rr_log, step))
        losses = read_metrics(out / "metrics.jsonl")
        tr = [r["loss"] for r in losses if "loss" in r]
        if tr:
            summary["first_loss"], summary["last_logged_loss"] = tr[0], tr[-1]
        rr_log.close()
        atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, default=str))
    if d.world > 1:
        dist.barrier()
        if d.owns_group:
            dist.destroy_process_group()
    return summary


@torch.no_grad()
def _log_images(rr_log, model, batch, step: int, device, amp_dtype) -> None:
    """Start image, masked goal input, predicted goal, true goal and instruction of a few pairs."""
    was = model.training
    model.eval()
    start, goal = batch[keys.OBS_IMAGE].to(device), batch[keys.GOAL_IMAGE].to(device)
    gh, gw = start.shape[-2] // model.config.patch_size, start.shape[-1] // model.config.patch_size
    mask = sample_mask(start.shape[0], gh * gw, model.masker.mask_ratio, torch.Generator().manual_seed(0),
                       rule=model.masker.mask_rule).to(device)
    with torch.autocast(device.type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None):
        td = model(make_batch(start, goal, instructions_of(batch), mask))
    pred = model.head.to_uint8(td.get(keys.GOAL_PRED).float())
    model.train(was)
    rr_log.step(step)
    for i, text in enumerate(instructions_of(batch)):
        p = f"pairs/{i}"
        rr_log.image(f"{p}/start", start[i])
        rr_log.image(f"{p}/goal_masked", masked_image(goal[i], mask[i], model.config.patch_size))
        rr_log.image(f"{p}/goal_pred", pred[i])
        rr_log.image(f"{p}/goal_true", goal[i])
        change = (predicted_change(start[i], pred[i]) * 2).clamp(0, 1).mul(255).to(torch.uint8)
        rr_log.image(f"{p}/change_pred", change.expand(3, -1, -1).cpu())
        rr_log.text(f"{p}/instruction", text)


def _plot_losses(metrics: Path, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_metrics(metrics)
    tr = [(r["step"], r["loss"]) for r in rows if "loss" in r]
    va = [(r["step"], r["heldout_loss"]) for r in rows if "heldout_loss" in r]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    if tr:
        ax.plot(*zip(*tr), label="train")
    if va:
        ax.plot(*zip(*va), "o-", label="held-out")
    ax.set_xlabel("step")
    ax.set_ylabel("masked-patch MSE")
    ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, png, dpi=100)

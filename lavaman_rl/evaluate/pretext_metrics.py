"""Pretext-task evaluation on held-out pairs: does the model imagine the action, or copy the start?

Predictions, all with the same seeded masks, the model's pixel normalisation and its loss targets:

- ``model``: the model's goal-image prediction;
- ``copy_start``: the start image as the prediction (no learning, no language);
- ``shuffled_instruction``: the same model given another pair's instruction (a derangement);
- ``empty_instruction``: the same model given an empty instruction (language removed at test time).

Metrics, per prediction:

- ``<pred>_mse``: MSE over the hidden goal patches (the training loss);
- ``changed_<pred>_mse``: MSE over the hidden patches that truly change between start and goal
  (:func:`~lavaman_rl.modules.changed_patches`, threshold ``CHANGE_THRESHOLD``), pooled over patches.
  Only ~4 % of the patches change, so the whole-image MSE is dominated by the static scene, where
  copy-start is exact; this metric measures the part the instruction determines;
- ``loc_<pred>``: change localisation, precision at k. Among a pair's hidden patches, the k patches
  the prediction changes most (mean |prediction − start|) against the k truly changed ones, k = the
  number of truly changed hidden patches; averaged over pairs with k > 0. ``loc_chance`` is the
  expected precision of a random ranking (k / hidden patches, averaged the same way).

Negative controls (``CONTROLS``), scored with the same metrics: ``blurred_start``, ``mean_colour``,
``shifted_start``: predictions from the start image alone. ``targets`` says whether the model meets
the changed-patch targets (``TARGET_GAIN_VS_COPY_START`` below copy-start and
``TARGET_GAIN_VS_SHUFFLED`` below the shuffled instruction), that every control fails them, and
whether the whole-hidden-patch MSE is no worse than copy-start's.

``changed_gain_vs_copy_start`` = 1 − changed_model / changed_copy_start and
``changed_gain_vs_shuffled`` = 1 − changed_model / changed_shuffled_instruction, each with a 95 %
bootstrap interval over pairs (``*_ci95``); ``by_source`` repeats the changed-patch numbers per pair
source when the set has several.

Writes ``results.json``, ``grid.png`` (start | masked goal | prediction, with the visible goal patches
shown as given | truth | predicted change, true changed patches outlined; ``grid_rows`` pairs spread
evenly over the set) and ``pretext.rrd`` (Rerun viewer 0.23.x; everything at ``step`` 0, in the layout
of :func:`~lavaman_rl.viz.blueprints.pairs_blueprint`): the same rows as ``pairs/<i>/{start,
goal_masked, goal_pred, goal_true, change_pred, instruction}`` and the metrics as scalars
``pretext/{mse, changed_mse, loc}/<prediction>`` and ``pretext/loc/chance``, one plot per family with
the baselines beside the model (:func:`log_metrics`).

The command line (``python -m lavaman_rl.evaluate.pretext``) is :mod:`lavaman_rl.evaluate.pretext`; pretraining
runs the same evaluation on its held-out pairs at the end of a run.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write_text, save_figure
from lavaman_rl.data.pairs import PairDataset, collate_pairs, make_batch
from lavaman_rl.modules import CHANGE_THRESHOLD, changed_patches, sample_mask
from lavaman_rl.viz.rerun_log import RerunLog, masked_image


@dataclass
class PretextSpec:
    """One pretext evaluation for every model compared (config schema ``pretext/base``): the goal hidden
    at one ratio, the start image whole, as fine-tuning sees it."""

    mask_ratio: float = 0.95  # goal patches hidden, the same for every variant (the start image stays whole)
    batch_size: int = 16
    batches: int = 0  # 0: every held-out pair
    seed: int = 0

    def __post_init__(self):
        if not 0.0 < float(self.mask_ratio) <= 1.0:
            raise ValueError(f"pretext.mask_ratio: expected a value in (0, 1], got {self.mask_ratio}")
        if int(self.batch_size) < 1 or int(self.batches) < 0:
            raise ValueError(f"pretext: batch_size must be >= 1 and batches >= 0, got {self.batch_size}, {self.batches}")


PREDICTIONS = ("model", "copy_start", "shuffled_instruction", "empty_instruction")
# negative controls: predictions made from the start image alone, which cannot imagine the change; the
# changed-patch target must be out of their reach, or the metric does not measure imagination
CONTROLS = ("blurred_start", "mean_colour", "shifted_start")
# the targets a model's changed-patch error must meet (fractions below copy-start / below shuffled instruction)
TARGET_GAIN_VS_COPY_START = 0.30
TARGET_GAIN_VS_SHUFFLED = 0.15
BLUR_KERNEL = 9  # px, box blur of ``blurred_start``
SHIFT_PX = 4  # px, right and down, of ``shifted_start`` (edges replicated)


def control_images(start: torch.Tensor) -> dict[str, torch.Tensor]:
    """The negative controls of uint8 start images ``[B, 3, H, W]`` (each uint8 ``[B, 3, H, W]``):
    ``blurred_start`` (a ``BLUR_KERNEL`` px box blur), ``mean_colour`` (every pixel the image's mean
    colour) and ``shifted_start`` (moved ``SHIFT_PX`` px right and down, edges replicated)."""
    x = start.float()
    k = BLUR_KERNEL
    blurred = torch.nn.functional.avg_pool2d(torch.nn.functional.pad(x, [k // 2] * 4, mode="replicate"), k, stride=1)
    mean = x.mean((2, 3), keepdim=True).expand_as(x)
    h, w = x.shape[-2:]
    shifted = torch.nn.functional.pad(x, [SHIFT_PX, 0, SHIFT_PX, 0], mode="replicate")[..., :h, :w]
    return {n: t.round().clamp(0, 255).to(torch.uint8) for n, t in
            (("blurred_start", blurred), ("mean_colour", mean), ("shifted_start", shifted))}


def meets_targets(res: dict, name: str) -> bool:
    """Whether prediction ``name``'s changed-patch error is ``TARGET_GAIN_VS_COPY_START`` below copy-start
    and ``TARGET_GAIN_VS_SHUFFLED`` below the shuffled-instruction prediction."""
    changed = res[f"changed_{name}_mse"]
    return (1.0 - changed / max(res["changed_copy_start_mse"], 1e-12) >= TARGET_GAIN_VS_COPY_START
            and 1.0 - changed / max(res["changed_shuffled_instruction_mse"], 1e-12) >= TARGET_GAIN_VS_SHUFFLED)


def iterate_batches(model, ds: PairDataset, batch: int, n_batches: int | None, seed: int, device):
    """Yield ``(batch TensorDict on device, goal mask bool [B, N])`` over ``ds`` in order, masks
    drawn from a generator seeded with ``seed`` at the model's mask ratio."""
    g = torch.Generator().manual_seed(seed)
    p = model.config.patch_size
    n = len(ds) if not n_batches else min(len(ds), n_batches * batch)
    for i in range(0, n, batch):
        b = collate_pairs([ds[j] for j in range(i, min(n, i + batch))]).to(device)
        h, w = b[keys.OBS_IMAGE].shape[-2:]
        mask = sample_mask(b.batch_size[0], (h // p) * (w // p), model.masker.mask_ratio, g,
                           rule=getattr(model.masker, "mask_rule", "round")).to(device)
        yield b, mask


def shuffled_instructions(texts: list[str], seed: int) -> list[str]:
    """Each position gets another position's instruction (a random cyclic derangement)."""
    n = len(texts)
    if n < 2:
        return list(texts)
    order = torch.randperm(n, generator=torch.Generator().manual_seed(seed + 1)).tolist()
    out = [""] * n
    for k in range(n):
        out[order[k]] = texts[order[(k + 1) % n]]
    return out


def patch_errors(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Squared error per patch: ``[B, N, P]`` x2 → ``[B, N]``."""
    return (pred.float() - target.float()).pow(2).mean(-1)


def precision_at_k(score: torch.Tensor, truth: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Change localisation per pair: among ``valid`` patches, the top-k by ``score`` against the k
    ``truth`` patches (k = truth ∩ valid count). ``[B, N]`` ×3 → (precision ``[B]``, k ``[B]``);
    precision is NaN where k = 0."""
    t = truth & valid
    k = t.sum(1)
    s = score.float().masked_fill(~valid, float("-inf"))
    order = s.argsort(1, descending=True)
    rank = torch.empty_like(order)
    rank.scatter_(1, order, torch.arange(order.shape[1], device=order.device).expand_as(order))
    hit = (t & (rank < k[:, None])).sum(1).float()
    prec = torch.where(k > 0, hit / k.clamp_min(1).float(), torch.full_like(hit, float("nan")))
    return prec, k


def bootstrap_gain(num: np.ndarray, den: np.ndarray, count: np.ndarray, n_boot: int = 2000,
                   seed: int = 0) -> tuple[float, list[float]]:
    """``1 − Σnum / Σden`` (pooled per-pair error sums) and its 95 % bootstrap interval over pairs."""
    gain = 1.0 - num.sum() / max(den.sum(), 1e-12)
    keep = count > 0
    num, den = num[keep], den[keep]
    if len(num) < 2:
        return float(gain), [float("nan"), float("nan")]
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(num), size=(n_boot, len(num)))
    g = 1.0 - num[idx].sum(1) / np.maximum(den[idx].sum(1), 1e-12)
    return float(gain), [float(np.percentile(g, 2.5)), float(np.percentile(g, 97.5))]


@torch.no_grad()
def evaluate_pretext(model, ds: PairDataset, out_dir: str | os.PathLike | None = None, batch_size: int = 8,
                     n_batches: int | None = None, seed: int = 0, device=None, amp_dtype=None,
                     grid_rows: int = 8, change_threshold: float = CHANGE_THRESHOLD) -> dict:
    """All pretext metrics of the module docstring; writes results.json, grid.png and pretext.rrd
    under ``out_dir`` when given. ``change_threshold`` decides which patches count as changed for the
    metrics; it is the metric's own knob, independent of the threshold and weight the model's loss
    used in training (``LavaManConfig.change_threshold`` / ``changed_weight``)."""
    device = torch.device(device) if device is not None else next(model.parameters()).device
    if len(ds) == 0:
        raise ValueError("evaluate_pretext: the held-out set is empty")
    model.eval()
    head, p = model.head, model.config.patch_size
    thr = float(change_threshold)
    n_eval = len(ds) if not n_batches else min(len(ds), n_batches * batch_size)
    all_texts = [ds.instruction(i) for i in range(n_eval)]
    texts_for = {"model": all_texts, "shuffled_instruction": shuffled_instructions(all_texts, seed),
                 "empty_instruction": [""] * n_eval}
    per_pair = {k: [] for k in ("hidden_n", "changed_n", "loc_k")}
    for name in PREDICTIONS + CONTROLS:
        per_pair[f"{name}_sum"], per_pair[f"changed_{name}_sum"], per_pair[f"loc_{name}"] = [], [], []
    offset, grid = 0, []
    grid_at = set(np.linspace(0, n_eval - 1, min(grid_rows, n_eval)).round().astype(int).tolist())  # spread over the set
    ac = dict(device_type=device.type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None)
    for b, mask in iterate_batches(model, ds, batch_size, n_batches, seed, device):
        bs = mask.shape[0]
        start, goal = b[keys.OBS_IMAGE], b[keys.GOAL_IMAGE]
        target, start_p = head.target(goal), head.target(start)
        changed = changed_patches(start, goal, p, thr) & mask
        preds = {"copy_start": start_p, **{n: head.target(img) for n, img in control_images(start).items()}}
        for name, texts in texts_for.items():
            with torch.autocast(**ac):
                td = model(make_batch(start, goal, texts[offset:offset + bs], mask))
            preds[name] = td.get(keys.GOAL_PATCH_PRED).float()
            if name == "model":
                model_img = head.to_uint8(td.get(keys.GOAL_PRED).float())
        per_pair["hidden_n"].append(mask.sum(1))
        per_pair["changed_n"].append(changed.sum(1))
        for name, pred in preds.items():
            err = patch_errors(pred, target)
            per_pair[f"{name}_sum"].append((err * mask).sum(1))
            per_pair[f"changed_{name}_sum"].append((err * changed).sum(1))
            prec, k = precision_at_k((pred - start_p).abs().mean(-1), changed, mask)
            per_pair[f"loc_{name}"].append(prec)
        per_pair["loc_k"].append(k)
        for i in range(bs):
            if offset + i in grid_at:  # visible goal patches are shown as given (MAE convention)
                shown = torch.where(_pixel_mask(mask[i], p, start.shape[-2:]), model_img[i], goal[i])
                grid.append((start[i].cpu(), goal[i].cpu(), mask[i].cpu(), shown.cpu(), changed[i].cpu(),
                             all_texts[offset + i]))
        offset += bs
    a = {k: torch.cat(v).double().cpu().numpy() for k, v in per_pair.items()}
    has_change = a["changed_n"] > 0
    res: dict = {"n_pairs": int(offset), "n_pairs_with_change": int(has_change.sum()),
                 "changed_patch_fraction": float(a["changed_n"].sum() / a["hidden_n"].sum()),
                 "change_threshold": thr, "mask_ratio": float(model.masker.mask_ratio), "seed": seed,
                 "shuffled_same_text": sum(x == y for x, y in zip(all_texts, texts_for["shuffled_instruction"]))}
    for name in PREDICTIONS + CONTROLS:
        res[f"{name}_mse"] = float(a[f"{name}_sum"].sum() / a["hidden_n"].sum())
        res[f"changed_{name}_mse"] = float(a[f"changed_{name}_sum"].sum() / max(a["changed_n"].sum(), 1))
        res[f"loc_{name}"] = float(np.nanmean(a[f"loc_{name}"])) if has_change.any() else float("nan")
    res["loc_chance"] = float(np.mean(a["loc_k"][has_change] / a["hidden_n"][has_change])) if has_change.any() else float("nan")
    for other, key in (("copy_start", "changed_gain_vs_copy_start"), ("shuffled_instruction", "changed_gain_vs_shuffled")):
        res[key], res[f"{key}_ci95"] = bootstrap_gain(a["changed_model_sum"], a[f"changed_{other}_sum"], a["changed_n"], seed=seed)
    sources = np.asarray(ds.source_labels()[:offset])
    if len(set(sources)) > 1:  # the changed-patch numbers per pair source (e.g. tabletop vs oopp)
        res["by_source"] = {}
        for src in sorted(set(sources)):
            keep = (sources == src) & has_change
            n_ch = a["changed_n"][keep].sum()
            row = {"n_pairs": int((sources == src).sum())}
            for name in PREDICTIONS:
                row[f"changed_{name}_mse"] = float(a[f"changed_{name}_sum"][keep].sum() / max(n_ch, 1))
            row["loc_model"] = float(np.nanmean(a["loc_model"][keep])) if keep.any() else float("nan")
            row["changed_gain_vs_copy_start"] = 1.0 - row["changed_model_mse"] / max(row["changed_copy_start_mse"], 1e-12)
            res["by_source"][str(src)] = row
    res["targets"] = {"gain_vs_copy_start": TARGET_GAIN_VS_COPY_START, "gain_vs_shuffled": TARGET_GAIN_VS_SHUFFLED,
                      "model": meets_targets(res, "model"),
                      "controls_fail": {n: not meets_targets(res, n) for n in CONTROLS},
                      "whole_hidden_no_worse_than_copy_start": res["model_mse"] <= res["copy_start_mse"]}
    res["model_beats_copy_start"] = res["model_mse"] < res["copy_start_mse"]
    res["model_beats_shuffled"] = res["model_mse"] < res["shuffled_instruction_mse"]
    if out_dir is not None:
        out = Path(out_dir)
        atomic_write_text(out / "results.json", json.dumps(res, indent=1))
        _grid_png(grid, p, out / "grid.png")
        _grid_rerun(grid, p, out / "pretext.rrd", res)
    return res


def summary_table(res: dict) -> str:
    """Markdown: per prediction (model, instruction baselines, copy-start, negative controls) the MSE
    over every hidden patch and over the changed ones, the changed-patch gains against copy-start and
    the shuffled instruction, and whether it meets the targets."""
    lines = ["| prediction | hidden-patch MSE | changed-patch MSE | below copy-start | below shuffled | meets targets |",
             "|---|---:|---:|---:|---:|---|"]
    for name in ("model", "shuffled_instruction", "empty_instruction", "copy_start", *CONTROLS):
        ch = res[f"changed_{name}_mse"]
        g_copy = 1.0 - ch / max(res["changed_copy_start_mse"], 1e-12)
        g_shuf = 1.0 - ch / max(res["changed_shuffled_instruction_mse"], 1e-12)
        lines.append(f"| {name} | {res[f'{name}_mse']:.4f} | {ch:.4f} | {100 * g_copy:.1f} % | {100 * g_shuf:.1f} % | "
                     f"{'yes' if meets_targets(res, name) else 'no'} |")
    return "\n".join(lines) + "\n"


def _pixel_mask(hidden: torch.Tensor, patch: int, size) -> torch.Tensor:
    """bool ``[N]`` patch mask → ``[1, H, W]`` pixel mask (row-major patches)."""
    h, w = size
    return hidden.view(h // patch, w // patch).repeat_interleave(patch, 0).repeat_interleave(patch, 1)[None]


def predicted_change(start: torch.Tensor, pred: torch.Tensor) -> torch.Tensor:
    """uint8 ``[3,H,W]`` ×2 → float ``[H,W]`` in [0, 1]: mean absolute change over channels."""
    return (pred.float() - start.float()).abs().mean(0) / 255.0


def _grid_png(rows, patch: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    if not rows:
        return
    cols = ("start", "masked goal (input)", "predicted goal", "true goal", "predicted change\n(true changed patches boxed)")
    h, w = rows[0][0].shape[-2:]
    fig, axes = plt.subplots(len(rows), 5, figsize=(5 * 1.6 * max(1.0, w / h), len(rows) * 1.9), squeeze=False)
    gw = w // patch
    for r, (start, goal, mask, pred, changed, text) in enumerate(rows):
        imgs = (start, masked_image(goal, mask, patch), pred, goal)
        for c, im in enumerate(imgs):
            axes[r][c].imshow(im.permute(1, 2, 0).numpy())
        axes[r][4].imshow(predicted_change(start, pred).numpy(), cmap="magma", vmin=0, vmax=0.5)
        for j in torch.nonzero(changed).flatten().tolist():
            y, x = divmod(j, gw)
            axes[r][4].add_patch(Rectangle((x * patch - 0.5, y * patch - 0.5), patch, patch, fill=False, ec="cyan", lw=1))
        for c in range(5):
            axes[r][c].set_xticks([])
            axes[r][c].set_yticks([])
            if r == 0:
                axes[r][c].set_title(cols[c], fontsize=8)
        axes[r][0].set_ylabel(text if len(text) < 40 else text[:37] + "...", fontsize=6)
    fig.tight_layout()
    save_figure(fig, path, dpi=90)


def log_metrics(log, res: dict, prefix: str = "pretext") -> None:
    """The metrics of ``res`` as scalars at ``log``'s current step: ``{prefix}/mse/<prediction>``
    (``<prediction>_mse``), ``{prefix}/changed_mse/<prediction>``, ``{prefix}/loc/<prediction>`` and
    ``{prefix}/loc/chance``, for every prediction of ``PREDICTIONS``."""
    for name in PREDICTIONS:
        log.scalar(f"{prefix}/mse/{name}", res[f"{name}_mse"])
        log.scalar(f"{prefix}/changed_mse/{name}", res[f"changed_{name}_mse"])
        log.scalar(f"{prefix}/loc/{name}", res[f"loc_{name}"])
    log.scalar(f"{prefix}/loc/chance", res["loc_chance"])


def _grid_rerun(rows, patch: int, path: Path, res: dict) -> None:
    """The grid rows as entities ``pairs/<i>/{start,goal_masked,goal_pred,goal_true,change_pred,instruction}``
    and the metrics (:func:`log_metrics`), all at step 0, with the layout of ``pairs_blueprint``."""
    from lavaman_rl.viz.blueprints import pairs_blueprint, pairs_series  # rerun-sdk: the viz extra

    with RerunLog(path, app_id="lavaman_pretext") as log:
        log.send(pairs_blueprint(len(rows), training=False), pairs_series(training=False))
        log.step(0)
        for i, (start, goal, mask, pred, changed, text) in enumerate(rows):
            log.image(f"pairs/{i}/start", start)
            log.image(f"pairs/{i}/goal_masked", masked_image(goal, mask, patch))
            log.image(f"pairs/{i}/goal_pred", pred)
            log.image(f"pairs/{i}/goal_true", goal)
            change = (predicted_change(start, pred) * 2).clamp(0, 1).mul(255).to(torch.uint8)
            log.image(f"pairs/{i}/change_pred", change.expand(3, -1, -1))
            log.text(f"pairs/{i}/instruction", text)
        log_metrics(log, res)


@torch.no_grad()
def mae_reconstruction(model, ds: PairDataset, ratio: float = 0.75, batch: int = 32, seed: int = 0) -> dict:
    """A masked autoencoder's (``pretrain.pretext=mae``) reconstruction of ``ds``'s start images with
    ``ratio`` of the patches hidden in both branches (seeded masks): ``{n_images, ratio, mae_mse,
    fill_mse, gain}``, the MSE over hidden patches in the goal head's target space of the model's
    reconstruction and of filling every hidden patch with the image's mean visible patch, and
    ``gain = 1 - mae_mse / fill_mse``."""
    g = torch.Generator().manual_seed(seed)
    mae = fill = 0.0
    hidden_n = 0
    p = model.config.patch_size
    for i0 in range(0, len(ds), batch):
        x = torch.stack([ds[i][keys.OBS_IMAGE] for i in range(i0, min(len(ds), i0 + batch))])
        hidden = sample_mask(x.shape[0], (x.shape[-2] // p) * (x.shape[-1] // p), ratio, g)
        td = make_batch(x, x, [""] * x.shape[0], hidden)
        td.set(keys.START_HIDDEN, hidden)
        pred = model(td).get(keys.GOAL_PATCH_PRED)
        target = model.head.target(x)
        visible = (~hidden)[..., None]
        mean_visible = (target * visible).sum(1, keepdim=True) / visible.sum(1, keepdim=True)
        mae += float((patch_errors(pred, target) * hidden).sum())
        fill += float((patch_errors(mean_visible.expand_as(target), target) * hidden).sum())
        hidden_n += int(hidden.sum())
    return {"n_images": len(ds), "ratio": ratio, "mae_mse": mae / hidden_n, "fill_mse": fill / hidden_n,
            "gain": 1.0 - mae / fill}

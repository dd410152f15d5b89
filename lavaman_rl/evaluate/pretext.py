"""Pretext-task evaluation: masked-patch MSE on held-out pairs, against two baselines.

- ``model_mse``: the model's goal-image prediction on the hidden goal patches;
- ``copy_start_mse``: predicting the goal as a copy of the start image (no learning, no language);
- ``shuffled_instruction_mse``: the same model and masks, given another pair's instruction — if the
  model uses the language, this is worse than ``model_mse``.

All three use the same seeded masks, the model's pixel normalisation and its loss targets.
Writes ``results.json`` and ``grid.png`` (start / masked goal / predicted / true goal per row).

CLI::

    python -m lavaman_rl.evaluate.pretext ckpt=RUN_OR_MODEL_DIR data=PAIR_ROOT [out=DIR]
        [split=heldout|all] [val_fraction=0.1] [seed=0] [batch_size=8] [batches=0] [amp=auto]

``ckpt`` may be a run directory (uses ``model/`` or the latest checkpoint, and the run's held-out
split from ``run.json``; a run trained with a separate held-out root defaults to ``split=all``), a checkpoint ``step_*`` directory, or a ``save_lavaman`` directory.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import torch

from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write, atomic_write_text
from lavaman_rl.data.pairs import PairDataset, collate_pairs, instructions_of


def iterate_batches(model, ds: PairDataset, batch: int, n_batches: int | None, seed: int, device):
    """Yield ``(batch TensorDict on device, goal mask bool [B, N])`` over ``ds`` in order, masks
    drawn from a generator seeded with ``seed`` at the model's mask ratio."""
    from lavaman_rl.modules import sample_mask

    g = torch.Generator().manual_seed(seed)
    p = model.config.patch_size
    n = len(ds) if not n_batches else min(len(ds), n_batches * batch)
    for i in range(0, n, batch):
        b = collate_pairs([ds[j] for j in range(i, min(n, i + batch))]).to(device)
        h, w = b[keys.OBS_IMAGE].shape[-2:]
        mask = sample_mask(b.batch_size[0], (h // p) * (w // p), model.masker.mask_ratio, g).to(device)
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


def _masked_mse(pred: torch.Tensor, target: torch.Tensor, hidden: torch.Tensor) -> torch.Tensor:
    """Per-sample MSE over hidden patches: ``[B, N, P]`` x2, ``[B, N]`` → ``[B]``."""
    err = (pred.float() - target.float()).pow(2).mean(-1)
    w = hidden.float()
    return (err * w).sum(1) / w.sum(1).clamp_min(1.0)


@torch.no_grad()
def evaluate_pretext(model, ds: PairDataset, out_dir: str | os.PathLike | None = None, batch_size: int = 8,
                     n_batches: int | None = None, seed: int = 0, device=None, amp_dtype=None,
                     grid_rows: int = 6) -> dict:
    """Three held-out MSEs (model, copy-start, shuffled instruction); writes results.json + grid.png."""
    from lavaman_rl.train.pretrain import make_batch

    device = torch.device(device) if device is not None else next(model.parameters()).device
    if len(ds) == 0:
        raise ValueError("evaluate_pretext: the held-out set is empty")
    model.eval()
    n_eval = len(ds) if not n_batches else min(len(ds), n_batches * batch_size)
    all_texts = [ds.instruction(i) for i in range(n_eval)]
    shuffled = shuffled_instructions(all_texts, seed)
    sums = {"model_mse": 0.0, "copy_start_mse": 0.0, "shuffled_instruction_mse": 0.0}
    count, offset, grid = 0, 0, []
    ac = dict(device_type=device.type, dtype=amp_dtype or torch.float32, enabled=amp_dtype is not None)
    for b, mask in iterate_batches(model, ds, batch_size, n_batches, seed, device):
        bs = mask.shape[0]
        start, goal, texts = b[keys.OBS_IMAGE], b[keys.GOAL_IMAGE], instructions_of(b)
        target = model.head.target(goal)
        with torch.autocast(**ac):
            td = model(make_batch(start, goal, texts, mask))
            td_shuf = model(make_batch(start, goal, shuffled[offset:offset + bs], mask))
        per = {
            "model_mse": _masked_mse(td.get(keys.GOAL_PATCH_PRED), target, mask),
            "copy_start_mse": _masked_mse(model.head.target(start), target, mask),
            "shuffled_instruction_mse": _masked_mse(td_shuf.get(keys.GOAL_PATCH_PRED), target, mask),
        }
        for k, v in per.items():
            sums[k] += float(v.sum())
        if len(grid) < grid_rows:
            pred = model.head.to_uint8(td.get(keys.GOAL_PRED).float())
            for i in range(min(bs, grid_rows - len(grid))):
                grid.append((start[i].cpu(), goal[i].cpu(), mask[i].cpu(), pred[i].cpu(), texts[i]))
        count += bs
        offset += bs
    res = {k: v / count for k, v in sums.items()}
    res.update({"n_pairs": count, "mask_ratio": float(model.masker.mask_ratio), "seed": seed,
                "shuffled_same_text": sum(a == b for a, b in zip(all_texts, shuffled)),
                "model_beats_copy_start": res["model_mse"] < res["copy_start_mse"],
                "model_beats_shuffled": res["model_mse"] < res["shuffled_instruction_mse"]})
    if out_dir is not None:
        out = Path(out_dir)
        atomic_write_text(out / "results.json", json.dumps(res, indent=1))
        _grid_png(grid, model.config.patch_size, out / "grid.png")
    return res


def _grid_png(rows, patch: int, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lavaman_rl.viz.rerun_log import masked_image

    if not rows:
        return
    cols = ("start", "masked goal (input)", "predicted goal", "true goal")
    h, w = rows[0][0].shape[-2:]
    fig, axes = plt.subplots(len(rows), 4, figsize=(4 * 1.6 * max(1.0, w / h), len(rows) * 1.9), squeeze=False)
    for r, (start, goal, mask, pred, text) in enumerate(rows):
        imgs = (start, masked_image(goal, mask, patch), pred, goal)
        for c, im in enumerate(imgs):
            ax = axes[r][c]
            ax.imshow(im.permute(1, 2, 0).numpy())
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(cols[c], fontsize=8)
        axes[r][0].set_ylabel(text if len(text) < 40 else text[:37] + "...", fontsize=6)
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=90))
    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------
def resolve_checkpoint(ckpt: str | os.PathLike) -> tuple[Path, dict | None]:
    """(directory loadable by ``load_lavaman``, the run's ``run.json`` dict or None)."""
    from lavaman_rl.train.checkpoint import latest_checkpoint

    p = Path(ckpt)
    if not p.exists():
        raise FileNotFoundError(f"ckpt={p} does not exist")
    run_dir = None
    if (p / "run.json").is_file():
        run_dir = p
        p = p / "model" if (p / "model" / "config.json").is_file() else latest_checkpoint(p / "checkpoints")
        if p is None:
            raise FileNotFoundError(f"run {run_dir} has neither model/ nor a checkpoint")
    elif p.parent.name == "checkpoints" and (p.parent.parent / "run.json").is_file():
        run_dir = p.parent.parent
    if not (p / "config.json").is_file():
        raise FileNotFoundError(f"ckpt={p}: expected a run dir, a checkpoint dir or a save_lavaman dir (config.json missing)")
    meta = json.loads((run_dir / "run.json").read_text()) if run_dir else None
    return p, meta


def _parse(argv: list[str]) -> dict:
    out = {}
    for a in argv:
        if "=" not in a:
            raise SystemExit(f"arguments are key=value, got {a!r}\n{__doc__}")
        k, v = a.split("=", 1)
        out[k.lstrip("-")] = v
    return out


def main(argv: list[str] | None = None) -> dict:
    from lavaman_rl.modules import load_lavaman
    from lavaman_rl.train.pretrain import autocast_dtype

    args = _parse(sys.argv[1:] if argv is None else argv)
    if "ckpt" not in args or "data" not in args:
        raise SystemExit(f"need ckpt=... and data=...\n{__doc__}")
    model_dir, meta = resolve_checkpoint(args["ckpt"])
    device = torch.device(args.get("device", "cuda" if torch.cuda.is_available() else "cpu"))
    model = load_lavaman(model_dir, map_location=device)
    cfg = (meta or {}).get("config", {})
    size = tuple(int(s) for s in args["image_size"].split(",")) if "image_size" in args else tuple(model.config.image_size)
    seed = int(args.get("seed", cfg.get("seed", 0)))
    ds = PairDataset(args["data"], image_size=size)
    split = args.get("split", "all" if (meta or {}).get("heldout_root") else "heldout")
    if split == "heldout":
        _, ds = ds.split(float(args.get("val_fraction", cfg.get("val_fraction", 0.1))), seed)
    if "mask_ratio" in args:
        model.masker.mask_ratio = float(args["mask_ratio"])
    out = Path(args.get("out", Path(model_dir) / "pretext"))
    res = evaluate_pretext(model, ds, out, batch_size=int(args.get("batch_size", 8)),
                           n_batches=int(args.get("batches", 0)) or None, seed=seed, device=device,
                           amp_dtype=autocast_dtype(args.get("amp", "auto"), device))
    print(json.dumps(res, indent=1))
    print(f"wrote {out / 'results.json'} and {out / 'grid.png'}")
    return res


if __name__ == "__main__":
    main()

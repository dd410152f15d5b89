"""Pretext-task evaluation of a trained model on held-out pairs, from the command line.

The metrics (model against copy-start, shuffled and empty instruction; changed-patch MSE, change
localisation) are :func:`lavaman_rl.evaluate.pretext_metrics.evaluate_pretext`'s; this module resolves the model and the
pairs and writes ``results.json``, ``grid.png`` and ``pretext.rrd``.

CLI::

    python -m lavaman_rl.evaluate.pretext ckpt=RUN_OR_MODEL_DIR data=PAIR_ROOT [out=DIR]
        [split=heldout|all] [val_fraction=0.1] [seed=0] [batch_size=8] [batches=0] [amp=auto]
        [device=auto] [change_threshold=0.02]

``ckpt`` may be a run directory (uses ``model/`` or the latest checkpoint, and the run's held-out
split from ``run.json``; a run trained with a separate held-out root defaults to ``split=all``), a
checkpoint ``step_*`` directory, a ``save_lavaman`` directory, or a shipped model name
(``tiny-tabletop``).
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

from lavaman_rl.core.checkpoint import latest_checkpoint
from lavaman_rl.core.device import resolve_device
from lavaman_rl.core.precision import autocast_dtype
from lavaman_rl.evaluate.pretext_metrics import evaluate_pretext, summary_table
from lavaman_rl.data.pairs import PairDataset
from lavaman_rl.modules import CHANGE_THRESHOLD, load_lavaman
from lavaman_rl.modules.zoo import SHIPPED, shipped_dir


def resolve_checkpoint(ckpt: str | os.PathLike) -> tuple[Path, dict | None]:
    """(directory loadable by ``load_lavaman``, the run's ``run.json`` dict or None)."""
    if str(ckpt) in SHIPPED:
        return shipped_dir(str(ckpt)), None
    p = Path(ckpt)
    if not p.exists():
        raise FileNotFoundError(f"ckpt={p} does not exist (nor is it a shipped model name: {sorted(SHIPPED)})")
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
    args = _parse(sys.argv[1:] if argv is None else argv)
    if "ckpt" not in args or "data" not in args:
        raise SystemExit(f"need ckpt=... and data=...\n{__doc__}")
    model_dir, meta = resolve_checkpoint(args["ckpt"])
    device = resolve_device(args.get("device", "auto"))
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
                           amp_dtype=autocast_dtype(args.get("amp", "auto"), device),
                           change_threshold=float(args.get("change_threshold", CHANGE_THRESHOLD)))
    print(json.dumps(res, indent=1))
    print(summary_table(res))
    print(f"wrote {out / 'results.json'} and {out / 'grid.png'}")
    return res


if __name__ == "__main__":
    main()

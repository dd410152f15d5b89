"""Referring-expression grounding recipe (paper Table 3(a), OCID-Ref protocol).

    python recipes/grounding_ocid.py                                   # simulated scenes, scratch tiny
    python recipes/grounding_ocid.py +backbones.shipped=tiny-tabletop          # shipped weights by name
    python recipes/grounding_ocid.py +backbones.lavaman=runs/pretrain_goal_image/model
    python recipes/grounding_ocid.py data.root=/data/ocid-ref backbones.lavaman=CKPT  # real OCID-Ref

Writes ``results.json`` ({method: {Minimum, Medium, Maximum, Total: {acc, n}}}), ``results.md`` (the
table), ``predictions.png`` (a few evaluation images with target and predicted boxes) and, per method,
``<method>/metrics.jsonl`` and the box head in ``<method>/`` (``config.json`` + ``model.safetensors``, ``load_box_head``).
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from lavaman_rl.atomic import save_figure
from lavaman_rl.data.grounding import OCIDRefDataset, generate_synthetic
from lavaman_rl.evaluate.grounding import evaluate_grounding, grounding_table
from lavaman_rl.modules import load_lavaman, make_lavaman
from lavaman_rl.modules.zoo import check_backbone_source
from lavaman_rl.train.grounding import train_grounding
from lavaman_rl.train.configs import register_configs
from lavaman_rl.threads import set_threads

register_configs()  # the trainers' config schemas (lavaman_rl.train.configs)


def check_backbone(method: str, spec: str) -> None:
    """``scratch:<preset>``, the name of shipped weights or a ``save_lavaman`` directory."""
    if not spec.startswith("scratch:"):
        check_backbone_source(spec, f"backbones.{method}")


def backbone(spec: str, cfg: DictConfig):
    if spec.startswith("scratch:"):
        torch.manual_seed(cfg.train.seed)
        return make_lavaman(spec.split(":", 1)[1], text_encoder=cfg.text_encoder, image_size=tuple(cfg.image_size))
    return load_lavaman(spec)


def plot_predictions(dataset, preds: torch.Tensor, png: Path, n: int = 8) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lavaman_rl import keys

    idx = np.linspace(0, len(dataset) - 1, min(n, len(dataset))).astype(int)
    fig, axes = plt.subplots(2, (len(idx) + 1) // 2, figsize=(3.2 * ((len(idx) + 1) // 2), 6.4), squeeze=False)
    for ax, i in zip(axes.flat, idx):
        s = dataset[int(i)]
        img = s[keys.OBS_IMAGE].permute(1, 2, 0).numpy()
        h, w = img.shape[:2]
        ax.imshow(img)
        for box, colour in ((s[keys.GROUNDING_BOX], "lime"), (preds[i], "red")):
            x1, y1, x2, y2 = (box * torch.tensor([w, h, w, h])).tolist()
            ax.add_patch(plt.Rectangle((x1, y1), x2 - x1, y2 - y1, fill=False, color=colour, lw=2))
        ax.set_title(s[keys.INSTRUCTION][:48], fontsize=7)
        ax.axis("off")
    for ax in list(axes.flat)[len(idx):]:
        ax.axis("off")
    fig.suptitle("green: target, red: prediction", fontsize=9)
    fig.tight_layout()
    save_figure(fig, png, dpi=90)


@hydra.main(config_path="config", config_name="grounding_ocid", version_base=None)
def main(cfg: DictConfig) -> dict:
    set_threads(cfg.threads)
    for method, spec in cfg.backbones.items():  # every backbone checked before any is trained
        check_backbone(method, str(spec))
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    root = cfg.data.root
    if root is None:
        g, root = cfg.data.generate, out / "data"
        generate_synthetic(root, cfg.data.train_split, g.train_scenes, seed0=0, object_split=g.object_split,
                           per_scene=g.per_scene, workers=g.workers)
        generate_synthetic(root, cfg.data.eval_split, g.eval_scenes, seed0=1_000_000, object_split=g.object_split,
                           per_scene=g.per_scene, workers=g.workers)
    gcfg = OmegaConf.to_object(cfg.train)
    results, preds = {}, None
    for method, spec in cfg.backbones.items():
        model = backbone(str(spec), cfg)
        size = tuple(model.config.image_size)
        train_set = OCIDRefDataset(root, cfg.data.train_split, image_size=size)
        eval_set = OCIDRefDataset(root, cfg.data.eval_split, image_size=size)
        bb, head = train_grounding(model, train_set, gcfg, out / method)
        results[method], preds = evaluate_grounding(bb, head, eval_set)
        print(f"{method}: {json.dumps({k: round(v['acc'], 3) for k, v in results[method].items()})}")
    (out / "results.json").write_text(json.dumps(results, indent=2))
    table = grounding_table(results)
    (out / "results.md").write_text(table + "\n")
    plot_predictions(eval_set, preds, out / "predictions.png")
    print(f"\nReferring-expression grounding, accuracy at IoU >= 0.25 ({len(eval_set)} {cfg.data.eval_split} "
          f"expressions, {len(train_set)} for training)\n{table}\nwrote {out / 'results.json'}")
    return results


if __name__ == "__main__":
    main()

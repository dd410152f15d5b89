"""Accuracy at IoU >= 0.25 per clutter level, the OCID-Ref metric (paper Table 3(a)), and its table."""

from __future__ import annotations

import torch

from lavaman_rl import keys
from lavaman_rl.data.grounding import CLUTTER_NAMES, backbone_features
from lavaman_rl.modules.heads.grounding import box_iou

IOU_THRESHOLD = 0.25


def accuracy_by_clutter(pred: torch.Tensor, target: torch.Tensor, clutter: torch.Tensor,
                        threshold: float = IOU_THRESHOLD) -> dict:
    """``{Minimum, Medium, Maximum, Total: {"acc", "n"}}`` from boxes ``[n, 4]`` and levels ``[n]``."""
    hit = box_iou(pred, target) >= threshold
    out = {}
    for level, name in enumerate(CLUTTER_NAMES):
        sel = clutter == level
        out[name] = {"acc": float(hit[sel].float().mean()) if sel.any() else float("nan"), "n": int(sel.sum())}
    out["Total"] = {"acc": float(hit.float().mean()), "n": int(hit.numel())}
    return out


@torch.no_grad()
def predict_boxes(backbone, head, dataset, batch: int = 32) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Runs the backbone + head over ``dataset``: predicted boxes ``[n, 4]``, target boxes ``[n, 4]``
    and clutter levels ``[n]``, in dataset order."""
    backbone.eval()
    head.eval()
    feats = backbone_features(backbone, dataset, batch=batch, desc="evaluate")
    dev = next(head.parameters()).device
    pred = torch.cat([head(feats[i:i + batch].clone().to(dev)).get(keys.GROUNDING_PRED).cpu()
                      for i in range(0, len(feats), batch)])
    return pred, feats.get(keys.GROUNDING_BOX), feats.get(keys.GROUNDING_CLUTTER)


def evaluate_grounding(backbone, head, dataset, batch: int = 32) -> tuple[dict, torch.Tensor]:
    """Runs the backbone + head over ``dataset``; returns (accuracy table, predicted boxes ``[n, 4]``)."""
    pred, target, clutter = predict_boxes(backbone, head, dataset, batch)
    return accuracy_by_clutter(pred, target, clutter), pred


def grounding_table(results: dict[str, dict]) -> str:
    """Markdown table in the layout of paper Table 3(a): one row per method."""
    cols = [*CLUTTER_NAMES, "Total"]
    lines = ["| Method | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
    for method, acc in results.items():
        lines.append(f"| {method} | " + " | ".join(f"{acc[c]['acc']:.2f}" for c in cols) + " |")
    return "\n".join(lines)

"""Box-regression head for referring-expression grounding (paper appendix "Referring Expression
Grounding": "a shallow MLP as detection head to regress the bounding box directly").

The fused start tokens already carry the instruction (bi-directional fusion), so the head pools them
with one attention query made from the fused text (mean over real tokens), concatenates the pooled
image feature with that text summary and regresses ``(cx, cy, w, h)`` through a 2-layer MLP and a
sigmoid; the output is the normalised box ``(x1, y1, x2, y2)`` written to ``GROUNDING_PRED [B, 4]``.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from lavaman_rl import keys
from lavaman_rl.atomic import read_json

from ..pretrained import CONFIG_NAME, Pretrained, read_weights
from ..vit import attend

__all__ = ["BoxHead", "make_box_head", "save_box_head", "load_box_head", "box_iou", "giou_loss"]


class BoxHead(Pretrained, nn.Module):
    """``forward(fused [B,N,D], fused_text [B,L,Dt], text_mask [B,L]) -> box [B, 4]`` (normalised
    xyxy). ``text_width`` Dt defaults to ``width`` D (fusion that projects the text to D); the
    bi-attention fusion of ``ref``/``b16`` keeps the text at its own width."""

    def __init__(self, width: int, hidden: int = 256, heads: int = 4, text_width: int | None = None):
        super().__init__()
        if width % heads:
            raise ValueError(f"width {width} is not divisible by heads {heads}")
        self.heads = heads
        self.width, self.text_width = width, text_width or width
        self.q = nn.Linear(self.text_width, width)
        self.kv = nn.Linear(width, 2 * width)
        self.mlp = nn.Sequential(nn.LayerNorm(width + self.text_width), nn.Linear(width + self.text_width, hidden),
                                 nn.GELU(), nn.Linear(hidden, 4))

    def pretrained_config(self) -> dict:
        return {"width": self.width, "hidden": self.mlp[1].out_features, "heads": self.heads,
                "text_width": self.text_width}

    @classmethod
    def from_config(cls, config: dict, directory: Path, map_location="cpu") -> "BoxHead":
        return cls(**config)

    def forward(self, fused: torch.Tensor, fused_text: torch.Tensor, text_mask: torch.Tensor) -> torch.Tensor:
        if (fused.ndim != 3 or fused_text.ndim != 3 or fused.shape[-1] != self.width
                or fused_text.shape[-1] != self.text_width):
            raise ValueError(f"fused [B,N,{self.width}] and fused_text [B,L,{self.text_width}] expected, "
                             f"got {list(fused.shape)}, {list(fused_text.shape)}")
        m = text_mask.to(fused_text.dtype)[..., None]
        text = (fused_text * m).sum(1) / m.sum(1).clamp_min(1.0)  # [B, D]
        k, v = self.kv(fused).chunk(2, dim=-1)
        pooled = attend(self.q(text)[:, None], k, v, self.heads, None)[:, 0]  # [B, D]
        cx, cy, w, hh = torch.sigmoid(self.mlp(torch.cat([pooled, text], -1))).unbind(-1)
        return torch.stack([cx - w / 2, cy - hh / 2, cx + w / 2, cy + hh / 2], -1).clamp(0.0, 1.0)


def _as_module(box: BoxHead) -> TensorDictModule:
    return TensorDictModule(box, in_keys=[keys.FUSED, keys.FUSED_TEXT, keys.TEXT_VALID], out_keys=[keys.GROUNDING_PRED])


def make_box_head(width: int, hidden: int = 256, heads: int = 4, text_width: int | None = None) -> TensorDictModule:
    """:class:`BoxHead` reading ``FUSED``, ``FUSED_TEXT``, ``TEXT_VALID`` and writing ``GROUNDING_PRED``."""
    return _as_module(BoxHead(width, hidden, heads, text_width))


_LEGACY_CONFIG, _LEGACY_WEIGHTS = "box_head.json", "box_head.safetensors"  # the layout before save_pretrained


def save_box_head(head: TensorDictModule, directory: str | os.PathLike) -> Path:
    """``head.module.save_pretrained(directory)``: ``config.json`` (its sizes) + ``model.safetensors``."""
    return head.module.save_pretrained(directory)


def load_box_head(directory: str | os.PathLike, map_location: str = "cpu") -> TensorDictModule:
    """The head :func:`save_box_head` wrote to ``directory`` (or the earlier ``box_head.json`` +
    ``box_head.safetensors`` layout), as the ``TensorDictModule`` of :func:`make_box_head`."""
    d = Path(directory)
    if not (d / CONFIG_NAME).is_file() and (d / _LEGACY_CONFIG).is_file():
        box = BoxHead(**read_json(d / _LEGACY_CONFIG, "box head config"))
        box.load_pretrained_state(read_weights(d, map_location, _LEGACY_WEIGHTS), d)
        return _as_module(box.to(map_location))
    return _as_module(BoxHead.from_pretrained(d, map_location))


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of matching boxes ``[..., 4]`` (xyxy) → ``[...]``."""
    lt, rb = torch.maximum(a[..., :2], b[..., :2]), torch.minimum(a[..., 2:], b[..., 2:])
    inter = (rb - lt).clamp_min(0).prod(-1)
    area = lambda x: (x[..., 2:] - x[..., :2]).clamp_min(0).prod(-1)  # noqa: E731
    return inter / (area(a) + area(b) - inter).clamp_min(1e-9)


def giou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean ``1 - GIoU`` of matching boxes ``[B, 4]`` (xyxy)."""
    iou = box_iou(pred, target)
    lt, rb = torch.minimum(pred[..., :2], target[..., :2]), torch.maximum(pred[..., 2:], target[..., 2:])
    hull = (rb - lt).clamp_min(0).prod(-1).clamp_min(1e-9)
    area = lambda x: (x[..., 2:] - x[..., :2]).clamp_min(0).prod(-1)  # noqa: E731
    inter = iou * (area(pred) + area(target)) / (1 + iou)
    union = area(pred) + area(target) - inter
    return (1 - (iou - (hull - union) / hull)).mean()

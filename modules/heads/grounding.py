"""Box heads for referring-expression grounding (paper appendix "Referring Expression Grounding": "a
shallow MLP as detection head to regress the bounding box directly"). Two kinds, each owning its loss:

- :class:`BoxHead` (``head="pool"``): one attention query made from the fused text (mean over real
  tokens) pools the fused start tokens; the pooled feature and the text summary go through a 2-layer
  MLP and a sigmoid to ``(cx, cy, w, h)``.
- :class:`TokenBoxHead` (``head="token"``): the same shallow MLP applied to every fused image token,
  modulated by the text summary, scores the token as the referred object's centre and regresses the
  box around that token's own cell of the patch grid (the one-stage grounding design of dense
  detectors). Inputs are standardised per feature first (a ``BatchNorm1d`` without affine
  parameters, as R3M's policy head has): frozen fused tokens share one large offset.

Both write the normalised box ``(x1, y1, x2, y2)`` to ``GROUNDING_PRED [B, 4]``.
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

__all__ = ["BoxHead", "TokenBoxHead", "HEAD_KINDS", "make_box_head", "make_token_box_head", "make_grounding_head",
           "save_box_head", "load_box_head", "box_iou", "box_loss", "giou_loss"]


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

    out_keys = (keys.GROUNDING_PRED,)

    @staticmethod
    def loss(td, giou_weight: float = 1.0) -> torch.Tensor:
        """:func:`box_loss` of ``GROUNDING_PRED`` against ``GROUNDING_BOX``."""
        return box_loss(td.get(keys.GROUNDING_PRED), td.get(keys.GROUNDING_BOX), giou_weight)


class TokenBoxHead(Pretrained, nn.Module):
    """``forward(fused [B,N,D], fused_text [B,L,Dt], text_mask [B,L]) -> (box [B,4], logits [B,N],
    token_boxes [B,N,4])``. ``grid`` (rows, cols) is the patch grid of the fused tokens (N = rows ·
    cols, row-major; a leading cls token is dropped). Token n proposes a box whose centre lies within
    one cell of its own cell's centre; ``box`` is the proposal of the highest-scoring token."""

    def __init__(self, width: int, grid: tuple[int, int], hidden: int = 256, text_width: int | None = None):
        super().__init__()
        self.width, self.text_width = width, text_width or width
        self.grid = (int(grid[0]), int(grid[1]))
        rows, cols = self.grid
        ys, xs = torch.meshgrid((torch.arange(rows) + 0.5) / rows, (torch.arange(cols) + 0.5) / cols, indexing="ij")
        self.register_buffer("centres", torch.stack([xs.flatten(), ys.flatten()], -1), persistent=False)  # [N, 2] (cx, cy)
        self.register_buffer("cell", torch.tensor([1.0 / cols, 1.0 / rows]), persistent=False)
        self.image_norm = nn.BatchNorm1d(width, affine=False)
        self.text_norm = nn.BatchNorm1d(self.text_width, affine=False)
        self.image_in, self.text_in = nn.Linear(width, hidden), nn.Linear(self.text_width, hidden)
        self.mlp = nn.Sequential(nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, 5))

    def pretrained_config(self) -> dict:
        return {"width": self.width, "grid": list(self.grid), "hidden": self.image_in.out_features,
                "text_width": self.text_width}

    @classmethod
    def from_config(cls, config: dict, directory: Path, map_location="cpu") -> "TokenBoxHead":
        return cls(**{**config, "grid": tuple(config["grid"])})

    def forward(self, fused: torch.Tensor, fused_text: torch.Tensor, text_mask: torch.Tensor):
        n = self.grid[0] * self.grid[1]
        if fused.ndim == 3 and fused.shape[1] == n + 1:  # cls token first (the reference presets)
            fused = fused[:, 1:]
        if (fused.ndim != 3 or fused.shape[1:] != (n, self.width) or fused_text.ndim != 3
                or fused_text.shape[-1] != self.text_width):
            raise ValueError(f"fused [B,{n},{self.width}] (a {self.grid[0]}x{self.grid[1]} patch grid) and fused_text "
                             f"[B,L,{self.text_width}] expected, got {list(fused.shape)}, {list(fused_text.shape)}")
        b = fused.shape[0]
        image = self.image_norm(fused.reshape(b * n, self.width)).reshape(b, n, self.width)
        m = text_mask.to(fused_text.dtype)[..., None]
        text = self.text_norm((fused_text * m).sum(1) / m.sum(1).clamp_min(1.0))  # [B, Dt]
        x, t = self.image_in(image), self.text_in(text)[:, None]
        out = self.mlp(x * t + x + t)  # [B, N, 5]: logit, centre offset (2), size (2)
        centre = self.centres + torch.tanh(out[..., 1:3]) * self.cell
        half = torch.sigmoid(out[..., 3:5]) / 2
        token_boxes = torch.cat([centre - half, centre + half], -1).clamp(0.0, 1.0)
        logits = out[..., 0]
        box = token_boxes[torch.arange(b, device=fused.device), logits.argmax(1)]
        return box, logits, token_boxes

    out_keys = (keys.GROUNDING_PRED, keys.GROUNDING_TOKEN_LOGITS, keys.GROUNDING_TOKEN_BOXES)

    def target_token(self, box: torch.Tensor) -> torch.Tensor:
        """Index ``[B]`` of the grid cell holding the centre of each box ``[B, 4]`` (normalised xyxy)."""
        rows, cols = self.grid
        c = (box[:, :2] + box[:, 2:]) / 2
        return (c[:, 1] * rows).long().clamp(0, rows - 1) * cols + (c[:, 0] * cols).long().clamp(0, cols - 1)

    def loss(self, td, giou_weight: float = 1.0) -> torch.Tensor:
        """Cross-entropy of the token scores against the cell holding the target box's centre, plus L1 +
        ``giou_weight`` · (1 − GIoU) of that cell's proposal against the target box."""
        target = td.get(keys.GROUNDING_BOX)
        token = self.target_token(target)
        proposal = td.get(keys.GROUNDING_TOKEN_BOXES)[torch.arange(len(token), device=token.device), token]
        return nn.functional.cross_entropy(td.get(keys.GROUNDING_TOKEN_LOGITS), token) + box_loss(proposal, target, giou_weight)


HEAD_KINDS = {"pool": BoxHead, "token": TokenBoxHead}


def _as_module(box: BoxHead | TokenBoxHead) -> TensorDictModule:
    return TensorDictModule(box, in_keys=[keys.FUSED, keys.FUSED_TEXT, keys.TEXT_VALID], out_keys=list(box.out_keys))


def make_box_head(width: int, hidden: int = 256, heads: int = 4, text_width: int | None = None) -> TensorDictModule:
    """:class:`BoxHead` reading ``FUSED``, ``FUSED_TEXT``, ``TEXT_VALID`` and writing ``GROUNDING_PRED``."""
    return _as_module(BoxHead(width, hidden, heads, text_width))


def make_token_box_head(width: int, grid: tuple[int, int], hidden: int = 256,
                        text_width: int | None = None) -> TensorDictModule:
    """:class:`TokenBoxHead` reading ``FUSED``, ``FUSED_TEXT``, ``TEXT_VALID``; writing ``GROUNDING_PRED``,
    ``GROUNDING_TOKEN_LOGITS`` and ``GROUNDING_TOKEN_BOXES``."""
    return _as_module(TokenBoxHead(width, grid, hidden, text_width))


def make_grounding_head(kind: str, config, hidden: int = 256) -> TensorDictModule:
    """The ``kind`` (``"pool"`` | ``"token"``) head for a backbone of ``config`` (a ``LavaManConfig``): the
    fused text is at the image width after the ``cross`` fusion, at the text width after ``biattn``."""
    if kind not in HEAD_KINDS:
        raise ValueError(f"grounding head must be one of {sorted(HEAD_KINDS)}, got {kind!r}")
    text_width = config.width if config.fusion_block == "cross" else config.text_dim
    if kind == "token":
        return make_token_box_head(config.width, config.grid, hidden=hidden, text_width=text_width)
    return make_box_head(config.width, hidden=hidden, text_width=text_width)


_LEGACY_CONFIG, _LEGACY_WEIGHTS = "box_head.json", "box_head.safetensors"  # the layout before save_pretrained


def save_box_head(head: TensorDictModule, directory: str | os.PathLike) -> Path:
    """``head.module.save_pretrained(directory)``: ``config.json`` (its kind and sizes) + ``model.safetensors``."""
    return head.module.save_pretrained(directory)


def load_box_head(directory: str | os.PathLike, map_location: str = "cpu") -> TensorDictModule:
    """The head :func:`save_box_head` wrote to ``directory``, of the kind its ``config.json`` names (or
    the earlier ``box_head.json`` + ``box_head.safetensors`` layout of :class:`BoxHead`), as the
    ``TensorDictModule`` of :func:`make_grounding_head`."""
    d = Path(directory)
    if not (d / CONFIG_NAME).is_file() and (d / _LEGACY_CONFIG).is_file():
        box = BoxHead(**read_json(d / _LEGACY_CONFIG, "box head config"))
        box.load_pretrained_state(read_weights(d, map_location, _LEGACY_WEIGHTS), d)
        return _as_module(box.to(map_location))
    kind = read_json(d / CONFIG_NAME, "box head config").get("model_type") if (d / CONFIG_NAME).is_file() else None
    cls = {c.__name__: c for c in HEAD_KINDS.values()}.get(kind, BoxHead)  # from_pretrained names a missing or foreign config
    return _as_module(cls.from_pretrained(d, map_location))


def box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """IoU of matching boxes ``[..., 4]`` (xyxy) → ``[...]``."""
    lt, rb = torch.maximum(a[..., :2], b[..., :2]), torch.minimum(a[..., 2:], b[..., 2:])
    inter = (rb - lt).clamp_min(0).prod(-1)
    area = lambda x: (x[..., 2:] - x[..., :2]).clamp_min(0).prod(-1)  # noqa: E731
    return inter / (area(a) + area(b) - inter).clamp_min(1e-9)


def box_loss(pred: torch.Tensor, target: torch.Tensor, giou_weight: float = 1.0) -> torch.Tensor:
    """L1 + ``giou_weight`` · (1 − GIoU) of matching boxes ``[B, 4]`` (normalised xyxy)."""
    return nn.functional.l1_loss(pred, target) + giou_weight * giou_loss(pred, target)


def giou_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean ``1 - GIoU`` of matching boxes ``[B, 4]`` (xyxy)."""
    iou = box_iou(pred, target)
    lt, rb = torch.minimum(pred[..., :2], target[..., :2]), torch.maximum(pred[..., 2:], target[..., 2:])
    hull = (rb - lt).clamp_min(0).prod(-1).clamp_min(1e-9)
    area = lambda x: (x[..., 2:] - x[..., :2]).clamp_min(0).prod(-1)  # noqa: E731
    inter = iou * (area(pred) + area(target)) / (1 + iou)
    union = area(pred) + area(target) - inter
    return (1 - (iou - (hull - union) / hull)).mean()

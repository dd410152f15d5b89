"""Goal-image head (paper Sec. 3.1: a one-layer fully connected head, appendix "Backbone
architecture"): a linear map per patch to ``p*p*3`` pixel values, unpatchified to ``GOAL_PRED``.

Pixels live in the model's normalised space (see :mod:`lavaman_rl.modules.pixels`);
:meth:`GoalImageHead.to_uint8` converts predictions back to images. The loss is the MSE on the hidden
goal patches (MAE), optionally against per-patch normalised targets (``norm_pix_loss``).

``residual=True`` predicts the goal patch as the start-image patch (normalised) plus the linear
output, whose weights start at zero: the untrained head equals the "copy the start image" baseline
and training learns only the change the instruction causes. The paper's head predicts pixels
directly (the default).

**Changed patches.** Between a start and a goal image of a tabletop step only the moved object's
patches change (about 4 % of the patches at 16 px, 160×80). :func:`changed_patches` marks a patch as
changed when the mean absolute pixel difference of the pair exceeds ``threshold`` (in [0, 1] units,
default :data:`CHANGE_THRESHOLD`). ``changed_weight > 0`` gives those hidden patches ``1 +
changed_weight`` times the weight of the others in the loss (the paper's loss is the plain MSE,
``changed_weight = 0``).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from lavaman_rl import keys
from ..pixels import check_image, denormalize, normalize


def patchify(img: torch.Tensor, p: int) -> torch.Tensor:
    """``[B, C, H, W]`` → ``[B, N, p*p*C]`` (row-major patches, pixel order (py, px, c))."""
    b, c, h, w = img.shape
    x = img.reshape(b, c, h // p, p, w // p, p)
    return x.permute(0, 2, 4, 3, 5, 1).reshape(b, (h // p) * (w // p), p * p * c)


CHANGE_THRESHOLD = 0.02  # mean |goal - start| per patch, pixels in [0, 1] (docs/pretraining.md)


def changed_patches(start: torch.Tensor, goal: torch.Tensor, patch: int,
                    threshold: float = CHANGE_THRESHOLD) -> torch.Tensor:
    """uint8 ``[B,3,H,W]`` ×2 → bool ``[B, N]``: patches whose mean absolute pixel change (in [0, 1]
    units) exceeds ``threshold``."""
    if start.shape != goal.shape:
        raise ValueError(f"start {tuple(start.shape)} and goal {tuple(goal.shape)} must have the same shape")
    diff = (goal.float() - start.float()).abs() / 255.0
    return patchify(diff, patch).mean(-1) > threshold


def unpatchify(x: torch.Tensor, p: int, grid: tuple[int, int], c: int = 3) -> torch.Tensor:
    """``[B, N, p*p*C]`` → ``[B, C, gh*p, gw*p]``; inverse of :func:`patchify`."""
    b = x.shape[0]
    gh, gw = grid
    x = x.reshape(b, gh, gw, p, p, c)
    return x.permute(0, 5, 1, 3, 2, 4).reshape(b, c, gh * p, gw * p)


class GoalImageHead(TensorDictModuleBase):
    """Reads ``DECODED [B,N,Dd]`` (and ``OBS_IMAGE`` for the grid), writes ``GOAL_PATCH_PRED
    [B,N,p*p*3]`` and ``GOAL_PRED [B,3,H,W]``."""

    in_keys = [keys.DECODED, keys.OBS_IMAGE]
    out_keys = [keys.GOAL_PATCH_PRED, keys.GOAL_PRED]

    def __init__(self, dim: int, patch: int, pixel_norm: str = "imagenet", norm_pix_loss: bool = False,
                 residual: bool = False, changed_weight: float = 0.0, change_threshold: float = CHANGE_THRESHOLD):
        super().__init__()
        if residual and norm_pix_loss:
            raise ValueError("goal_residual=True predicts start + change in pixel space and cannot be combined "
                             "with norm_pix_loss=True (per-patch normalised targets); set one of them to False")
        self.patch = patch
        self.pixel_norm = pixel_norm
        self.norm_pix_loss = norm_pix_loss
        self.residual = residual
        if changed_weight < 0:
            raise ValueError(f"changed_weight must be >= 0, got {changed_weight}")
        self.changed_weight = float(changed_weight)
        self.change_threshold = float(change_threshold)
        self.proj = nn.Linear(dim, patch * patch * 3)
        self.reset_residual()

    def reset_residual(self) -> None:
        """Zeroes the final linear when ``residual`` (untrained prediction = start image); no-op otherwise."""
        if self.residual:
            nn.init.zeros_(self.proj.weight)
            nn.init.zeros_(self.proj.bias)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        h, w = td.get(keys.OBS_IMAGE).shape[-2:]
        pred = self.proj(td.get(keys.DECODED))
        if self.residual:  # start patches [B,N,p*p*3] + predicted change, summed in fp32 (exact copy under bf16)
            start = td.get(keys.OBS_IMAGE)
            check_image(start, "start image OBS_IMAGE")
            pred = patchify(normalize(start, self.pixel_norm), self.patch).float() + pred.float()
        td.set(keys.GOAL_PATCH_PRED, pred)
        td.set(keys.GOAL_PRED, unpatchify(pred, self.patch, (h // self.patch, w // self.patch)))
        return td

    def target(self, goal: torch.Tensor) -> torch.Tensor:
        """uint8 goal ``[B,3,H,W]`` → regression target ``[B,N,p*p*3]`` (per-patch normalised when
        ``norm_pix_loss``)."""
        t = patchify(normalize(goal, self.pixel_norm), self.patch)
        if self.norm_pix_loss:
            t = (t - t.mean(-1, keepdim=True)) / (t.var(-1, keepdim=True) + 1e-6).sqrt()
        return t

    def loss(self, td: TensorDictBase) -> torch.Tensor:
        """Scalar MSE over the hidden goal patches (all patches when none is hidden), changed patches
        weighted ``1 + changed_weight``. Needs ``GOAL_IMAGE``, ``GOAL_HIDDEN``, ``GOAL_PATCH_PRED`` (and
        ``OBS_IMAGE`` when ``changed_weight > 0``)."""
        goal = td.get(keys.GOAL_IMAGE, None)
        if goal is None:
            raise KeyError(f"the goal-image loss needs the goal image {keys.GOAL_IMAGE!r} in the input")
        check_image(goal, "goal image GOAL_IMAGE")
        pred = td.get(keys.GOAL_PATCH_PRED).float()
        err = (pred - self.target(goal)).pow(2).mean(-1)
        hidden = td.get(keys.GOAL_HIDDEN)
        w = hidden.float() if bool(hidden.any()) else torch.ones_like(err)
        if self.changed_weight > 0:
            changed = changed_patches(td.get(keys.OBS_IMAGE), goal, self.patch, self.change_threshold)
            w = w * (1.0 + self.changed_weight * changed.float())
        return (err * w).sum() / w.sum()

    def to_uint8(self, goal_pred: torch.Tensor) -> torch.Tensor:
        """``GOAL_PRED`` float ``[B,3,H,W]`` → uint8 image (meaningful with ``norm_pix_loss=False``)."""
        return denormalize(goal_pred, self.pixel_norm)

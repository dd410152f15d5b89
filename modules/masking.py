"""Asymmetric masking: a boolean goal mask ``[B, N]`` (True = hidden) with an exact hidden count.

The goal image is masked, the start image is not (paper Sec. 3.1). Token order is never changed:
the mask is boolean and the encoder gathers visible tokens in their original order.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from lavaman_rl import keys
from .vit import grid_of


MASK_RULES = ("round", "reference")


def hidden_count(ratio: float, n: int, rule: str = "round") -> int:
    """Number of hidden patches of ``n`` at ``ratio``: ``"round"`` hides ``round(ratio * n)`` (half
    rounds up; the project's presets); ``"reference"`` keeps ``int(n * (1 - ratio))`` visible, as the
    reference code does (196 patches at 0.95: 187 hidden, where ``"round"`` hides 186)."""
    if rule == "round":
        return int(math.floor(ratio * n + 0.5))
    if rule == "reference":
        return n - int(n * (1 - ratio))
    raise ValueError(f"mask rule: expected one of {MASK_RULES}, got {rule!r}")


def sample_mask(batch: int, n: int, ratio: float, generator: torch.Generator | None = None,
                device: torch.device | str | None = None, rule: str = "round") -> torch.Tensor:
    """Bool ``[batch, n]`` with exactly ``hidden_count(ratio, n, rule)`` True (hidden) entries per row,
    chosen uniformly at random; the same generator state gives the same mask."""
    if not 0.0 <= float(ratio) <= 1.0:
        raise ValueError(f"mask ratio must be in [0, 1], got {ratio}")
    k = hidden_count(float(ratio), n, rule)
    gen_device = generator.device if generator is not None else device
    noise = torch.rand(batch, n, generator=generator, device=gen_device)
    idx = noise.argsort(dim=1)[:, :k]
    mask = torch.zeros(batch, n, dtype=torch.bool, device=gen_device)
    mask.scatter_(1, idx, True)
    return mask.to(device) if device is not None else mask


class GoalMasker(TensorDictModuleBase):
    """Writes ``GOAL_HIDDEN`` bool ``[B, N]`` (True = hidden).

    * ``GOAL_HIDDEN`` already in the input: validated and kept (not resampled).
    * no ``GOAL_IMAGE``: fully masked (inference).
    * otherwise: ``hidden_count(mask_ratio, N, mask_rule)`` hidden per row, drawn from ``generator``
      when set.

    ``mask_start_ratio > 0`` (ablation "no asymmetric masking", paper Fig. 6a) also writes
    ``START_HIDDEN`` with that ratio, only when a goal image is present (pre-training).
    """

    in_keys = [keys.OBS_IMAGE, keys.GOAL_IMAGE, keys.GOAL_HIDDEN]
    out_keys = [keys.GOAL_HIDDEN, keys.START_HIDDEN]

    def __init__(self, patch: int, mask_ratio: float = 0.95, mask_start_ratio: float = 0.0,
                 generator: torch.Generator | None = None, mask_rule: str = "round"):
        super().__init__()
        hidden_count(mask_ratio, 1, mask_rule)  # validates the rule
        self.patch = patch
        self.mask_ratio = mask_ratio
        self.mask_rule = mask_rule
        self.mask_start_ratio = mask_start_ratio
        self.generator = generator

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        img = td.get(keys.OBS_IMAGE)
        gh, gw = grid_of(img, self.patch, "OBS_IMAGE")
        b, n, dev = img.shape[0], gh * gw, img.device
        mask = td.get(keys.GOAL_HIDDEN, None)
        has_goal = keys.GOAL_IMAGE in td.keys(include_nested=True)
        if mask is not None:
            if mask.dtype != torch.bool or tuple(mask.shape) != (b, n):
                raise ValueError(f"GOAL_HIDDEN must be bool [B, N] = [{b}, {n}], got {mask.dtype} {list(mask.shape)}")
            if not has_goal and not bool(mask.all()):
                raise ValueError("GOAL_HIDDEN marks visible goal patches but the input has no GOAL_IMAGE")
        elif not has_goal:
            mask = torch.ones(b, n, dtype=torch.bool, device=dev)
        else:
            mask = sample_mask(b, n, self.mask_ratio, self.generator, dev, self.mask_rule)
        td.set(keys.GOAL_HIDDEN, mask)
        if self.mask_start_ratio > 0 and has_goal and keys.START_HIDDEN not in td.keys(include_nested=True):
            if self.mask_start_ratio >= 1.0:
                raise ValueError("mask_start_ratio must be < 1 (the start image needs visible patches)")
            td.set(keys.START_HIDDEN, sample_mask(b, n, self.mask_start_ratio, self.generator, dev))
        return td

"""Pixel normalisation shared by the encoder (inputs) and the goal-image head (targets, outputs).

Three spaces (``LavaManConfig.pixel_norm``):

* ``"imagenet"`` (default): ``(x / 255 - mean) / std`` with the ImageNet mean/std used by ViT/MAE.
* ``"centered"``: ``x / 255 - 0.5``, i.e. [0, 1] shifted to [-0.5, 0.5].
* ``"clip"``: ``(x / 255 - mean) / std`` with CLIP's image mean/std (the reference code's
  pre-training and fine-tuning normalisation; the ``ref`` and ``b16`` presets).
"""

from __future__ import annotations

from functools import lru_cache

import torch

_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)
_CLIP_MEAN = (0.48145466, 0.4578275, 0.40821073)
_CLIP_STD = (0.26862954, 0.26130258, 0.27577711)
PIXEL_NORMS = ("imagenet", "centered", "clip")


def _stats(kind: str, ref: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """float32 mean, std ``[3, 1, 1]`` on ``ref``'s device (built once per kind and device)."""
    return _stats_on(kind, ref.device)


@lru_cache(maxsize=None)
def _stats_on(kind: str, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    if kind == "imagenet":
        mean, std = _MEAN, _STD
    elif kind == "centered":
        mean, std = (0.5, 0.5, 0.5), (1.0, 1.0, 1.0)
    elif kind == "clip":
        mean, std = _CLIP_MEAN, _CLIP_STD
    else:
        raise ValueError(f"pixel_norm must be one of {PIXEL_NORMS}, got {kind!r}")
    shape = (3, 1, 1)
    return (
        torch.tensor(mean, device=device, dtype=torch.float32).view(shape),
        torch.tensor(std, device=device, dtype=torch.float32).view(shape),
    )


def check_image(img: torch.Tensor, name: str) -> None:
    """Raise a clear error unless ``img`` is uint8 ``[B, 3, H, W]``."""
    if not isinstance(img, torch.Tensor) or img.dtype != torch.uint8 or img.ndim != 4 or img.shape[1] != 3:
        got = f"{img.dtype} {tuple(img.shape)}" if isinstance(img, torch.Tensor) else type(img).__name__
        raise ValueError(f"{name} must be a uint8 tensor [B, 3, H, W], got {got}")


def normalize(img: torch.Tensor, kind: str = "imagenet") -> torch.Tensor:
    """uint8 ``[B, 3, H, W]`` → float32 ``[B, 3, H, W]`` in the normalised pixel space."""
    mean, std = _stats(kind, img)
    return (img.float() / 255.0 - mean) / std


def denormalize(x: torch.Tensor, kind: str = "imagenet") -> torch.Tensor:
    """Normalised float ``[B, 3, H, W]`` → uint8 ``[B, 3, H, W]`` (rounded, clamped to [0, 255])."""
    mean, std = _stats(kind, x)
    return ((x.float() * std + mean) * 255.0).round().clamp(0, 255).to(torch.uint8)

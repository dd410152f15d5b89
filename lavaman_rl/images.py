"""uint8 image helpers shared by the data layer and the networks (imports nothing of the project)."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def resize_uint8(img: torch.Tensor, size: tuple[int, int] | None) -> torch.Tensor:
    """Resize uint8 ``[..., 3, H, W]`` to ``size`` (bilinear, antialiased); no-op when equal or None."""
    if size is None or tuple(img.shape[-2:]) == tuple(size):
        return img
    x = img.float().reshape(-1, *img.shape[-3:])
    x = F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=False, antialias=True)
    return x.round_().clamp_(0, 255).to(torch.uint8).reshape(*img.shape[:-2], *size)

"""CLIPort's transport as a place head: rotated crops around the pick, cross-correlated with a key map.

CLIPort (``cliport/models/core/transport.py``, ``cliport/agents/transporter.py``): the place map is
the cross-correlation of a key feature map of the whole scene with query kernels; the kernels come
from a 64 px crop of the input around the pick, rotated 36 times about the pick before the query
network ("crop before network"), the input zero-padded so that crops near the border are filled with
zeros; one softmax over all rotations and pixels. The reference LaVA-Man fine-tuning code keeps this
module and only swaps the key and query networks for its transformer.

Here (used by :class:`~lavaman_rl.modules.heads.affordance.AffordanceHead` with
``place_head="transport"``) the key map comes from a trunk over the decoder grid and the full
resolution skip input, the query network is a small conv net over each rotated crop of the skip input
(RGB, height, predicted goal), with the decoder feature of the token under the pick added as a bias
(the instruction and the context of the picked object), and the correlation runs through the FFT: the
same sums as a 64 × 64 convolution, with far fewer operations on CPU.

Rotation bin ``k`` turns the crop by ``θ_k = k · 2π / R`` in the image plane with columns as x and
rows as y, the direction in which a world yaw of ``θ_k`` turns the object (the camera maps
``x → column`` and ``y → row`` without a mirror), so bin ``k`` of the place map means "the object,
turned by ``θ_k``, fits here", the label convention of the expanded map (``place_yaw - pick_yaw``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["rotated_crops", "correlate", "TransportQuery"]


def rotated_crops(x: torch.Tensor, pix: torch.Tensor, size: int, rotations: int) -> torch.Tensor:
    """Crops of ``x`` ``[B, C, H, W]`` around ``pix`` ``[B, 2]`` (row, col; pixel centres at integers,
    fractions allowed), each turned by ``θ_k = k · 2π / rotations`` → ``[B, R, C, size, size]``.

    Crop pixel ``(i, j)`` is the offset ``e = (j - size/2, i - size/2)`` (x = column, y = row) from the
    pick; rotation ``k`` reads ``x`` at ``pick + Rot(-θ_k) e`` (bilinear, zeros outside the image), so a
    pattern at the pick appears in crop ``k`` turned by ``θ_k``. At an integer ``pix`` crop 0 is an exact copy.
    """
    if size < 2 or size % 2:
        raise ValueError(f"crop size: expected an even number >= 2, got {size}")
    b, c, h, w = x.shape
    theta = torch.arange(rotations, device=x.device, dtype=torch.float32) * (2 * math.pi / rotations)
    cos, sin = torch.cos(theta)[:, None, None], torch.sin(theta)[:, None, None]  # [R, 1, 1]
    off = torch.arange(size, device=x.device, dtype=torch.float32) - size // 2
    er, ec = off[:, None].expand(size, size), off[None, :].expand(size, size)  # [k, k] row / col offsets
    src_c = cos * ec + sin * er  # [R, k, k]
    src_r = -sin * ec + cos * er
    rows = pix[:, 0].to(torch.float32)[:, None, None, None] + src_r  # [B, R, k, k]
    cols = pix[:, 1].to(torch.float32)[:, None, None, None] + src_c
    grid = torch.stack([(2 * cols + 1) / w - 1, (2 * rows + 1) / h - 1], -1)  # grid_sample's (x, y)
    grid = grid.reshape(b, rotations * size, size, 2).to(x.dtype)
    out = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)  # [B, C, R·k, k]
    return out.reshape(b, c, rotations, size, size).transpose(1, 2)


def correlate(key: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """Cross-correlation of ``key`` ``[B, C, H, W]`` with ``kernels`` ``[B, R, C, k, k]`` (k even), kernel
    centre ``(k/2, k/2)`` on the output pixel, zeros outside the map → ``[B, R, H, W]``:

        out[b, r, y, x] = Σ_c Σ_ij kernels[b, r, c, i, j] · key[b, c, y + i - k/2, x + j - k/2]

    Computed in float32 through ``torch.fft`` on maps zero-padded to ``(H + k) × (W + k)``, which
    keeps the circular sums from wrapping onto the map.
    """
    b, c, h, w = key.shape
    k = kernels.shape[-1]
    if kernels.shape[0] != b or kernels.shape[2] != c or kernels.shape[-2] != k:
        raise ValueError(f"kernels: expected [{b}, R, {c}, k, k], got {list(kernels.shape)}")
    size = (h + k, w + k)
    with torch.autocast(key.device.type, enabled=False):
        fk = torch.fft.rfft2(key.float(), s=size)  # [B, C, H+k, (W+k)/2+1]
        fq = torch.fft.rfft2(kernels.float(), s=size)  # [B, R, C, ...]
        corr = torch.fft.irfft2((fq.conj() * fk[:, None]).sum(2), s=size)  # [B, R, H+k, W+k]
    return torch.roll(corr, shifts=(k // 2, k // 2), dims=(-2, -1))[..., :h, :w]


class TransportQuery(nn.Module):
    """Query network: rotated crops ``[B, R, Cs, k, k]`` + pick feature ``[B, Dd]`` → kernels
    ``[B, R, dim, k, k]``.

    A 3 × 3 conv to ``width`` channels, plus a bias from the pick feature (zero-initialised), a
    residual 3 × 3 conv block (GroupNorm, GELU) and a 3 × 3 conv to ``dim`` channels."""

    def __init__(self, c_skip: int, decoder_width: int, dim: int, width: int = 16):
        super().__init__()
        self.inp = nn.Conv2d(c_skip, width, 3, padding=1)
        self.cond = nn.Linear(decoder_width, width)
        self.block = nn.Sequential(nn.GroupNorm(min(8, width), width), nn.GELU(), nn.Conv2d(width, width, 3, padding=1))
        self.out = nn.Conv2d(width, dim, 3, padding=1)
        nn.init.zeros_(self.cond.weight)
        nn.init.zeros_(self.cond.bias)

    def forward(self, crops: torch.Tensor, pick_feature: torch.Tensor) -> torch.Tensor:
        b, r, cs, k, _ = crops.shape
        x = self.inp(crops.reshape(b * r, cs, k, k))
        x = x + self.cond(pick_feature).repeat_interleave(r, 0)[:, :, None, None]
        x = F.gelu(x)
        x = F.gelu(x + self.block(x))
        return self.out(x).reshape(b, r, -1, k, k)

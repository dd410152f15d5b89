"""The tabletop workspace and its one pixel <-> world conversion (no simulator needed).

The observation follows Ravens/CLIPort: colour + height maps of the workspace
``BOUNDS = [[0.25, 0.75], [-0.5, 0.5], [0, 0.28]]`` m at ``PIXEL_SIZE = 0.003125`` m/px, i.e.
``H x W = 320 x 160``: rows run along y (row 0 at y = -0.5), columns along x (col 0 at x = 0.25);
pixel ``(u, v)`` covers ``[y0 + u*ps, y0 + (u+1)*ps) x [x0 + v*ps, x0 + (v+1)*ps)`` and stands for its
centre ``x = x0 + (v + ½)·ps``, ``y = y0 + (u + ½)·ps``.

The simulator's camera (``lavaman_rl.envs.tabletop.camera``), the affordance policy, the demonstration
labels and the deployment path's height maps all use these functions, in float64.
"""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["BOUNDS", "PIXEL_SIZE", "HEIGHT_PX", "WIDTH_PX", "IMAGE_SHAPE", "SUCCESS_THRESHOLD", "pixels_to_xyz",
           "xy_to_pixels", "pix_to_xyz", "xyz_to_pix"]

SUCCESS_THRESHOLD = 0.99  # a tabletop episode succeeds when its total reward (CLIPort's partial credit) exceeds this

BOUNDS = np.array([[0.25, 0.75], [-0.5, 0.5], [0.0, 0.28]])
PIXEL_SIZE = 0.003125
HEIGHT_PX = int(round((BOUNDS[1, 1] - BOUNDS[1, 0]) / PIXEL_SIZE))  # 320 rows (y)
WIDTH_PX = int(round((BOUNDS[0, 1] - BOUNDS[0, 0]) / PIXEL_SIZE))  # 160 cols (x)
IMAGE_SHAPE = (HEIGHT_PX, WIDTH_PX)


def pixels_to_xyz(pix: torch.Tensor, height: torch.Tensor | None = None) -> torch.Tensor:
    """Pixels long ``[B, 2]`` (row, col) → world float64 ``[B, 3]`` (x, y, z) metres of the pixel
    centres, rows and columns clipped to the image; z read from ``height [B, 1, H, W]`` (metres above
    the table), 0 without one."""
    if pix.ndim != 2 or pix.shape[-1] != 2:
        raise ValueError(f"pix: expected pixels [B, 2] (row, col), got {list(pix.shape)}")
    rows = pix[:, 0].long().clamp(0, HEIGHT_PX - 1)
    cols = pix[:, 1].long().clamp(0, WIDTH_PX - 1)
    x = BOUNDS[0, 0] + (cols.double() + 0.5) * PIXEL_SIZE
    y = BOUNDS[1, 0] + (rows.double() + 0.5) * PIXEL_SIZE
    if height is None:
        z = torch.zeros_like(x)
    else:
        if height.ndim != 4 or height.shape[0] != len(pix) or height.shape[1] != 1:
            raise ValueError(f"height: expected [B, 1, H, W] with B = {len(pix)}, got {list(height.shape)}")
        z = height[torch.arange(len(pix)), 0, rows, cols].double() + BOUNDS[2, 0]
    return torch.stack([x, y, z], -1)


def xy_to_pixels(xy: torch.Tensor) -> torch.Tensor:
    """World ``[B, >=2]`` (x, y, ...) metres → pixels long ``[B, 2]`` (row, col), clipped to the image."""
    if xy.ndim != 2 or xy.shape[-1] < 2:
        raise ValueError(f"xy: expected world points [B, >=2] (x, y, ...), got {list(xy.shape)}")
    xy = xy.double()
    rows = torch.floor((xy[:, 1] - BOUNDS[1, 0]) / PIXEL_SIZE).long().clamp(0, HEIGHT_PX - 1)
    cols = torch.floor((xy[:, 0] - BOUNDS[0, 0]) / PIXEL_SIZE).long().clamp(0, WIDTH_PX - 1)
    return torch.stack([rows, cols], -1)


def xyz_to_pix(xyz) -> tuple[int, int]:
    """One world point ``(x, y[, z])`` in metres → pixel ``(row u, col v)`` (:func:`xy_to_pixels`)."""
    u, v = xy_to_pixels(torch.as_tensor(np.asarray(xyz, dtype=np.float64)[None, :2]))[0].tolist()
    return u, v


def pix_to_xyz(pix, height: np.ndarray | None = None) -> np.ndarray:
    """One pixel ``(u, v)`` → world float64 ``[x, y, z]`` of its centre (:func:`pixels_to_xyz`); z read from
    ``height [H, W]`` (or ``[1, H, W]``) in metres above the table, 0 when no height map is given."""
    h = None
    if height is not None:
        h = torch.as_tensor(np.asarray(height))
        h = h.reshape(1, 1, *h.shape[-2:])
    return pixels_to_xyz(torch.as_tensor([[int(pix[0]), int(pix[1])]]), h)[0].numpy()

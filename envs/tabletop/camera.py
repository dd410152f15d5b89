"""Top-down orthographic camera of the tabletop workspace.

The workspace, its pixel grid and the pixel <-> world conversion are :mod:`lavaman_rl.workspace`
(re-exported here): colour + height maps of ``BOUNDS`` at ``PIXEL_SIZE``, ``H x W = 320 x 160``.

Instead of Ravens' three perspective cameras fused by back-projection, one camera renders through
a true orthographic projection, so every pixel is a vertical ray and the height map comes straight
from the depth buffer (no binning, no holes). PyBullet's TinyRenderer linearises depth as if the
matrix were perspective with ``near' = P14 / (P10 - 1)``, ``far' = P14 / (P10 + 1)``; the inverse
of that map recovers the metric distance exactly (checked to 1e-7 m).
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from lavaman_rl.workspace import BOUNDS, HEIGHT_PX, IMAGE_SHAPE, PIXEL_SIZE, WIDTH_PX, pix_to_xyz, xyz_to_pix

__all__ = ["TopDownCamera", "BOUNDS", "PIXEL_SIZE", "HEIGHT_PX", "WIDTH_PX", "IMAGE_SHAPE", "pix_to_xyz", "xyz_to_pix"]

_EYE_Z = 1.0  # camera height above the table (m); heights up to 0.57 m are inside the frustum
_NEAR, _FAR = 0.0, 1.5


class TopDownCamera:
    """One orthographic camera looking straight down on the workspace (TinyRenderer, no shadows).

    ``render(client) -> (color uint8 [H, W, 3], height float32 [H, W])`` in the layout above.
    """

    def __init__(self):
        cx, cy = BOUNDS[:2].mean(axis=1)
        self.view = p.computeViewMatrix([cx, cy, _EYE_Z], [cx, cy, 0.0], [0.0, 1.0, 0.0])
        half_x = (BOUNDS[0, 1] - BOUNDS[0, 0]) / 2
        half_y = (BOUNDS[1, 1] - BOUNDS[1, 0]) / 2
        n, f = _NEAR, _FAR
        self.proj = [1 / half_x, 0, 0, 0, 0, 1 / half_y, 0, 0, 0, 0, -2 / (f - n), 0,
                     0, 0, -(f + n) / (f - n), 1]
        p10, p14 = self.proj[10], self.proj[14]
        self._n, self._f = p14 / (p10 - 1), p14 / (p10 + 1)

    def render(self, client: int) -> tuple[np.ndarray, np.ndarray]:
        _, _, rgba, depth, _ = p.getCameraImage(
            WIDTH_PX, HEIGHT_PX, self.view, self.proj, renderer=p.ER_TINY_RENDERER, shadow=0,
            flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=client,
        )
        # the renderer's row 0 is y = +0.5; flip so rows increase with y
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(HEIGHT_PX, WIDTH_PX, 4)[::-1]
        depth = np.asarray(depth, dtype=np.float64).reshape(HEIGHT_PX, WIDTH_PX)[::-1]
        dist = self._f * self._n / (self._f - (self._f - self._n) * depth)
        height = np.clip(_EYE_Z - dist - BOUNDS[2, 0], 0.0, BOUNDS[2, 1] - BOUNDS[2, 0])
        return np.ascontiguousarray(rgba[..., :3]), np.ascontiguousarray(height, dtype=np.float32)

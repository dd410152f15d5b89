"""A calibrated RGB-D camera: intrinsics, camera-to-base pose and image size, with input checks.

Conventions (``docs/deploy.md``): the camera frame is the OpenCV optical frame (+x right in the image,
+y down, +z along the optical axis); ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels with
pixel ``(row r, col c)`` centred at ``(x = c, y = r)``; ``extrinsics`` is the 4x4 pose of that frame
in the robot base frame (``p_base = T @ p_cam``), metres; depth is metres along the optical axis
(the camera-frame z of the point, not the ray length), and ``<= 0`` or non-finite means no reading.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CameraSpec"]

_ORTHO_TOL = 1e-3  # |R^T R - I| and |det R - 1| allowed for a rotation read from a calibration file


@dataclass(frozen=True)
class CameraSpec:
    """``intrinsics`` float ``[3, 3]`` (K), ``extrinsics`` float ``[4, 4]`` (camera-to-base),
    ``image_size`` ``(height, width)`` in pixels; ``name`` appears in every error message."""

    intrinsics: np.ndarray | None
    extrinsics: np.ndarray | None
    image_size: tuple[int, int]
    name: str = "camera"

    def __post_init__(self):
        n = self.name
        if self.intrinsics is None:
            raise ValueError(f"camera {n!r}: missing intrinsics (the 3x3 matrix K, pixels)")
        if self.extrinsics is None:
            raise ValueError(f"camera {n!r}: missing extrinsics (the 4x4 camera-to-base pose, metres)")
        k = np.asarray(self.intrinsics, dtype=np.float64)
        t = np.asarray(self.extrinsics, dtype=np.float64)
        if k.shape != (3, 3):
            raise ValueError(f"camera {n!r}: intrinsics must be the 3x3 matrix K, got shape {list(k.shape)}")
        if not np.isfinite(k).all():
            raise ValueError(f"camera {n!r}: intrinsics hold non-finite values: {k.tolist()}")
        if k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0, 0, 1]) or not np.isclose(k[1, 0], 0):
            raise ValueError(f"camera {n!r}: intrinsics must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] "
                             f"with fx, fy > 0, got {k.tolist()}")
        if t.shape != (4, 4):
            raise ValueError(f"camera {n!r}: extrinsics must be a 4x4 camera-to-base pose, got shape {list(t.shape)}")
        if not np.isfinite(t).all():
            raise ValueError(f"camera {n!r}: extrinsics (camera-to-base pose) hold non-finite values: {t.tolist()}")
        if not np.allclose(t[3], [0, 0, 0, 1]):
            raise ValueError(f"camera {n!r}: extrinsics' last row must be [0, 0, 0, 1], got {t[3].tolist()} "
                             "(a transposed matrix puts the translation there)")
        r = t[:3, :3]
        if np.abs(r.T @ r - np.eye(3)).max() > _ORTHO_TOL or abs(np.linalg.det(r) - 1) > _ORTHO_TOL:
            raise ValueError(f"camera {n!r}: extrinsics' 3x3 block is not a rotation (orthonormal, det +1): "
                             f"{r.tolist()}")
        size = tuple(int(s) for s in self.image_size)
        if len(size) != 2 or min(size) <= 0:
            raise ValueError(f"camera {n!r}: image_size must be (height, width) > 0, got {self.image_size!r}")
        object.__setattr__(self, "intrinsics", k)
        object.__setattr__(self, "extrinsics", t)
        object.__setattr__(self, "image_size", size)

    def check_frame(self, color, depth) -> tuple[np.ndarray, np.ndarray]:
        """Validated ``(color uint8 [H, W, 3], depth float32 [H, W] metres)`` of one frame of this camera."""
        n, (h, w) = self.name, self.image_size
        if depth is None:
            raise ValueError(f"camera {n!r}: missing depth frame")
        if color is None:
            raise ValueError(f"camera {n!r}: missing colour frame")
        depth = np.asarray(depth)
        color = np.asarray(color)
        if depth.ndim == 3 and depth.shape[-1] == 1:
            depth = depth[..., 0]
        if depth.shape != (h, w):
            raise ValueError(f"camera {n!r}: depth frame must be [H, W] = [{h}, {w}] (image_size), "
                             f"got {list(depth.shape)}")
        if not np.issubdtype(depth.dtype, np.floating):
            raise ValueError(f"camera {n!r}: depth must be float metres, got dtype {depth.dtype} "
                             "(convert sensor units, e.g. uint16 millimetres / 1000)")
        if color.shape != (h, w, 3):
            raise ValueError(f"camera {n!r}: colour frame must be [H, W, 3] = [{h}, {w}, 3] like its depth "
                             f"frame, got {list(color.shape)}")
        if color.dtype != np.uint8:
            raise ValueError(f"camera {n!r}: colour must be uint8 RGB, got dtype {color.dtype}")
        return color, depth.astype(np.float32, copy=False)

    def points(self, depth: np.ndarray, to: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Back-project ``depth [H, W]`` → points float64 ``[N, 3]`` in the base frame (or in the frame
        ``to [4, 4]`` maps the base frame to) and their flat pixel indices ``[N]`` (row-major), for the
        pixels with a reading."""
        h, w = self.image_size
        z = depth.reshape(-1).astype(np.float64)
        idx = np.flatnonzero(np.isfinite(z) & (z > 0))
        z = z[idx]
        rows, cols = np.divmod(idx, w)
        k = self.intrinsics
        y = (rows - k[1, 2]) * z / k[1, 1]
        x = (cols - k[0, 2] - k[0, 1] * y / z) * z / k[0, 0]
        t = self.extrinsics if to is None else np.asarray(to, np.float64) @ self.extrinsics
        # p = R @ [x, y, z] + t, written out per row: far faster than an [N, 3] @ [3, 3] matmul
        out = np.empty((len(z), 3))
        for i in range(3):
            out[:, i] = t[i, 0] * x + t[i, 1] * y + t[i, 2] * z + t[i, 3]
        return out, idx

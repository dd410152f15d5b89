"""Top-down colour and height maps of the workspace from calibrated RGB-D frames (CLIPort's fused heightmap).

Every depth pixel is back-projected to a 3-D point, moved into the base frame (the camera's
extrinsics) and then into the workspace frame (``workspace_pose``, the workspace-to-base pose;
identity when the bounds are given in the base frame). Points inside ``BOUNDS`` are binned into cells
of ``PIXEL_SIZE``; in each cell the highest point wins and gives the cell its colour. The layout is
the tabletop envs' (``lavaman_rl.envs.tabletop.camera``): ``[H, W] = [320, 160]``, row ``u`` along y
from ``y0``, column ``v`` along x from ``x0``, height in metres above ``z0`` (the table), float32.

Cells no camera saw (occlusion shadows, grazing views) are filled from the nearest observed cell
(``fill_holes=True``) or left at height 0 and colour 0 (``fill_holes=False``, CLIPort's choice); the
``observed`` mask tells them apart either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from lavaman_rl.workspace import BOUNDS, HEIGHT_PX, PIXEL_SIZE, WIDTH_PX

from .camera import CameraSpec

__all__ = ["Heightmaps", "bin_points", "fuse_frames", "map_agreement", "BELOW_TABLE"]

BELOW_TABLE = 0.01  # m: points this far under the table are kept (depth noise) and clipped to height 0
_Z_STEPS = 1 << 20  # > (BOUNDS z range + BELOW_TABLE) in µm: the sort key's height part


@dataclass
class Heightmaps:
    """``color`` uint8 ``[H, W, 3]``, ``height`` float32 ``[H, W]`` (m above the table), ``observed``
    bool ``[H, W]`` (cells that received a point before hole filling)."""

    color: np.ndarray
    height: np.ndarray
    observed: np.ndarray


def bin_points(points: np.ndarray, colors: np.ndarray, fill_holes: bool = True) -> Heightmaps:
    """Workspace-frame points float ``[N, 3]`` (m) with colours uint8 ``[N, 3]`` → :class:`Heightmaps`.

    Points outside the x/y bounds, above ``z1`` or more than ``BELOW_TABLE`` under ``z0`` are dropped.
    Per cell the highest point wins and gives its colour (equal heights: either). Raises
    ``ValueError`` when no point falls inside the bounds."""
    points = np.asarray(points, dtype=np.float64)
    colors = np.asarray(colors)
    if points.ndim != 2 or points.shape[1] != 3 or colors.shape != points.shape:
        raise ValueError(f"points [N, 3] and colors [N, 3] expected, got {list(points.shape)} and {list(colors.shape)}")
    rows = np.floor((points[:, 1] - BOUNDS[1, 0]) / PIXEL_SIZE).astype(np.int64)
    cols = np.floor((points[:, 0] - BOUNDS[0, 0]) / PIXEL_SIZE).astype(np.int64)
    z = points[:, 2] - BOUNDS[2, 0]
    keep = ((rows >= 0) & (rows < HEIGHT_PX) & (cols >= 0) & (cols < WIDTH_PX)
            & (z >= -BELOW_TABLE) & (z <= BOUNDS[2, 1] - BOUNDS[2, 0]))
    if not keep.any():
        raise ValueError(f"none of the {len(points)} points lies inside the workspace bounds "
                         f"x {BOUNDS[0].tolist()}, y {BOUNDS[1].tolist()}, z {BOUNDS[2].tolist()} m: check the "
                         "extrinsics (camera-to-base, not base-to-camera), the depth units (metres) and workspace_pose")
    cell = rows[keep] * WIDTH_PX + cols[keep]
    z, colors = z[keep], colors[keep]
    # sort by cell, then by height (µm steps): each cell's last entry is its highest point
    order = np.argsort(cell * _Z_STEPS + np.round((z + BELOW_TABLE) * 1e6).astype(np.int64))
    cell, z, colors = cell[order], z[order], colors[order]
    last = np.append(cell[1:] != cell[:-1], True)
    height = np.zeros(HEIGHT_PX * WIDTH_PX, np.float32)
    color = np.zeros((HEIGHT_PX * WIDTH_PX, 3), np.uint8)
    observed = np.zeros(HEIGHT_PX * WIDTH_PX, bool)
    height[cell[last]] = np.maximum(z[last], 0.0)
    color[cell[last]] = colors[last]
    observed[cell[last]] = True
    height, color, observed = (a.reshape(HEIGHT_PX, WIDTH_PX, *a.shape[1:]) for a in (height, color, observed))
    if fill_holes and not observed.all():
        # index of the nearest observed cell for every cell
        _, (ri, ci) = ndimage.distance_transform_edt(~observed, return_indices=True)
        height, color = height[ri, ci], color[ri, ci]
    return Heightmaps(color, height, observed)


def fuse_frames(frames, cameras: list[CameraSpec], workspace_pose: np.ndarray | None = None,
                fill_holes: bool = True) -> Heightmaps:
    """Fuse one ``(color uint8 [H, W, 3], depth float [H, W] m)`` frame per camera (same order as
    ``cameras``) into the workspace maps. ``workspace_pose`` float ``[4, 4]``: pose of the workspace
    frame (the frame of ``BOUNDS``, z = 0 on the table) in the base frame; identity when None."""
    frames = list(frames)
    if not cameras:
        raise ValueError("cameras: give at least one CameraSpec")
    if len(frames) != len(cameras):
        raise ValueError(f"frames: got {len(frames)} frames for {len(cameras)} cameras "
                         f"({[c.name for c in cameras]}); give one (color, depth) pair per camera")
    base_to_ws = np.eye(4)
    if workspace_pose is not None:
        wp = np.asarray(workspace_pose, dtype=np.float64)
        if wp.shape != (4, 4) or not np.isfinite(wp).all() or not np.allclose(wp[3], [0, 0, 0, 1]):
            raise ValueError(f"workspace_pose: expected a finite 4x4 pose with last row [0, 0, 0, 1], got {wp.tolist()}")
        base_to_ws = np.linalg.inv(wp)
    pts, cols = [], []
    for cam, frame in zip(cameras, frames):
        if not isinstance(frame, (tuple, list)) or len(frame) != 2:
            raise ValueError(f"camera {cam.name!r}: a frame is a (color, depth) pair, got {type(frame).__name__}")
        color, depth = cam.check_frame(*frame)
        p, idx = cam.points(depth, to=base_to_ws)
        pts.append(p)
        cols.append(color.reshape(-1, 3)[idx])
    return bin_points(np.concatenate(pts), np.concatenate(cols), fill_holes=fill_holes)


def map_agreement(maps: Heightmaps, color_ref: np.ndarray, height_ref: np.ndarray, occupied: float = 0.005,
                  color_tol: int = 32) -> dict:
    """How well reconstructed ``maps`` match reference maps (``color_ref`` uint8 ``[H, W, 3]``,
    ``height_ref`` float ``[H, W]`` m, e.g. the env's own): on the reference's occupied cells (higher
    than ``occupied`` m) the median and 90th-percentile height error (mm) and the colour agreement (the
    fraction whose largest channel difference is at most ``color_tol`` of 255); over all cells the
    mean height error (mm) and the fraction observed before hole filling."""
    color_ref, height_ref = np.asarray(color_ref), np.asarray(height_ref, np.float32)
    if height_ref.shape != maps.height.shape or color_ref.shape != maps.color.shape:
        raise ValueError(f"reference maps must be [{HEIGHT_PX}, {WIDTH_PX}] and [{HEIGHT_PX}, {WIDTH_PX}, 3], "
                         f"got {list(height_ref.shape)} and {list(color_ref.shape)}")
    err = np.abs(maps.height - height_ref) * 1e3
    occ = height_ref > occupied
    close = np.abs(maps.color.astype(np.int16) - color_ref.astype(np.int16)).max(-1) <= color_tol
    nan = float("nan")
    return {
        "height_error_median_mm": float(np.median(err[occ])) if occ.any() else nan,
        "height_error_p90_mm": float(np.percentile(err[occ], 90)) if occ.any() else nan,
        "color_agreement": float(close[occ].mean()) if occ.any() else nan,
        "height_error_mean_mm": float(err.mean()),
        "observed": float(maps.observed.mean()),
        "occupied_cells": int(occ.sum()),
    }

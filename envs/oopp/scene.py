"""Packing scenes: a brown container, KD-tree partitions of its free space, object spawning.

Follows the paper's OOPP scene construction ("KDTree-based spatial partitioning strategy inspired
by CLIPort"): the container floor is split recursively into rectangular cells; each object that must
be packed gets one cell, is scaled to fit it, and the oracle places it at the cell centre. Objects
start at collision-free random poses on the table with a slight tilt and settle under physics.

Works on a tabletop ``World`` (``envs/tabletop/world.py``): bodies are registered in
``world.objects`` with a footprint so zone goals can be scored.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

BOX_COLOR = (0.55, 0.37, 0.2, 1.0)  # CLIPort's brown box
WALL_T, WALL_H = 0.006, 0.05


@dataclass
class Cell:
    """A KD-tree leaf in the container frame: centre ``[2]`` and size ``[2]`` (metres)."""

    centre: np.ndarray
    size: np.ndarray


def kdtree_partition(size, min_size: float, rng: np.random.Generator, margin: float = 0.005) -> list[Cell]:
    """Split a ``size [2]`` rectangle (centred at 0) recursively: a node is split across a random
    axis longer than ``2 * min_size`` at a uniform position leaving both halves >= ``min_size``.
    Returns the leaves shrunk by ``margin`` on each side."""
    size = np.asarray(size, float)
    if (size < min_size).any():
        raise ValueError(f"container size {size.tolist()} is smaller than the cell size {min_size}")
    leaves, stack = [], [(np.zeros(2), size)]
    while stack:
        c, s = stack.pop()
        axes = [a for a in (0, 1) if s[a] >= 2 * min_size]
        if not axes:
            leaves.append(Cell(c, np.maximum(s - 2 * margin, 1e-3)))
            continue
        a = axes[int(rng.integers(len(axes)))]
        cut = rng.uniform(min_size, s[a] - min_size)
        lo_s, hi_s = s.copy(), s.copy()
        lo_s[a], hi_s[a] = cut, s[a] - cut
        lo_c, hi_c = c.copy(), c.copy()
        lo_c[a] = c[a] - s[a] / 2 + cut / 2
        hi_c[a] = c[a] + s[a] / 2 - hi_s[a] / 2
        stack += [(hi_c, hi_s), (lo_c, lo_s)]
    return leaves


def rot2(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


def add_container(world, centre_xy, yaw: float, inner_size) -> tuple[int, np.ndarray]:
    """A fixed open box (floor + 4 walls) with ``inner_size [2]``; returns ``(body, zone footprint [K,2])``."""
    sx, sy = float(inner_size[0]), float(inner_size[1])
    t, h = WALL_T, WALL_H
    boxes = [((sx / 2 + t, sy / 2 + t, t / 2), (0, 0, t / 2), 0.0),
             ((t / 2, sy / 2 + t, h / 2), (sx / 2 + t / 2, 0, h / 2), 0.0),
             ((t / 2, sy / 2 + t, h / 2), (-sx / 2 - t / 2, 0, h / 2), 0.0),
             ((sx / 2, t / 2, h / 2), (0, sy / 2 + t / 2, h / 2), 0.0),
             ((sx / 2, t / 2, h / 2), (0, -sy / 2 - t / 2, h / 2), 0.0)]
    col, vis = world.compound_shapes(("oopp-box", round(sx, 4), round(sy, 4)), boxes, BOX_COLOR)
    g = np.linspace(-0.5, 0.5, 9)
    zone = np.stack(np.meshgrid(g * sx, g * sy), -1).reshape(-1, 2)
    body = world.add_body(col, vis, [centre_xy[0], centre_xy[1], 0.0], yaw, movable=False, footprint=zone)
    return body, zone


@functools.lru_cache(maxsize=None)
def _obj_xy(collision_obj: str) -> np.ndarray:
    """Unscaled xy of every vertex of an OBJ file ``[V, 2]`` (read-only, cached per path)."""
    pts = [[float(x) for x in line.split()[1:3]]
           for line in Path(collision_obj).read_text().splitlines() if line.startswith("v ")]
    xy = np.asarray(pts)
    xy.setflags(write=False)
    return xy


def footprint_points(collision_obj: str, scale: float, n: int = 7) -> np.ndarray:
    """Local xy points ``[K, 2]`` inside the object's footprint (grid clipped to its xy hull).

    Memoised per (mesh, scale, n): the triangulation is most of an OOPP scene's build time, and an
    evaluation rebuilds the same scenes for every checkpoint it scores (the same seeds, so the same
    scales). The cached array is read-only."""
    return _footprint_points(str(collision_obj), float(scale), int(n))


@functools.lru_cache(maxsize=8192)
def _footprint_points(collision_obj: str, scale: float, n: int) -> np.ndarray:
    from scipy.spatial import Delaunay

    xy = _obj_xy(collision_obj) * scale
    lo, hi = xy.min(0), xy.max(0)
    g = np.stack(np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n)), -1).reshape(-1, 2)
    try:
        inside = Delaunay(xy).find_simplex(g) >= 0
        g = g[inside] if inside.sum() >= 4 else g
    except Exception:  # degenerate hull (flat in xy): keep the grid
        pass
    g.setflags(write=False)
    return g


def spawn(world, library, inst, scale: float, pos, yaw: float, tilt: float = 0.0,
          rng: np.random.Generator | None = None) -> int:
    """Load ``inst`` scaled by ``scale`` at ``pos`` with ``yaw`` and a random tilt up to ``tilt`` rad;
    register it in ``world.objects`` (movable, footprint from its collision hulls)."""
    from ..tabletop.world import ObjectInfo

    roll, pitch = (rng.uniform(-tilt, tilt, 2) if (rng is not None and tilt > 0) else (0.0, 0.0))
    quat = p.getQuaternionFromEuler((float(roll), float(pitch), float(yaw)))
    body = p.loadURDF(library.absolute_urdf(inst), list(pos), quat, globalScaling=float(scale),
                      physicsClientId=world.client)
    p.changeDynamics(body, -1, lateralFriction=0.9, rollingFriction=0.002, spinningFriction=0.002,
                     physicsClientId=world.client)
    fp = footprint_points(str(library.path(inst.collision)), scale)
    world.objects[body] = ObjectInfo(0.0, True, fp)
    return body


def free_xy(rng: np.random.Generator, radius: float, taken: list, bounds, reachable, tries: int = 200):
    """A random xy in ``bounds [[x0,x1],[y0,y1]]`` whose disc of ``radius`` overlaps no disc in
    ``taken`` [(xy, r), ...] and that the arm can reach; None if none found in ``tries``."""
    for _ in range(tries):
        xy = np.array([rng.uniform(bounds[0][0] + radius, bounds[0][1] - radius),
                       rng.uniform(bounds[1][0] + radius, bounds[1][1] - radius)])
        if not reachable(xy, margin=0.02):
            continue
        if all(np.linalg.norm(xy - c) > radius + r + 0.01 for c, r in taken):
            return xy
    return None


def object_mask_xy(world, body: int, step: float = 0.003):
    """Top-down xy samples ``[K, 2]`` of ``body`` seen from above (vertical ray batch over its AABB)."""
    lo, hi = p.getAABB(body, physicsClientId=world.client)
    xs = np.arange(lo[0], hi[0] + step, step)
    ys = np.arange(lo[1], hi[1] + step, step)
    g = np.stack(np.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
    top = np.c_[g, np.full(len(g), hi[2] + 0.05)]
    bot = np.c_[g, np.full(len(g), lo[2] - 0.01)]
    hits = p.rayTestBatch(top.tolist(), bot.tolist(), physicsClientId=world.client)
    hit = np.array([h[0] == body for h in hits]).reshape(len(xs), len(ys))
    return xs, ys, hit


def pick_point(world, body: int) -> np.ndarray | None:
    """The xy on ``body``'s top-down silhouette farthest from its edge (CLIPort's oracle pick)."""
    from scipy.ndimage import distance_transform_edt

    xs, ys, hit = object_mask_xy(world, body)
    if not hit.any():
        return None
    dist = distance_transform_edt(np.pad(hit, 1))[1:-1, 1:-1]
    i, j = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return np.array([xs[i], ys[j]])

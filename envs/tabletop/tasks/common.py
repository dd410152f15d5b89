"""Shared object builders for tabletop tasks: blocks, bowls, zones, rings (sizes as CLIPort)."""

from __future__ import annotations

import math

import numpy as np

from ..assets import bowl_mesh, cached_mesh, ring_segments
from ..colors import rgba
from ..world import World

BLOCK = 0.04
BOWL_R, BOWL_H, BOWL_WALL, BOWL_BASE = 0.06, 0.03, 0.006, 0.004


def add_block(world: World, pose, color, size: float = BLOCK, mass: float = 0.05) -> int:
    """A cube of edge ``size`` resting on the table at ``pose = (x, y, yaw)``."""
    col, vis = world.box_shapes((size / 2,) * 3, rgba(color) if isinstance(color, str) else color)
    g = np.linspace(-0.45, 0.45, 4) * size
    fp = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    return world.add_body(col, vis, (pose[0], pose[1], size / 2), pose[2], mass,
                          symmetry=math.pi / 2, footprint=fp)


def add_bowl(world: World, pose, color: str) -> int:
    """A fixed open bowl (radius 6 cm): collision of boxes, visual an exact mesh."""
    half_base = BOWL_R * 0.72
    boxes = [((half_base, half_base, BOWL_BASE / 2), (0, 0, BOWL_BASE / 2), 0.0)]
    for (t, h, _), (x, y), a in ring_segments(BOWL_R - BOWL_WALL, BOWL_R, 12):
        boxes.append(((t, h, BOWL_H / 2), (x, y, BOWL_H / 2), a))
    mesh = cached_mesh("bowl", bowl_mesh, BOWL_R, BOWL_H, BOWL_WALL, BOWL_BASE)
    col, vis = world.compound_shapes("bowl", boxes, rgba(color), mesh)
    return world.add_body(col, vis, (pose[0], pose[1], 0.0), pose[2], movable=False, symmetry=0.0)


def add_zone(world: World, pose, size, color, height: float = 0.001) -> int:
    """A flat coloured square marking a zone (visual, no collision)."""
    _, vis = world.box_shapes((size[0] / 2, size[1] / 2, height / 2), rgba(color) if isinstance(color, str) else color)
    return world.add_body(-1, vis, (pose[0], pose[1], height / 2), pose[2], movable=False)

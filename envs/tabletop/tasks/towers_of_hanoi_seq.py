"""towers-of-hanoi-seq: move three rings from one rod of a stand to another, one instruction per
move ("move the {obj} ring to the {loc}"), as CLIPort."""

from __future__ import annotations

import math

import numpy as np

from ..assets import annulus, cached_mesh, ring_segments
from ..colors import rgba
from .base import Goal, Task

_RODS_Y = (-0.12, 0.0, 0.12)
_LOCS = ("lighter brown side", "middle of the stand", "darker brown side")
_OUTER = (0.048, 0.039, 0.030)  # ring radii, largest first
INNER, RING_H, ROD_R, ROD_H, BASE_H = 0.016, 0.015, 0.007, 0.09, 0.01


def add_hanoi_stand(world, pose) -> list[tuple]:
    """A fixed base with three rods (light, middle, dark brown); returns the rods' (x, y)."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    boxes = [((0.06, 0.19, BASE_H / 2), (0, 0, BASE_H / 2), 0.0)]
    col, vis = world.compound_shapes("hanoi-base", boxes, (0.55, 0.42, 0.33, 1))
    world.add_body(col, vis, (x, y, 0.0), yaw, movable=False)
    rods = []
    for ry, shade in zip(_RODS_Y, ((0.80, 0.66, 0.52, 1), (0.61, 0.46, 0.37, 1), (0.42, 0.30, 0.22, 1))):
        rx, ryw = x - s * ry, y + c * ry
        col, vis = world.cylinder_shapes(ROD_R, ROD_H, shade)
        world.add_body(col, vis, (rx, ryw, BASE_H + ROD_H / 2), yaw, movable=False)
        rods.append((rx, ryw))
    return rods


def add_ring(world, xy, z: float, outer: float, color: str) -> int:
    """A ring (hole radius 1.6 cm): collision of 12 boxes, visual an annulus mesh."""
    boxes = [((t, h, RING_H / 2), (bx, by, RING_H / 2), a)
             for (t, h, _), (bx, by), a in ring_segments(INNER, outer, 12)]
    mesh = cached_mesh(f"ring{int(outer * 1000)}", annulus, INNER, outer, RING_H)
    col, vis = world.compound_shapes(("ring", outer), boxes, rgba(color), mesh)
    return world.add_body(col, vis, (xy[0], xy[1], z), 0.0, 0.05, symmetry=0.0,
                          grasp=((INNER + outer) / 2, 0.0))


def hanoi_moves(n: int, src: int, dst: int, via: int) -> list[tuple]:
    """Optimal move list [(disk index 0 = largest .. n-1, from rod, to rod)] for n disks."""
    def solve(k, a, b, c):  # move disks k..n-1 (k and every smaller one) from a to b via c
        if k == n:
            return []
        return solve(k + 1, a, c, b) + [(k, a, b)] + solve(k + 1, c, b, a)
    return solve(0, src, dst, via)


class TowersOfHanoiSeq(Task):
    name = "towers-of-hanoi-seq"
    max_steps = 14
    pos_eps = 0.01
    template = "move the {obj} ring to the {loc}"

    def build(self, world, rng: np.random.Generator) -> None:
        pose = self.random_pose(world, rng, 0.4, 0.0)
        rods = add_hanoi_stand(world, pose)
        colors = self.colors
        names = [colors[i] for i in rng.choice(len(colors), 3, replace=False)]
        rings = [add_ring(world, rods[0], BASE_H + i * RING_H, _OUTER[i], names[i]) for i in range(3)]
        for disk, _, dst in hanoi_moves(3, 0, 2, 1):
            self.goals.append(Goal([rings[disk]], [(*rods[dst], 0.0)], rotations=False, weight=1 / 7))
            self.lang_goals.append(self.template.format(obj=names[disk], loc=_LOCS[dst]))

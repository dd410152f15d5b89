"""assembling-kits-seq: five shapes go into the matching holes of a kit, one instruction per
shape ("put the {color} {obj} in the {loc}{obj} hole"), as CLIPort. Shapes 0-13 for train,
14-19 for val/test (``envs/tabletop/kit_shapes.py``)."""

from __future__ import annotations

import math

import numpy as np

from ..assets import cached_mesh, extrude
from ..colors import rgba
from ..kit_shapes import TEST_SHAPES, TRAIN_SHAPES, kit_shape
from .base import Goal, Task

KIT_HALF = (0.14, 0.1, 0.0025)
_HOLES = [(-0.09, 0.045), (0.0, 0.045), (0.09, 0.045), (-0.045, -0.045), (0.045, -0.045)]
_HOLE_WORDS = ["top left ", "top middle ", "top right ", "bottom left ", "bottom right "]
SHAPE_H = 0.02


def _kit_mesh(i: int, height: float):
    s = kit_shape(i)
    return extrude(s.polygon, height, s.kernel)


def shape_mesh(i: int, height: float) -> str:
    return cached_mesh(f"kit{i:02d}-{int(height * 1e4)}", _kit_mesh, i, height)


class AssemblingKitsSeq(Task):
    name = "assembling-kits-seq"
    max_steps = 5  # CLIPort: one step per object (n_objects = 5)
    template = "put the {color} {obj} in the {loc}{obj} hole"

    def build(self, world, rng: np.random.Generator) -> None:
        kx, ky, kyaw = self.random_pose(world, rng, 0.36, 0.0)
        col, vis = world.box_shapes(KIT_HALF, (0.75, 0.75, 0.75, 1))
        world.add_body(col, vis, (kx, ky, KIT_HALF[2]), kyaw, movable=False)
        pool = TRAIN_SHAPES if self.split == "train" else TEST_SHAPES
        shapes = [int(pool[i]) for i in rng.integers(0, len(pool), size=5)]
        colors = self.colors
        c, s = math.cos(kyaw), math.sin(kyaw)
        top = 2 * KIT_HALF[2]
        holes = []
        for k, (hx, hy) in enumerate(_HOLES):  # dark hole outlines on the kit
            yaw = kyaw + float(rng.uniform(0, 2 * math.pi))
            x, y = kx + c * hx - s * hy, ky + s * hx + c * hy
            _, v = world.mesh_shapes(shape_mesh(shapes[k], 0.0008), (0.1, 0.1, 0.1, 1), collision=False)
            world.add_body(-1, v, (x, y, top), yaw, movable=False)
            holes.append((x, y, yaw))
        for k, i in enumerate(shapes):
            shape = kit_shape(i)
            name = colors[int(rng.integers(len(colors)))]
            col, vis = world.mesh_shapes(shape_mesh(i, SHAPE_H), rgba(name))
            x, y, yaw = self.random_pose(world, rng, 0.07, 0.0)
            body = world.add_body(col, vis, (x, y, 0.0), yaw, 0.05, symmetry=shape.symmetry,
                                  grasp=shape.kernel, footprint=shape.polygon)
            self.goals.append(Goal([body], [holes[k]], weight=1 / 5))
            loc = _HOLE_WORDS[k] if shapes.count(i) > 1 else ""
            self.lang_goals.append(self.template.format(color=name, obj=shape.name, loc=loc))


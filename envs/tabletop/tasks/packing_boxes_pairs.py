"""packing-boxes-pairs: a brown container is split into boxes of two colours; "pack all the
{colors} blocks into the brown box" (zone goal), with boxes of other colours as distractors."""

from __future__ import annotations

import math

import numpy as np

from ..colors import rgba
from .base import Goal, Task

MIN_SPLIT, MARGIN, WALL, WALL_H = 0.05, 0.01, 0.005, 0.02


def split_box(rng, lo: np.ndarray, hi: np.ndarray, out: list) -> None:
    """Recursive binary split of the rectangle [lo, hi] (xy) into leaves no smaller than
    ``MIN_SPLIT`` per side; appends (lo, hi) leaves to ``out``."""
    size = hi - lo
    axes = [a for a in (0, 1) if size[a] >= 2 * MIN_SPLIT]
    if not axes or (len(out) > 0 and rng.random() < 0.15):
        out.append((lo, hi))
        return
    a = axes[int(rng.integers(len(axes)))]
    cut = rng.uniform(lo[a] + MIN_SPLIT, hi[a] - MIN_SPLIT)
    hi1, lo2 = hi.copy(), lo.copy()
    hi1[a], lo2[a] = cut, cut
    split_box(rng, lo, hi1, out)
    split_box(rng, lo2, hi, out)


def add_container(world, pose, size) -> None:
    """A fixed brown tray: thin floor plus four low walls just outside ``size`` (xy)."""
    sx, sy = size
    boxes = [((sx / 2, sy / 2, 0.001), (0, 0, 0.001), 0.0),
             ((WALL / 2, sy / 2 + WALL, WALL_H / 2), (sx / 2 + WALL / 2, 0, WALL_H / 2), 0.0),
             ((WALL / 2, sy / 2 + WALL, WALL_H / 2), (-sx / 2 - WALL / 2, 0, WALL_H / 2), 0.0),
             ((sx / 2, WALL / 2, WALL_H / 2), (0, sy / 2 + WALL / 2, WALL_H / 2), 0.0),
             ((sx / 2, WALL / 2, WALL_H / 2), (0, -sy / 2 - WALL / 2, WALL_H / 2), 0.0)]
    col, vis = world.compound_shapes(("container", round(sx, 5), round(sy, 5)), boxes, rgba("brown"))
    world.add_body(col, vis, (pose[0], pose[1], 0.0), pose[2], movable=False)


def add_box(world, pose, half, color) -> int:
    col, vis = world.box_shapes(half, rgba(color))
    g = np.linspace(-0.45, 0.45, 5)
    fp = np.stack(np.meshgrid(g * 2 * half[0], g * 2 * half[1]), -1).reshape(-1, 2)
    return world.add_body(col, vis, (pose[0], pose[1], half[2]), pose[2], 0.05, symmetry=math.pi,
                          footprint=fp)


class PackingBoxesPairs(Task):
    name = "packing-boxes-pairs"
    template = "pack all the {colors} blocks into the brown box"

    def build(self, world, rng: np.random.Generator) -> None:
        size = rng.uniform(0.15, 0.25, size=2)
        zx, zy, zyaw = self.random_pose(world, rng, float(np.hypot(*size)) + 0.02, 0.0)
        add_container(world, (zx, zy, zyaw), size)
        leaves: list = []
        split_box(rng, -size / 2, size / 2, leaves)
        colors = self.colors
        pair = [colors[i] for i in rng.choice(len(colors), 2, replace=False)]
        c, s = math.cos(zyaw), math.sin(zyaw)
        boxes, targets = [], []
        for k, (lo, hi) in enumerate(leaves):
            half = np.r_[(hi - lo - MARGIN) / 2, rng.uniform(0.015, 0.03)]
            centre = (lo + hi) / 2
            targets.append((zx + c * centre[0] - s * centre[1], zy + s * centre[0] + c * centre[1],
                            zyaw))
            pose = self.random_pose(world, rng, float(2 * np.hypot(*half[:2])) + 0.01, 0.0)
            boxes.append(add_box(world, pose, half, pair[k % 2] if k < 2 else pair[int(rng.integers(2))]))
        self.goals.append(Goal(boxes, targets, matches=np.eye(len(boxes), dtype=bool), metric="zone",
                               replace=False, zone=(zx, zy, zyaw, size[0], size[1])))
        self.lang_goals.append(self.template.format(colors=f"{pair[0]} and {pair[1]}"))
        self.max_steps = 20  # CLIPort's packing-boxes-pairs
        others = [x for x in colors if x not in pair]
        for _ in range(int(rng.integers(1, 4))):
            half = np.r_[rng.uniform(0.02, 0.05, size=2), rng.uniform(0.015, 0.03)]
            pose = self.random_pose(world, rng, float(2 * np.hypot(*half[:2])) + 0.01, 0.0,
                                    optional=True)
            if pose is not None:
                add_box(world, pose, half, others[int(rng.integers(len(others)))])

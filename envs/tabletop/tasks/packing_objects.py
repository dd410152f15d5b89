"""Packing objects of the OOPP library into a brown box (paper Table 2, and CLIPort's Google-objects tasks).

``packing-objects-{seq,group}`` and their ``-intra-`` / ``-inter-`` variants are the six OOPP tasks
(paper "The Omni-Object Pick-and-Place dataset", Table 2): *seq* packs different objects one at a
time, each with its own instruction; *group* packs all copies of one object among copies of
another. Instructions come from the objects' descriptions (``envs/oopp/language.py``).
The train split always draws ``train`` instances; val/test draw held-out instances (``intra``) or
held-out classes (``inter``); the plain tasks keep ``train`` objects.

``packing-{seen,unseen}-objects-{seq,group}`` are the stand-ins for CLIPort's
``packing-{seen,unseen}-google-objects-*``: the same scenes with CLIPort's name-only templates
("pack the {obj} in the brown box"); *seen* uses train classes throughout, *unseen* tests on the
held-out classes (paper Table 6 lists, mapped onto the library).

The library is the default embedded one, or the manifest the task is given (``TabletopEnv(library=...)``).
"""

from __future__ import annotations

import math

import numpy as np

from ...oopp import language
from ...oopp.library import load_library
from ...oopp.scene import add_container, free_xy, kdtree_partition, pick_point, rot2, spawn
from ..camera import BOUNDS
from .base import Goal, SceneBuildError, Task
from .registry import register

_LIBRARY = {}


def library(manifest: str | None = None):
    """The object library of ``manifest`` (None: the embedded one), loaded once per process."""
    if manifest not in _LIBRARY:
        _LIBRARY[manifest] = load_library(manifest)
    return _LIBRARY[manifest]


def _wrap_half_turn(a: float) -> float:
    """Angle modulo pi into [-pi/2, pi/2) (a footprint fitted to a rectangle is pi-symmetric)."""
    return (a + math.pi / 2) % math.pi - math.pi / 2


class PackingObjects(Task):
    """Base of the packing tasks; subclasses set ``name``, ``kind`` ('seq'|'group'), ``pool``
    ('seen'|'intra'|'inter') and ``names_only`` (CLIPort templates)."""

    kind = "seq"
    pool = "seen"
    names_only = False
    max_steps = 6
    cell_min = 0.07  # smallest KD-tree cell side (m)
    tilt = math.radians(8)  # slight random tilt of spawned objects

    # -- object pools -------------------------------------------------------------------------------
    def object_pool(self):
        """Instances the scene draws from (library split depends on task pool and env split)."""
        lib = library(self.library)
        split = "train" if (self.split == "train" or self.pool == "seen") else self.pool
        insts = lib.select(split=split)
        if len({i.cls for i in insts}) < 2:
            raise RuntimeError(f"task {self.name!r}: library split {split!r} has fewer than 2 classes")
        return insts

    def _pick_instances(self, rng, n: int):
        """``n`` instances of distinct classes from the pool."""
        by_cls: dict = {}
        for inst in self.object_pool():
            by_cls.setdefault(inst.cls, []).append(inst)
        classes = sorted(by_cls)
        chosen = rng.choice(len(classes), size=min(n, len(classes)), replace=False)
        return [by_cls[classes[c]][int(rng.integers(len(by_cls[classes[c]])))] for c in chosen]

    # -- scene ---------------------------------------------------------------------------------------
    @staticmethod
    def _fit_scale(inst, cell_size, max_height: float = 0.12) -> float:
        lo_obj, hi_obj = sorted(inst.size[:2])
        lo_cell, hi_cell = sorted(cell_size)
        s = 0.85 * min(hi_cell / hi_obj, lo_cell / lo_obj)
        s = min(s, max_height / inst.size[2], 1.6)
        return float(max(s, 0.03 / hi_obj))

    @staticmethod
    def _free_scale(inst) -> float:
        """Scale for objects left on the table: largest footprint side within [4, 12] cm."""
        big = max(inst.size[:2])
        return float(np.clip(big, 0.05, 0.11) / big)

    def _spawn_free(self, world, rng, inst, scale, taken):
        half = 0.5 * math.hypot(inst.size[0], inst.size[1]) * scale
        xy = free_xy(rng, half, taken, BOUNDS[:2], world.reachable)
        if xy is None:
            return None
        taken.append((xy, half))
        z = 0.5 * max(inst.size) * scale + 0.01
        return spawn(world, library(self.library), inst, scale, (xy[0], xy[1], z), float(rng.uniform(0, 2 * np.pi)),
                     self.tilt, rng)

    def _container(self, world, rng, taken):
        inner = np.array([rng.uniform(0.2, 0.26), rng.uniform(0.26, 0.36)])
        yaw = float(rng.uniform(-math.pi / 6, math.pi / 6))
        radius = 0.5 * float(np.hypot(*inner)) + 0.01
        xy = free_xy(rng, radius, taken, BOUNDS[:2], world.reachable)
        if xy is None:
            raise SceneBuildError(f"task {self.name!r}: no free pose for the box")
        taken.append((xy, radius))
        add_container(world, xy, yaw, inner)
        return xy, yaw, inner

    def build(self, world, rng: np.random.Generator) -> None:
        taken: list = []
        centre, yaw, inner = self._container(world, rng, taken)
        cells = kdtree_partition(inner, self.cell_min, rng)
        order = rng.permutation(len(cells))
        zone = (float(centre[0]), float(centre[1]), yaw, float(inner[0]), float(inner[1]))
        if self.kind == "seq":
            n_targets = int(rng.integers(2, 5))
            n_targets = min(n_targets, len(cells))
            insts = self._pick_instances(rng, n_targets + int(rng.integers(1, 3)))
            targets, distractors = insts[:n_targets], insts[n_targets:]
            copies = [(t, order[k]) for k, t in enumerate(targets)]
        else:
            n_copies = min(int(rng.integers(2, 4)), len(cells))
            target, other = self._pick_instances(rng, 2)
            copies = [(target, order[k]) for k in range(n_copies)]
            distractors = [other] * int(rng.integers(1, 4))
        bodies, poses = [], []
        scales = [self._fit_scale(inst, cells[ci].size) for inst, ci in copies]
        if self.kind == "group":  # identical objects: one scale that fits every assigned cell
            scales = [min(scales)] * len(scales)
        for (inst, ci), scale in zip(copies, scales):
            cell = cells[ci]
            body = self._spawn_free(world, rng, inst, scale, taken)
            if body is None:
                raise SceneBuildError(f"task {self.name!r}: no free pose for {inst.instance_id}")
            cxy = np.asarray(centre) + rot2(yaw) @ cell.centre
            cell_axis = yaw + (0.0 if cell.size[0] >= cell.size[1] else math.pi / 2)
            obj_axis = 0.0 if inst.size[0] >= inst.size[1] else math.pi / 2
            bodies.append(body)
            poses.append((float(cxy[0]), float(cxy[1]), float(cell_axis - obj_axis)))
        for inst in distractors:
            self._spawn_free(world, rng, inst, self._free_scale(inst), taken)
        self.targets_info = [(inst.instance_id, b) for (inst, _), b in zip(copies, bodies)]
        if self.kind == "seq":
            w = 1.0 / len(bodies)
            for (inst, _), body, pose in zip(copies, bodies, poses):
                self.goals.append(Goal([body], [pose], metric="zone", zone=zone, weight=w, rotations=False))
                self.lang_goals.append(language.instruction("seq", inst, rng, self.names_only))
        else:
            self.goals.append(Goal(bodies, poses, matches=np.eye(len(bodies), dtype=bool), metric="zone",
                                   zone=zone, rotations=False, replace=False))
            self.lang_goals.append(language.instruction("group", copies[0][0], rng, self.names_only))
        self.max_steps = len(bodies) + 1  # CLIPort: one mistake allowed

    # -- oracle --------------------------------------------------------------------------------------
    def oracle(self, world):
        """Pick the next unpacked target object at its silhouette's centre and place it so its centre
        lands on its KD-tree cell, long side along the cell's."""
        self.progress(world)
        if self._goal_idx >= len(self.goals):
            return None
        goal = self.goals[self._goal_idx]
        for i, credit in enumerate(self.matched(world, goal)):
            if credit < 1.0:
                return self._pack_action(world, goal.objects[i], goal.targets[i])
        return None

    def _pack_action(self, world, body: int, target):
        pos, yaw = self.object_pose(world, body)
        grasp = pick_point(world, body)
        grasp = np.asarray(pos[:2]) if grasp is None else grasp
        turn = _wrap_half_turn(float(target[2]) - yaw)
        d = np.asarray(pos[:2]) - grasp
        place_xy = np.asarray(target[:2]) - rot2(turn) @ d
        pick = np.array([grasp[0], grasp[1], 0.0], dtype=np.float32)
        place = np.array([place_xy[0], place_xy[1], turn], dtype=np.float32)
        return pick, place


def _task(name: str, kind: str, pool: str, names_only: bool = False) -> type:
    return type(name.title().replace("-", ""), (PackingObjects,),
                {"name": name, "kind": kind, "pool": pool, "names_only": names_only,
                 "__doc__": f"``{name}``: {kind} packing, objects from the {pool!r} pool"
                            + (" (CLIPort name-only instructions)." if names_only else ".")})


PACKING_TASKS = [
    _task("packing-objects-seq", "seq", "seen"),
    _task("packing-objects-intra-seq", "seq", "intra"),
    _task("packing-objects-inter-seq", "seq", "inter"),
    _task("packing-objects-group", "group", "seen"),
    _task("packing-objects-intra-group", "group", "intra"),
    _task("packing-objects-inter-group", "group", "inter"),
    _task("packing-seen-objects-seq", "seq", "seen", True),
    _task("packing-unseen-objects-seq", "seq", "inter", True),
    _task("packing-seen-objects-group", "group", "seen", True),
    _task("packing-unseen-objects-group", "group", "inter", True),
]

for _cls in PACKING_TASKS:
    register(_cls)

"""Task base class: scene construction, CLIPort goals, partial-credit reward, oracle.

A task builds its scene in ``reset(world, rng)`` and fills ``self.goals`` (evaluated in order,
as Ravens does) and ``self.lang_goals`` (one instruction per goal, or one for all). Two goal
metrics exist:

- ``"pose"``: object ``i`` counts when it lies within ``pos_eps`` (xy) of a target ``j`` with
  ``matches[i, j]`` and, if ``rotations``, within ``rot_eps`` of its yaw modulo the object's
  symmetry; without ``replace`` each target holds one object.
- ``"zone"``: the footprint points of all the goal's objects are pooled; the credit is the fraction
  of them inside the goal's zone and below ``ZONE_TOP`` (0.3 m). Footprints are 2D, so a point's
  height is its object's base height.

As CLIPort (``ravens/tasks/task.py``): a pose goal's credit is (matched objects) / (objects), and
``replace`` only guides the oracle, it does not limit the reward (two blocks in one bowl both count;
``strict_replace=True`` makes each target hold one object). A goal's progress is its credit times its
``weight`` (weights sum to 1); it completes when ``weight × (1 − credit) < 0.01``.
``reward = progress_now - progress_before`` (partial credit), the episode is done when every goal is
complete or the total reward exceeds 0.99. Subclasses for new tasks (e.g. packing meshes into a
zone) only build the scene and goals; the default oracle picks the next unmatched object of the
current goal and places it on its target pose.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from lavaman_rl.workspace import SUCCESS_THRESHOLD

from ..camera import BOUNDS
from ..colors import colors_for
from ..world import World, quat_yaw

COMPLETE_TOLERANCE = 0.01  # a goal completes within this much weighted credit of its weight (CLIPort)
ZONE_TOP = 0.3  # m: zone points above this height do not count (CLIPort's zone bounds)


class SceneBuildError(RuntimeError):
    """A seed's scene cannot be built (no free pose for an object); the seed has no episode."""


@dataclass
class Goal:
    """Objects, their candidate targets and how success is measured (see module doc).

    ``targets``: list of ``(x, y, yaw)`` target poses (pose metric, and the oracle's placements);
    ``matches``: bool ``[n_objects, n_targets]``; ``zone``: ``(x, y, yaw, size_x, size_y)``.
    """

    objects: list
    targets: list
    matches: np.ndarray | None = None
    metric: str = "pose"
    weight: float = 1.0
    replace: bool = True
    rotations: bool = True
    zone: tuple | None = None

    def __post_init__(self):
        if self.matches is None:
            self.matches = np.ones((len(self.objects), len(self.targets)), dtype=bool)
        self.matches = np.asarray(self.matches, dtype=bool)
        if self.metric not in ("pose", "zone"):
            raise ValueError(f"metric: expected 'pose' or 'zone', got {self.metric!r}")
        if self.metric == "zone" and self.zone is None:
            raise ValueError("zone: a zone goal needs zone=(x, y, yaw, size_x, size_y)")


def yaw_diff(a: float, b: float, symmetry: float) -> float:
    """Smallest |a - b| modulo ``symmetry`` (0 = fully symmetric -> 0)."""
    if symmetry <= 0:
        return 0.0
    d = (a - b) % symmetry
    return min(d, symmetry - d)


class Task(ABC):
    """Base of every tabletop task. Subclasses set ``name``, ``max_steps`` and implement
    ``build(world, rng)``; they may override ``oracle``."""

    name = "task"
    max_steps = 10
    pos_eps = 0.01
    rot_eps = math.radians(15)
    primitive = "pick_place"  # or "push"
    solver_iterations = 50  # PyBullet constraint-solver iterations per physics step
    time_step = 1.0 / 240.0  # physics time step (s)
    variants = ("seen", "unseen", "full")

    def __init__(self, split: str = "train", mode: str = "seen", strict_replace: bool = False,
                 library: str | None = None):
        if split not in ("train", "val", "test"):
            raise ValueError(f"split: expected 'train', 'val' or 'test', got {split!r}")
        if mode not in self.variants:
            raise ValueError(f"mode: task {self.name!r} expects one of {self.variants}, got {mode!r}")
        self.split, self.mode = split, mode
        self.strict_replace = bool(strict_replace)
        self.library = None if library is None else str(library)  # OOPP object library manifest; None: the embedded one
        self.goals: list[Goal] = []
        self.lang_goals: list[str] = []

    # -- scene -----------------------------------------------------------------------------------
    @property
    def colors(self) -> list[str]:
        return colors_for(self.split, self.mode)

    def reset(self, world: World, rng: np.random.Generator) -> None:
        world.reset(self.solver_iterations, self.time_step)
        self.goals, self.lang_goals = [], []
        self._goal_idx, self._done_weight, self._last_total = 0, 0.0, 0.0
        self._occupied: list = []
        self.build(world, rng)
        if not self.goals:
            raise RuntimeError(f"task {self.name!r}: build() added no goals")
        world.settle()
        self._last_total = self.progress(world)

    @abstractmethod
    def build(self, world: World, rng: np.random.Generator) -> None:
        """Add the task's objects to ``world`` and fill ``self.goals`` / ``self.lang_goals``."""

    def random_pose(self, world: World, rng, size: float, z: float, *, tries: int = 200,
                    occupied: list | None = None, min_dist: float | None = None,
                    optional: bool = False):
        """Random ``(x, y, yaw)`` inside the reachable workspace, ``size`` (m) away from the
        edges and ``min_dist`` from every xy in ``occupied`` (which it extends). With
        ``optional`` returns None when no free pose exists instead of raising."""
        occupied = self._occupied if occupied is None else occupied
        min_dist = size if min_dist is None else min_dist
        for _ in range(tries):
            x = rng.uniform(BOUNDS[0, 0] + size / 2, BOUNDS[0, 1] - size / 2)
            y = rng.uniform(BOUNDS[1, 0] + size / 2, BOUNDS[1, 1] - size / 2)
            if not world.reachable((x, y), margin=size / 2):
                continue
            if all(math.hypot(x - ox, y - oy) >= (min_dist + od) / 2 for ox, oy, od in occupied):
                occupied.append((x, y, min_dist))
                return x, y, float(rng.uniform(0, 2 * np.pi))
        if optional:
            return None
        raise SceneBuildError(f"task {self.name!r}: no free pose for an object of size {size} m")

    # -- language ----------------------------------------------------------------------------------
    @property
    def instruction(self) -> str:
        if not self.lang_goals:
            return ""
        return self.lang_goals[min(self._goal_idx, len(self.lang_goals) - 1)]

    # -- goals and reward --------------------------------------------------------------------------
    def object_pose(self, world: World, body: int):
        pos, quat = world.get_pose(body)
        return np.asarray(pos), quat_yaw(quat)

    def zone_points(self, world: World, goal: Goal, body: int) -> tuple[int, int]:
        """(footprint points of ``body`` inside ``goal.zone`` and below ``ZONE_TOP``, all its points)."""
        pos, yaw = self.object_pose(world, body)
        zx, zy, zyaw, sx, sy = goal.zone
        c, s = math.cos(yaw), math.sin(yaw)
        pts = world.objects[body].footprint @ np.array([[c, s], [-s, c]]) + pos[:2]
        d = pts - [zx, zy]
        cz, sz = math.cos(zyaw), math.sin(zyaw)
        lx, ly = d[:, 0] * cz + d[:, 1] * sz, -d[:, 0] * sz + d[:, 1] * cz
        inside = (np.abs(lx) <= sx / 2) & (np.abs(ly) <= sy / 2) & (pos[2] < ZONE_TOP)
        return int(inside.sum()), len(pts)

    def matched(self, world: World, goal: Goal, respect_replace: bool = True) -> list[float]:
        """Per object credit in [0, 1] for ``goal`` (zone: its fraction of points inside). With
        ``respect_replace`` and ``goal.replace=False`` each target holds one object (the oracle's view)."""
        credit = []
        taken: set = set()
        for i, body in enumerate(goal.objects):
            if goal.metric == "zone":
                n_in, n = self.zone_points(world, goal, body)
                credit.append(n_in / n if n else 1.0)
                continue
            pos, yaw = self.object_pose(world, body)
            info = world.objects[body]
            ok = 0.0
            for j in np.flatnonzero(goal.matches[i]):
                if respect_replace and not goal.replace and j in taken:
                    continue
                tx, ty, tyaw = goal.targets[j][:3]
                if math.hypot(pos[0] - tx, pos[1] - ty) > self.pos_eps:
                    continue
                if goal.rotations and yaw_diff(yaw, tyaw, info.symmetry) > self.rot_eps:
                    continue
                taken.add(j)
                ok = 1.0
                break
            credit.append(ok)
        return credit

    def goal_credit(self, world: World, goal: Goal) -> float:
        """CLIPort's credit of ``goal`` in [0, 1]: zone goals pool the points of all their objects;
        pose goals count matched objects, ignoring ``replace`` unless ``strict_replace``."""
        if goal.metric == "zone":
            counts = [self.zone_points(world, goal, b) for b in goal.objects]
            total = sum(n for _, n in counts)
            return sum(k for k, _ in counts) / total if total else 1.0
        credit = self.matched(world, goal, respect_replace=self.strict_replace)
        return float(np.mean(credit)) if credit else 1.0

    @staticmethod
    def completes(credit: float, weight: float) -> bool:
        """CLIPort's completion test: the weighted credit is within ``COMPLETE_TOLERANCE`` of the weight."""
        return weight * (1.0 - credit) < COMPLETE_TOLERANCE

    def progress(self, world: World) -> float:
        """Total progress in [0, 1]: completed goal weights + partial credit of the current one."""
        while self._goal_idx < len(self.goals):
            goal = self.goals[self._goal_idx]
            frac = self.goal_credit(world, goal)
            if self.completes(frac, goal.weight):
                self._done_weight += goal.weight
                self._goal_idx += 1
                continue
            return self._done_weight + frac * goal.weight
        return self._done_weight

    def reward(self, world: World) -> float:
        total = self.progress(world)
        r, self._last_total = total - self._last_total, total
        return r

    @property
    def total_reward(self) -> float:
        return self._last_total

    def done(self) -> bool:
        return self._goal_idx >= len(self.goals) or self._last_total > SUCCESS_THRESHOLD

    # -- oracle ------------------------------------------------------------------------------------
    def oracle(self, world: World):
        """``(pick, place)`` as ``(x, y, yaw)`` arrays from privileged state, or ``None`` when
        nothing is left to do. Default: first unmatched object of the current goal onto the
        first free target it matches."""
        self.progress(world)
        if self._goal_idx >= len(self.goals):
            return None
        goal = self.goals[self._goal_idx]
        credit = self.matched(world, goal)
        # targets already holding a counted object (for goals without replacement)
        used = set()
        if not goal.replace:
            for i, c in enumerate(credit):
                if c >= 1.0:
                    pos, _ = self.object_pose(world, goal.objects[i])
                    for j in np.flatnonzero(goal.matches[i]):
                        if math.hypot(pos[0] - goal.targets[j][0], pos[1] - goal.targets[j][1]) <= self.pos_eps:
                            used.add(j)
                            break
        for i, c in enumerate(credit):
            if c >= 1.0:
                continue
            for j in np.flatnonzero(goal.matches[i]):
                if j in used:
                    continue
                return self.place_action(world, goal.objects[i], goal.targets[j])
        return None

    def place_action(self, world: World, body: int, target):
        """Pick ``body`` at its grasp point (tool yaw 0) and place it so it lands on ``target``
        ``(x, y, yaw)``, turning the shortest way modulo the object's symmetry."""
        pos, yaw = self.object_pose(world, body)
        info = world.objects[body]
        c, s = math.cos(yaw), math.sin(yaw)
        gx, gy = info.grasp
        tip = np.array([pos[0] + c * gx - s * gy, pos[1] + s * gx + c * gy])
        turn = float(target[2]) - yaw
        if info.symmetry > 0:
            turn = (turn + info.symmetry / 2) % info.symmetry - info.symmetry / 2
        else:
            turn = 0.0
        turn = (turn + np.pi) % (2 * np.pi) - np.pi
        d = np.asarray(pos[:2]) - tip
        ct, st = math.cos(turn), math.sin(turn)
        place_tip = np.asarray(target[:2]) - np.array([ct * d[0] - st * d[1], st * d[0] + ct * d[1]])
        pick = np.array([tip[0], tip[1], 0.0], dtype=np.float32)
        place = np.array([place_tip[0], place_tip[1], turn], dtype=np.float32)
        return pick, place

"""CLIPort's episode rules (``ravens/tasks/task.py`` and the task files), each checked on a scene
built by placing objects directly: step limits, pooled zone credit, the 0.3 m zone ceiling, the
0.01 completion tolerance, and put-block-in-bowl's reward ignoring ``replace``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lavaman_rl.envs.tabletop import TASKS, Goal, TabletopEnv, Task, register
from lavaman_rl.envs.tabletop.tasks.common import add_block
from lavaman_rl.envs.tabletop.world import yaw_quat


class TwoSizesInZone(Task):
    """Two bodies with 16 and 4 footprint points, one zone goal holding both."""

    name = "test-two-sizes-zone"
    max_steps = 4

    def build(self, world, rng):
        col, vis = world.box_shapes((0.03, 0.03, 0.02), (0.8, 0.2, 0.2, 1))
        g16 = np.stack(np.meshgrid(np.linspace(-0.02, 0.02, 4), np.linspace(-0.02, 0.02, 4)), -1).reshape(-1, 2)
        g4 = g16[::4]
        self.big = world.add_body(col, vis, (0.5, 0.3, 0.02), 0.0, footprint=g16)
        self.small = world.add_body(col, vis, (0.5, -0.3, 0.02), 0.0, footprint=g4)
        self.zone = (0.5, 0.0, 0.0, 0.15, 0.15)
        self.goals.append(Goal([self.big, self.small], [(0.5, -0.03, 0.0), (0.5, 0.03, 0.0)], metric="zone",
                               zone=self.zone, replace=False, rotations=False))
        self.lang_goals.append("put both boxes in the zone")


@pytest.fixture
def zone_env():
    register(TwoSizesInZone)
    env = TabletopEnv(TwoSizesInZone.name)
    env.set_seed(0)
    env.reset()
    yield env
    env.close()
    del TASKS[TwoSizesInZone.name]


def place(env, body, x, y, z=0.02, yaw=0.0):
    env.world.set_pose(body, (x, y, z), yaw_quat(yaw))


def test_zone_credit_pools_points_of_all_objects(zone_env):
    task, world = zone_env.task, zone_env.world
    place(zone_env, task.big, 0.5, 0.0)  # 16 points inside, the 4-point body outside
    assert task.goal_credit(world, task.goals[0]) == pytest.approx(16 / 20)  # a mean of fractions would give 0.5
    place(zone_env, task.big, 0.5, 0.3)
    place(zone_env, task.small, 0.5, 0.0)
    assert task.goal_credit(world, task.goals[0]) == pytest.approx(4 / 20)


def test_zone_points_count_only_below_0p3_m(zone_env):
    task, world = zone_env.task, zone_env.world
    place(zone_env, task.big, 0.5, 0.0, z=0.35)
    place(zone_env, task.small, 0.5, 0.02, z=0.25)
    assert task.goal_credit(world, task.goals[0]) == pytest.approx(4 / 20)


def test_goal_completes_within_0p01_of_full_credit(zone_env):
    task, world = zone_env.task, zone_env.world
    place(zone_env, task.small, 0.5, 0.02)
    place(zone_env, task.big, 0.56, 0.0)  # its outer column of 4 points (x = 0.58) is past the edge (0.575)
    assert task.goal_credit(world, task.goals[0]) == pytest.approx(16 / 20)
    assert task.progress(world) == pytest.approx(16 / 20)  # partial credit, goal still open
    place(zone_env, task.big, 0.5, -0.02)
    assert task.progress(world) == pytest.approx(1.0)
    assert task.completes(0.8, 1.0) is False and task.completes(0.995, 1.0) is True
    assert task.completes(0.95, 1 / 6) is True  # 1/6 · 0.05 < 0.01: CLIPort compares weighted credit


def _two_block_bowl_scene(strict):
    env = TabletopEnv("put-block-in-bowl", split="test", strict_replace=strict)
    for seed in range(10001, 10401):
        env.set_seed(seed)
        env.reset()
        if len(env.task.goals[0].objects) == 2:
            return env
    raise RuntimeError("no scene with two target blocks")


@pytest.mark.parametrize("strict", [False, True])
def test_put_block_in_bowl_two_blocks_in_one_bowl(strict):
    env = _two_block_bowl_scene(strict)
    task, world = env.task, env.world
    goal = task.goals[0]
    bx, by, _ = goal.targets[0]
    for k, body in enumerate(goal.objects):
        place(env, body, bx + (k - 0.5) * 0.03, by, z=0.02)
    credit = task.goal_credit(world, goal)
    assert credit == pytest.approx(0.5 if strict else 1.0)  # CLIPort's reward() ignores `replace`
    env.close()


@pytest.mark.parametrize("task, expected", [("assembling-kits-seq", lambda t: 5),
                                            ("packing-boxes-pairs", lambda t: 20),
                                            ("packing-objects-seq", lambda t: len(t.goals) + 1),
                                            ("packing-objects-group", lambda t: len(t.goals[0].objects) + 1),
                                            ("packing-unseen-objects-seq", lambda t: len(t.goals) + 1),
                                            ("put-block-in-bowl", lambda t: len(t.goals[0].objects) + 1),
                                            ("stack-block-pyramid-seq", lambda t: 12),
                                            ("towers-of-hanoi-seq", lambda t: 14),
                                            ("separating-piles", lambda t: 20)])
def test_step_limits_match_cliport(task, expected):
    env = TabletopEnv(task, split="test")
    env.set_seed(10001)
    env.reset()
    assert env.max_steps == expected(env.task)
    env.close()

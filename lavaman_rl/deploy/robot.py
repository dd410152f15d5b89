"""The robot side of deployment: a tool pose, the small interface a suction arm implements, the
pick-and-place sequence over it, and a PyBullet implementation driving the tabletop world's arm.

A :class:`Pose` is the suction tip's pose in the robot base frame: ``position`` ``[3]`` metres and
``quaternion`` ``[4]`` in (x, y, z, w) order. The quaternion is the rotation of the workspace frame
turned by the tool's yaw about the workspace z axis (identity: tool at yaw 0 in a workspace aligned
with the base); the tool axis is the workspace's -z (pointing down at the table). A driver composes
it with its own flange-to-tool-down rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.spatial.transform import Rotation

from .sim import BASE_POSE

__all__ = ["Pose", "Robot", "PyBulletRobot", "pick_and_place", "APPROACH"]

APPROACH = 0.25  # m: approach and retreat height above a pick or place pose (along the workspace z)


@dataclass(frozen=True)
class Pose:
    """Suction-tip pose in the base frame: ``position`` float64 ``[3]`` m, ``quaternion`` ``[4]`` xyzw."""

    position: np.ndarray
    quaternion: np.ndarray

    @classmethod
    def from_workspace(cls, xyz, yaw: float, workspace_pose: np.ndarray | None = None) -> "Pose":
        """A workspace-frame point ``xyz [3]`` and tool yaw (rad, about the workspace z) → base-frame pose;
        ``workspace_pose`` ``[4, 4]`` is the workspace-to-base pose (identity when None)."""
        t = np.eye(4) if workspace_pose is None else np.asarray(workspace_pose, np.float64)
        rot = t[:3, :3] @ Rotation.from_euler("z", float(yaw)).as_matrix()
        pos = t[:3, :3] @ np.asarray(xyz, np.float64) + t[:3, 3]
        return cls(pos, Rotation.from_matrix(rot).as_quat())

    def matrix(self) -> np.ndarray:
        """The pose as a 4x4 transform (tool frame to base)."""
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(self.quaternion).as_matrix()
        m[:3, 3] = self.position
        return m

    def raised(self, height: float) -> "Pose":
        """The same pose ``height`` m further up its z axis (the workspace normal)."""
        return Pose(self.position + height * self.matrix()[:3, 2], self.quaternion)


@runtime_checkable
class Robot(Protocol):
    """What a suction arm must offer; poses are tip poses in the base frame (:class:`Pose`)."""

    def home(self) -> None:
        """Move to a rest pose out of the cameras' view of the workspace."""

    def move_to(self, pose: Pose) -> None:
        """Move the suction tip to ``pose`` (blocking); a held object moves with it."""

    def suction(self, on: bool) -> bool:
        """Switch suction on (grip what the tip touches) or off (release); returns whether an
        object is held afterwards."""


def pick_and_place(robot: Robot, pick: Pose, place: Pose, approach: float = APPROACH) -> bool:
    """CLIPort's primitive over the interface: above the pick, down, suction on, up; if something
    was gripped: above the place, down, suction off, up; then home. Returns whether the pick held."""
    robot.move_to(pick.raised(approach))
    robot.move_to(pick)
    held = robot.suction(True)
    robot.move_to(pick.raised(approach))
    if held:
        robot.move_to(place.raised(approach))
        robot.move_to(place)
        robot.suction(False)
        robot.move_to(place.raised(approach))
    robot.home()
    return held


class PyBulletRobot:
    """:class:`Robot` over a tabletop ``World`` (``lavaman_rl.envs.tabletop.world``), reusing its arm,
    inverse kinematics and suction: ``move_to`` is ``World.move_tip``, ``suction(True)``
    ``World.suction_activate``; ``suction(False)`` first lowers the carried object onto whatever is
    under it (the world's descend-to-contact, as the env's own place primitive does), releases it and
    lets physics settle. ``base_pose`` ``[4, 4]`` is the base-to-world pose (the Panda's base in the
    PyBullet world by default)."""

    def __init__(self, world, base_pose: np.ndarray | None = None):
        self.world = world
        self.base_pose = BASE_POSE if base_pose is None else np.asarray(base_pose, np.float64)

    def home(self) -> None:
        self.world.home()

    def move_to(self, pose: Pose) -> None:
        m = self.base_pose @ pose.matrix()
        self.world.move_tip(m[:3, 3], math.atan2(m[1, 0], m[0, 0]))

    def suction(self, on: bool) -> bool:
        if on:
            return self.world.held is not None or self.world.suction_activate(self.world.tip_position())
        if self.world.held is not None:
            self.world._lower_held()
            self.world.suction_release()
            self.world.settle()
        return False

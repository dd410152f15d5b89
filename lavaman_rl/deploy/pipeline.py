"""Camera frames → workspace maps → policy → pick and place tool poses (base frame) → robot.

The policy is any TorchRL policy of the tabletop envs (``AffordancePolicy`` of a trained model, or the
sim oracle): it reads ``OBS_IMAGE`` uint8 ``[3, H, W]``, ``OBS_HEIGHT`` float32 ``[1, H, W]`` and
``INSTRUCTION`` and writes ``ACTION_PICK`` / ``ACTION_PLACE`` ``[3]`` = (x, y, yaw) in the workspace
frame. Each action becomes a pixel (``xy_to_pixels``) and then a 3-D point on the reconstructed height
map (``pixels_to_xyz``, the envs' own conversion): the pick's z is the surface height at its pixel;
the place's z is the surface height at its pixel plus the carried object's height, taken as the pick
height (objects picked from the table). Both become base-frame :class:`~lavaman_rl.deploy.robot.Pose`\\ s
through ``workspace_pose``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.atomic import read_json
from lavaman_rl.core.checkpoint import list_checkpoints
from lavaman_rl.workspace import BOUNDS
from lavaman_rl.modules.heads.affordance import is_affordance_checkpoint, load_affordance
from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
from lavaman_rl.workspace import pixels_to_xyz, xy_to_pixels

from .camera import CameraSpec
from .heightmap import Heightmaps, fuse_frames
from .robot import Pose, Robot, pick_and_place

__all__ = ["Plan", "DeployPipeline", "load_policy"]


def load_policy(path: str | os.PathLike) -> AffordancePolicy:
    """A trained policy from a checkpoint dir (written by ``save_affordance``) or a
    fine-tuning run dir (the checkpoint its ``results.json`` names, else its latest checkpoint)."""
    p = Path(path)
    if is_affordance_checkpoint(p):
        return AffordancePolicy(load_affordance(p))
    ckpts = list_checkpoints(p / "checkpoints")
    if not ckpts:
        raise FileNotFoundError(f"policy={str(path)!r}: neither a checkpoint dir (save_affordance) nor a fine-tuning "
                                "run dir with checkpoints/step_*")
    best = ckpts[-1]
    if (p / "results.json").is_file():
        name = read_json(p / "results.json", "fine-tuning results").get("checkpoint")
        if name is not None:
            best = p / "checkpoints" / name
            if not is_affordance_checkpoint(best):
                raise FileNotFoundError(f"policy={str(path)!r}: results.json names checkpoint {name!r}, "
                                        f"which is missing under {p / 'checkpoints'}")
    return AffordancePolicy(load_affordance(best))


@dataclass
class Plan:
    """One decision: base-frame ``pick`` / ``place`` tool poses, the same points in the workspace frame
    (``pick_xyz`` / ``place_xyz`` float ``[3]`` m, with the yaws ``pick_yaw`` / ``place_yaw`` rad), the
    reconstructed ``maps`` and the policy's output TensorDict ``td``."""

    pick: Pose
    place: Pose
    pick_xyz: np.ndarray
    place_xyz: np.ndarray
    pick_yaw: float
    place_yaw: float
    maps: Heightmaps
    td: TensorDict


class DeployPipeline:
    """``plan(frames, instruction)`` → :class:`Plan`; ``step(robot, frames, instruction)`` also executes it.

    ``frames``: one ``(color uint8 [H, W, 3], depth float [H, W] m)`` per camera, in ``cameras`` order.
    ``workspace_pose`` ``[4, 4]``: workspace-to-base pose (identity: ``BOUNDS`` given in the base frame).
    """

    def __init__(self, policy, cameras: list[CameraSpec], workspace_pose: np.ndarray | None = None,
                 fill_holes: bool = True):
        if not cameras:
            raise ValueError("cameras: give at least one CameraSpec")
        self.policy = policy
        self.cameras = list(cameras)
        self.workspace_pose = np.eye(4) if workspace_pose is None else np.asarray(workspace_pose, np.float64)
        self.fill_holes = fill_holes

    def observe(self, frames, instruction: str) -> tuple[TensorDict, Heightmaps]:
        """The env-layout observation of the fused maps (``OBS_IMAGE [3, H, W]``, ``OBS_HEIGHT [1, H, W]``,
        ``INSTRUCTION``) and the maps themselves."""
        if not isinstance(instruction, str) or not instruction.strip():
            raise ValueError(f"instruction: expected a non-empty string, got {instruction!r}")
        maps = fuse_frames(frames, self.cameras, self.workspace_pose, self.fill_holes)
        td = TensorDict({
            keys.OBS_IMAGE: torch.from_numpy(np.ascontiguousarray(maps.color.transpose(2, 0, 1))),
            keys.OBS_HEIGHT: torch.from_numpy(maps.height)[None],
            keys.INSTRUCTION: instruction,
        }, batch_size=[])
        return td, maps

    def plan(self, frames, instruction: str) -> Plan:
        """Fuse ``frames``, run the policy on the maps and ``instruction``, and turn its actions into
        base-frame tool poses (module doc: heights and frames)."""
        td, maps = self.observe(frames, instruction)
        td = self.policy(td)
        pick = td.get(keys.ACTION_PICK).detach().double().cpu().reshape(3)
        place = td.get(keys.ACTION_PLACE).detach().double().cpu().reshape(3)
        pix = xy_to_pixels(torch.stack([pick, place]))
        height = td.get(keys.OBS_HEIGHT)
        xyz = pixels_to_xyz(pix, height[None].expand(2, *height.shape)).numpy()
        xyz[1, 2] += xyz[0, 2] - BOUNDS[2, 0]  # the place surface, lifted by the carried object's height
        pick_yaw, place_yaw = float(pick[2]), float(place[2])
        return Plan(Pose.from_workspace(xyz[0], pick_yaw, self.workspace_pose),
                    Pose.from_workspace(xyz[1], place_yaw, self.workspace_pose),
                    xyz[0], xyz[1], pick_yaw, place_yaw, maps, td)

    def step(self, robot: Robot, frames, instruction: str) -> Plan:
        """Plan on ``frames`` and execute the pick and place through ``robot``."""
        plan = self.plan(frames, instruction)
        pick_and_place(robot, plan.pick, plan.place)
        return plan

"""Deployment: calibrated RGB-D frames → the tabletop envs' colour and height maps → a trained policy →
pick and place tool poses in the robot base frame → a robot (``docs/deploy.md``).

``from lavaman_rl.deploy import CameraSpec, DeployPipeline, PyBulletRobot, fuse_frames``
"""

from .camera import CameraSpec
from .heightmap import Heightmaps, bin_points, fuse_frames, map_agreement
from .pipeline import DeployPipeline, Plan, load_policy
from .robot import Pose, PyBulletRobot, Robot, pick_and_place

__all__ = ["CameraSpec", "Heightmaps", "bin_points", "fuse_frames", "map_agreement", "DeployPipeline", "Plan",
           "load_policy", "Pose", "Robot", "PyBulletRobot", "pick_and_place"]

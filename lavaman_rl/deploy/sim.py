"""Simulated RGB-D cameras in the PyBullet tabletop scene: perspective views around the table that
stand in for calibrated real cameras (``CameraSpec`` with OpenCV intrinsics and camera-to-base poses).

In the simulator the workspace frame (the frame of ``BOUNDS``) is the PyBullet world frame, and the
robot base frame is the Panda's base, at ``ROBOT_BASE`` in it; so the cameras' extrinsics, the
reconstructed maps and the robot's poses go through the same base <-> workspace transform a real
setup calibrates (``workspace_pose``).
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from lavaman_rl.envs.tabletop.world import ROBOT_BASE

from .camera import CameraSpec

__all__ = ["BASE_POSE", "WORKSPACE_POSE", "RIG", "look_at", "fov_intrinsics", "sim_cameras", "render_rgbd"]

BASE_POSE = np.eye(4)
BASE_POSE[:3, 3] = ROBOT_BASE  # base-to-world (the robot base in the PyBullet world)
WORKSPACE_POSE = np.linalg.inv(BASE_POSE)  # workspace-to-base: the workspace frame is the world frame

_CENTRE = (0.5, 0.0, 0.0)
# eye positions (world frame, m) looking at the workspace centre: in front of the table, then its two
# far corners; the first two or all three are used
RIG = {
    "front": (1.25, 0.0, 0.8),
    "left": (0.95, 0.75, 0.75),
    "right": (0.95, -0.75, 0.75),
}
_NEAR, _FAR = 0.05, 3.0
# PyBullet's OpenGL camera looks along -z with +y up; the OpenCV optical frame looks along +z, +y down
_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world pose ``[4, 4]`` of an OpenCV optical frame at ``eye`` looking at ``target``."""
    eye, target, up = (np.asarray(a, np.float64) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], -1)
    pose[:3, 3] = eye
    return pose


def fov_intrinsics(fov_y_deg: float, height: int, width: int) -> np.ndarray:
    """K ``[3, 3]`` of an ideal pinhole with vertical field of view ``fov_y_deg``, square pixels and
    the principal point at the image centre."""
    f = (height / 2) / np.tan(np.radians(fov_y_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


def sim_cameras(names=("front", "left", "right"), image_size=(480, 640), fov_y_deg: float = 45.0) -> list[CameraSpec]:
    """Perspective cameras of ``RIG`` (extrinsics camera-to-base) sized ``image_size = (H, W)``."""
    unknown = [n for n in names if n not in RIG]
    if unknown:
        raise ValueError(f"cameras: unknown {unknown}; the simulated rig has {sorted(RIG)}")
    k = fov_intrinsics(fov_y_deg, *image_size)
    return [CameraSpec(k, WORKSPACE_POSE @ look_at(RIG[n], _CENTRE), tuple(image_size), name=n) for n in names]


def _projection(k: np.ndarray, height: int, width: int) -> list[float]:
    """OpenGL projection (column-major 16) whose image is the pinhole ``k``'s, pixel centres at integers.

    TinyRenderer samples pixel ``(r, c)`` at NDC ``(-1 + 2c/W, 1 - 2(r+1)/H)`` (a pixel corner, not
    its centre), so the principal point is shifted by half a pixel (-½ in x, +½ in y) to put the
    samples where ``k`` says (checked against ray casts: the depth then agrees to within the 0.1 mm
    the visual mat lies under the collision plane)."""
    n, f = _NEAR, _FAR
    proj = np.zeros((4, 4))
    proj[0, 0] = 2 * k[0, 0] / width
    proj[0, 1] = -2 * k[0, 1] / width
    proj[0, 2] = 1 - 2 * k[0, 2] / width
    proj[1, 1] = 2 * k[1, 1] / height
    proj[1, 2] = (2 * k[1, 2] + 2) / height - 1
    proj[2, 2] = -(f + n) / (f - n)
    proj[2, 3] = -2 * f * n / (f - n)
    proj[3, 2] = -1.0
    return proj.T.reshape(-1).tolist()


def render_rgbd(client: int, cam: CameraSpec) -> tuple[np.ndarray, np.ndarray]:
    """``(color uint8 [H, W, 3], depth float32 [H, W])`` seen by ``cam`` in the PyBullet ``client``:
    depth in metres along the optical axis, 0 where the ray hits nothing (TinyRenderer, no shadows)."""
    h, w = cam.image_size
    world_from_gl = BASE_POSE @ cam.extrinsics @ _GL_FROM_CV
    view = np.linalg.inv(world_from_gl).T.reshape(-1).tolist()  # column-major
    _, _, rgba, buf, _ = p.getCameraImage(w, h, view, _projection(cam.intrinsics, h, w),
                                          renderer=p.ER_TINY_RENDERER, shadow=0,
                                          flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=client)
    rgba = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)
    buf = np.asarray(buf, dtype=np.float64).reshape(h, w)
    depth = _FAR * _NEAR / (_FAR - (_FAR - _NEAR) * buf)  # the depth buffer's inverse, metres along z
    depth[buf >= 1.0 - 1e-7] = 0.0  # far plane: nothing there
    return np.ascontiguousarray(rgba[..., :3]), depth.astype(np.float32)

"""The PyBullet tabletop world: plane, workspace, a Franka Panda carrying a suction cup or a
spatula, objects, the pick-and-place and push primitives, and the top-down camera.

Motion model (chosen for speed, see docs/tabletop.md): the arm is kinematic. For every waypoint
of a primitive (approach, contact, retreat at ``TRAVEL_Z``) inverse kinematics gives the joint
angles, which are set directly; the suction tip is where forward kinematics puts it. The arm's
own collision shapes are disabled, so it never disturbs the scene. The suction cup follows CLIPort:
it descends onto whatever is under the tip, attaches the touched body with a fixed constraint if
that body is a movable object, carries it (kinematically) to the place pose, lowers it until it
touches something, and releases it; only then does physics run until the scene settles. The push
primitive is fully dynamic: a spatula body, driven by a constraint, sweeps objects along a line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as p
import pybullet_data

from .camera import BOUNDS, TopDownCamera

TIME_STEP = 1.0 / 240.0
PARK = (-0.3, 0.0, 0.1)  # where the spatula waits between pushes, out of the camera's view
TRAVEL_Z = 0.32  # height of the tool tip between approach and retreat (m)
ROBOT_BASE = (0.1, 0.0, 0.0)
REACH = 0.78  # horizontal distance from the base the tip reaches at table height (m)
EE_LINK = 11  # panda_grasptarget
TIP_OFFSET = 0.05  # suction tip below the grasp target (m)
READY_JOINTS = (0.0, -0.4, 0.0, -2.4, 0.0, 2.0, 0.8)  # IK seed and rest pose, tip above the table
HOME_JOINTS = (2.9, 0.0, 0.0, -2.0, 0.0, 2.0, 0.785)  # folded behind the base, out of view
SETTLE_MIN, SETTLE_MAX, SETTLE_CHUNK = 12, 480, 12
LIN_TOL, ANG_TOL = 0.01, 0.2
PUSH_SETTLE_MAX = 120  # after a sweep, loose blocks rest within 0.5 s; stragglers barely move


def yaw_quat(yaw: float) -> tuple:
    return p.getQuaternionFromEuler((0.0, 0.0, float(yaw)))


def quat_yaw(q) -> float:
    return float(p.getEulerFromQuaternion(q)[2])


@dataclass
class ObjectInfo:
    """What the world knows about a body: ``symmetry`` (yaw period in radians, 0 = fully
    symmetric), ``movable`` (suction may pick it) and ``footprint`` (local xy sample points
    ``[K, 2]`` of its base, for zone goals) and ``grasp``."""

    symmetry: float
    movable: bool
    footprint: np.ndarray
    grasp: tuple = (0.0, 0.0)  # local xy of the suction point the oracle uses


class World:
    """A PyBullet DIRECT client with the tabletop scene. Objects are added by tasks."""

    def __init__(self):
        self.client = p.connect(p.DIRECT)
        self.camera = TopDownCamera()
        self.objects: dict[int, ObjectInfo] = {}
        self.held: int | None = None
        self.n_physics_steps = 0
        self._vis_cache: dict = {}

    # -- scene -----------------------------------------------------------------------------------
    def reset(self, solver_iterations: int = 50, time_step: float = TIME_STEP) -> None:
        """Rebuild the scene: ground, mat, arm (at home) and suction cup; no task objects."""
        c = self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -9.8, physicsClientId=c)
        self.time_step = float(time_step)
        p.setPhysicsEngineParameter(fixedTimeStep=self.time_step,
                                    numSolverIterations=solver_iterations, physicsClientId=c)
        self._vis_cache = {}
        self.objects = {}
        self.held, self._grip = None, None
        # ground: an infinite collision plane at z = 0 whose visual is a dark mat just larger
        # than the camera's view (a body without a visual would be drawn from its collision
        # shape, and TinyRenderer mis-clips an infinite plane)
        ground = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        ext = (BOUNDS[:2, 1] - BOUNDS[:2, 0]) / 2 + 0.05
        mat = p.createVisualShape(p.GEOM_BOX, halfExtents=[ext[0], ext[1], 0.0002],
                                  visualFramePosition=[*BOUNDS[:2].mean(1), -0.0003],
                                  rgbaColor=[0.22, 0.22, 0.22, 1], physicsClientId=c)
        self.plane = p.createMultiBody(0, ground, mat, [0, 0, 0], physicsClientId=c)
        p.changeDynamics(self.plane, -1, lateralFriction=0.8, physicsClientId=c)
        self.robot = p.loadURDF(pybullet_data.getDataPath() + "/franka_panda/panda.urdf",
                                ROBOT_BASE, useFixedBase=True,
                                flags=p.URDF_IGNORE_VISUAL_SHAPES, physicsClientId=c)
        n = p.getNumJoints(self.robot, physicsClientId=c)
        for link in range(-1, n):
            p.setCollisionFilterGroupMask(self.robot, link, 0, 0, physicsClientId=c)
        info = [p.getJointInfo(self.robot, j, physicsClientId=c) for j in range(7)]
        self._lo = [i[8] for i in info]
        self._hi = [i[9] for i in info]
        self._rng = [h - l for l, h in zip(self._lo, self._hi)]
        for j in (9, 10):  # close the fingers around the suction cup
            p.resetJointState(self.robot, j, 0.0, physicsClientId=c)
        cup = p.createVisualShape(p.GEOM_CYLINDER, radius=0.012, length=TIP_OFFSET,
                                  rgbaColor=[0.6, 0.6, 0.6, 1], physicsClientId=c)
        self.tool = p.createMultiBody(0, -1, cup, basePosition=[0, 0, 1], physicsClientId=c)
        self.tip_yaw = 0.0
        self.move_joints(HOME_JOINTS)

    def close(self) -> None:
        if self.client is not None and p.isConnected(self.client):
            p.disconnect(self.client)
        self.client = None

    def visual(self, key, make):
        """Reuse one visual/collision shape per key within an episode (cheap body creation)."""
        if key not in self._vis_cache:
            self._vis_cache[key] = make()
        return self._vis_cache[key]

    def add_body(self, col: int, vis: int, pos, yaw: float = 0.0, mass: float = 0.1, *,
                 symmetry: float = 0.0, movable: bool = True, footprint=None,
                 friction: float = 0.8, grasp=(0.0, 0.0)) -> int:
        """Create a body from collision/visual shape ids and register it."""
        c = self.client
        body = p.createMultiBody(mass if movable else 0.0, col, vis, basePosition=pos,
                                 baseOrientation=yaw_quat(yaw), physicsClientId=c)
        p.changeDynamics(body, -1, lateralFriction=friction, physicsClientId=c)
        if footprint is None:
            lo, hi = p.getAABB(body, physicsClientId=c)
            # local axis-aligned footprint at yaw 0 approximated from the world AABB
            hx, hy = (hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2
            g = np.linspace(-1, 1, 5)
            footprint = np.stack(np.meshgrid(g * hx, g * hy), -1).reshape(-1, 2)
        self.objects[body] = ObjectInfo(symmetry, movable, np.asarray(footprint, np.float64),
                                        tuple(grasp))
        return body

    def box_shapes(self, half_extents, color):
        c = self.client
        key = ("box", tuple(np.round(half_extents, 6)), tuple(color))
        return self.visual(key, lambda: (
            p.createCollisionShape(p.GEOM_BOX, halfExtents=list(half_extents), physicsClientId=c),
            p.createVisualShape(p.GEOM_BOX, halfExtents=list(half_extents), rgbaColor=list(color),
                                physicsClientId=c)))

    def cylinder_shapes(self, radius: float, length: float, color):
        c = self.client
        key = ("cyl", round(radius, 6), round(length, 6), tuple(color))
        return self.visual(key, lambda: (
            p.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=length, physicsClientId=c),
            p.createVisualShape(p.GEOM_CYLINDER, radius=radius, length=length,
                                rgbaColor=list(color), physicsClientId=c)))

    def compound_shapes(self, key, boxes, color, mesh_path: str | None = None):
        """Collision as several boxes ``[(half_extents, (x, y, z), yaw), ...]``; visual the same
        boxes or the mesh at ``mesh_path``."""
        c = self.client
        half = [list(b[0]) for b in boxes]
        pos = [list(b[1]) for b in boxes]
        orn = [list(yaw_quat(b[2])) for b in boxes]

        def make():
            col = p.createCollisionShapeArray([p.GEOM_BOX] * len(boxes), halfExtents=half,
                                              collisionFramePositions=pos,
                                              collisionFrameOrientations=orn, physicsClientId=c)
            if mesh_path is None:
                vis = p.createVisualShapeArray([p.GEOM_BOX] * len(boxes), halfExtents=half,
                                               visualFramePositions=pos,
                                               visualFrameOrientations=orn,
                                               rgbaColors=[list(color)] * len(boxes),
                                               physicsClientId=c)
            else:
                vis = p.createVisualShape(p.GEOM_MESH, fileName=mesh_path, rgbaColor=list(color),
                                          physicsClientId=c)
            return col, vis

        return self.visual(("compound", key, tuple(color)), make)

    def mesh_shapes(self, mesh_path: str, color, collision: bool = True):
        c = self.client

        def make():
            col = (p.createCollisionShape(p.GEOM_MESH, fileName=mesh_path, physicsClientId=c)
                   if collision else -1)
            vis = p.createVisualShape(p.GEOM_MESH, fileName=mesh_path, rgbaColor=list(color),
                                      physicsClientId=c)
            return col, vis

        return self.visual(("mesh", mesh_path, tuple(color), collision), make)

    def get_pose(self, body: int):
        return p.getBasePositionAndOrientation(body, physicsClientId=self.client)

    def set_pose(self, body: int, pos, quat) -> None:
        p.resetBasePositionAndOrientation(body, pos, quat, physicsClientId=self.client)
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    @staticmethod
    def reachable(xy, margin: float = 0.0) -> bool:
        return math.hypot(xy[0] - ROBOT_BASE[0], xy[1] - ROBOT_BASE[1]) <= REACH - margin

    # -- observation -------------------------------------------------------------------------------
    def render(self):
        """``(color uint8 [H, W, 3], height float32 [H, W])`` of the workspace."""
        return self.camera.render(self.client)

    # -- arm ---------------------------------------------------------------------------------------
    def move_joints(self, q) -> None:
        for j, v in enumerate(q):
            p.resetJointState(self.robot, j, v, physicsClientId=self.client)
        self._sync_tool()

    def tip_position(self) -> np.ndarray:
        ls = p.getLinkState(self.robot, EE_LINK, computeForwardKinematics=True,
                            physicsClientId=self.client)
        rot = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        return np.array(ls[4]) + rot[:, 2] * TIP_OFFSET

    def _sync_tool(self) -> np.ndarray:
        """Move the suction tool onto the end effector; returns the tip xyz."""
        ls = p.getLinkState(self.robot, EE_LINK, computeForwardKinematics=True,
                            physicsClientId=self.client)
        rot = np.array(p.getMatrixFromQuaternion(ls[5])).reshape(3, 3)
        centre = np.array(ls[4]) + rot[:, 2] * (TIP_OFFSET / 2)
        p.resetBasePositionAndOrientation(self.tool, centre, ls[5], physicsClientId=self.client)
        return np.array(ls[4]) + rot[:, 2] * TIP_OFFSET

    def move_tip(self, xyz, yaw: float) -> np.ndarray:
        """IK the suction tip to ``xyz`` pointing down with ``yaw``; returns the reached tip xyz.
        A held object follows rigidly."""
        c = self.client
        orn = p.getQuaternionFromEuler((math.pi, 0.0, -float(yaw)))
        target = np.asarray(xyz, np.float64) + np.array([0, 0, TIP_OFFSET])
        for j in range(7):  # seed every solve the same way: the result depends only on the target
            p.resetJointState(self.robot, j, READY_JOINTS[j], physicsClientId=c)
        for _ in range(3):
            q = p.calculateInverseKinematics(
                self.robot, EE_LINK, target.tolist(), orn, lowerLimits=self._lo,
                upperLimits=self._hi, jointRanges=self._rng, restPoses=list(READY_JOINTS),
                maxNumIterations=80, residualThreshold=1e-5, physicsClientId=c)
            for j in range(7):
                p.resetJointState(self.robot, j, q[j], physicsClientId=c)
        tip = self._sync_tool()
        self.tip_yaw = float(yaw)
        if self.held is not None:
            self._carry(tip)
        return tip

    def home(self) -> None:
        self.move_joints(HOME_JOINTS)

    # -- suction -----------------------------------------------------------------------------------
    def _carry(self, tip) -> None:
        rel_pos, rel_yaw = self._grip
        cy, sy = math.cos(self.tip_yaw), math.sin(self.tip_yaw)
        pos = [tip[0] + cy * rel_pos[0] - sy * rel_pos[1],
               tip[1] + sy * rel_pos[0] + cy * rel_pos[1], tip[2] + rel_pos[2]]
        self.set_pose(self.held, pos, yaw_quat(self.tip_yaw + rel_yaw))

    def body_under(self, xy):
        """First body hit by a vertical ray at ``xy`` and the hit height: ``(body, z)``."""
        hit = p.rayTest([xy[0], xy[1], 1.0], [xy[0], xy[1], -0.01], physicsClientId=self.client)[0]
        return hit[0], float(hit[3][2])

    def suction_activate(self, tip) -> bool:
        """Attach the movable object touching the tip (if any) by a fixed constraint."""
        body, _ = self.body_under(tip)
        info = self.objects.get(body)
        if info is None or not info.movable:
            return False
        pos, quat = self.get_pose(body)
        yaw = quat_yaw(quat)
        d = np.asarray(pos) - tip
        cy, sy = math.cos(self.tip_yaw), math.sin(self.tip_yaw)
        rel = (cy * d[0] + sy * d[1], -sy * d[0] + cy * d[1], d[2])
        self._grip = (rel, yaw - self.tip_yaw)
        self.held = body
        tpos, tquat = self.get_pose(self.tool)
        inv_pos, inv_quat = p.invertTransform(tpos, tquat)
        rel_p, rel_q = p.multiplyTransforms(inv_pos, inv_quat, pos, quat)
        self._constraint = p.createConstraint(
            self.tool, -1, body, -1, p.JOINT_FIXED, [0, 0, 0], rel_p, [0, 0, 0],
            parentFrameOrientation=rel_q, physicsClientId=self.client)
        return True

    def suction_release(self) -> None:
        if self.held is not None:
            p.removeConstraint(self._constraint, physicsClientId=self.client)
            self.held, self._grip = None, None

    def _touching(self, body: int) -> bool:
        c = self.client
        lo, hi = p.getAABB(body, physicsClientId=c)
        m = 0.002
        for other, _ in p.getOverlappingObjects([lo[0] - m, lo[1] - m, lo[2] - m],
                                                [hi[0] + m, hi[1] + m, hi[2] + m],
                                                physicsClientId=c) or ():
            if other in (body, self.robot, self.tool):
                continue
            if p.getClosestPoints(body, other, 0.0005, physicsClientId=c):
                return True
        return False

    def _support_top(self, body: int) -> float:
        """Highest AABB top of the bodies under ``body``'s footprint column."""
        c = self.client
        lo, hi = p.getAABB(body, physicsClientId=c)
        top = 0.0
        for other, _ in p.getOverlappingObjects([lo[0], lo[1], -0.1], [hi[0], hi[1], lo[2]],
                                                physicsClientId=c) or ():
            if other in (body, self.robot, self.tool, self.plane):
                continue
            top = max(top, p.getAABB(other, physicsClientId=c)[1][2])
        return top

    # -- primitives --------------------------------------------------------------------------------
    def pick_place(self, pick, place) -> dict:
        """One CLIPort pick-and-place: ``pick``/``place`` are ``(x, y, yaw)``. Returns
        ``{"picked": body id or None}``. A pick on empty space simply fails."""
        px, py, pyaw = map(float, pick)
        qx, qy, qyaw = map(float, place)
        self.move_tip((px, py, TRAVEL_Z), pyaw)  # approach
        body, z = self.body_under((px, py))
        tip = self.move_tip((px, py, z), pyaw)  # contact
        picked = self.held if self.suction_activate(tip) else None
        self.move_tip((px, py, TRAVEL_Z), pyaw)  # retreat
        if picked is not None:
            self.move_tip((qx, qy, TRAVEL_Z), qyaw)  # approach place
            self._lower_held()
            self.suction_release()
            self.move_tip((qx, qy, TRAVEL_Z), qyaw)  # retreat
        self.home()
        self.settle()
        return {"picked": picked}

    def _lower_held(self) -> None:
        """Lower the carried object until it touches something (CLIPort's descend-to-contact):
        the object is moved down in 2 mm steps from just above the highest support under it,
        then the arm is solved once for the final height."""
        body = self.held
        c = self.client
        tip = self.tip_position()
        pos, quat = self.get_pose(body)
        lo = p.getAABB(body, physicsClientId=c)[0][2]
        dz = self._support_top(body) + 0.002 - lo  # move so the object's bottom is just above
        step = 0.002
        while True:
            nxt = dz - step
            p.resetBasePositionAndOrientation(body, [pos[0], pos[1], pos[2] + nxt], quat,
                                              physicsClientId=c)
            if lo + nxt < -0.001 or self._touching(body):
                break
            dz = nxt
        self.move_tip((tip[0], tip[1], tip[2] + dz), self.tip_yaw)  # the object follows

    def settle(self, max_steps: int = SETTLE_MAX) -> int:
        """Step physics until every movable object rests (or ``max_steps``); returns steps."""
        c = self.client
        bodies = [b for b, i in self.objects.items() if i.movable]
        n = 0
        while n < max_steps:
            for _ in range(SETTLE_CHUNK):
                p.stepSimulation(physicsClientId=c)
            n += SETTLE_CHUNK
            if n < SETTLE_MIN:
                continue
            still = True
            for b in bodies:
                v, w = p.getBaseVelocity(b, physicsClientId=c)
                if max(map(abs, v)) > LIN_TOL or max(map(abs, w)) > ANG_TOL:
                    still = False
                    break
            if still:
                break
        self.n_physics_steps += n
        return n

    # -- spatula -----------------------------------------------------------------------------------
    def add_spatula(self, width: float = 0.1) -> None:
        """Replace the suction cup by a spatula: a blade driven along the table by a constraint."""
        c = self.client
        col, vis = self.box_shapes((0.004, width / 2, 0.02), (0.6, 0.6, 0.6, 1))
        self.spatula = p.createMultiBody(1.0, col, vis, basePosition=list(PARK),
                                         physicsClientId=c)
        p.setCollisionFilterPair(self.spatula, self.plane, -1, -1, 0, physicsClientId=c)
        self._spatula_c = p.createConstraint(self.spatula, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0],
                                             [0, 0, 0], list(PARK), physicsClientId=c)

    def push(self, start, end, speed: float = 0.8) -> None:
        """Sweep the spatula from ``start`` to ``end`` (xy, m) at table height, blade
        perpendicular to the motion; then lift, home and settle."""
        c = self.client
        s, e = np.asarray(start[:2], np.float64), np.asarray(end[:2], np.float64)
        d = e - s
        length = float(np.linalg.norm(d))
        yaw = math.atan2(d[1], d[0]) if length > 1e-9 else 0.0
        z = 0.022
        q = yaw_quat(yaw)

        def drive(xy, steps):
            p.changeConstraint(self._spatula_c, [xy[0], xy[1], z], q, maxForce=200,
                               physicsClientId=c)
            for _ in range(steps):
                p.stepSimulation(physicsClientId=c)
            self.n_physics_steps += steps

        self.set_pose(self.spatula, [s[0], s[1], z], q)
        self.move_tip((s[0], s[1], z + 0.02), yaw)
        n = max(1, int(math.ceil(length / (speed * self.time_step))))
        for i in range(1, n + 1):
            xy = s + d * (i / n)
            drive(xy, 1)
            if i % 8 == 0 or i == n:
                self.move_tip((xy[0], xy[1], z + 0.02), yaw)
        drive(e, 6)
        self.set_pose(self.spatula, list(PARK), q)
        p.changeConstraint(self._spatula_c, list(PARK), q, maxForce=200, physicsClientId=c)
        self.home()
        self.settle(PUSH_SETTLE_MAX)

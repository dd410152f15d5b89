"""Scripted experts for the five Franka Kitchen tasks (waypoints + Jacobian IK → joint velocities).

Each task is a short list of phases. A phase gives an end-effector target (position, and a rotation
relative to the start orientation) computed from the *current* simulator state — handle, knob and
switch sites, hinge angles — plus a gripper command and an exit test. Every step the target error is
turned into a Cartesian velocity, mapped to arm joint velocities with damped least squares on the
MuJoCo Jacobians of the ``end_effector`` site, scaled to the env's ``[-1, 1]`` action (2 rad/s) and
perturbed with small seeded Gaussian noise.

The hinge-cabinet door needs more than that: its handle bar is reachable only in a posture far from
the start (base turned ~100°, wrist near its limit), and it slips out of a front grasp when pulled.
That plan first moves in joint space to an inverse-kinematics solution of the pre-grasp pose, then
tracks the point between the finger pads exactly (each step solves the pose IK on a scratch copy of
the simulator state) with gravity feed-forward, and grasps the bar from the side so that the pull
presses on a finger instead of relying on friction.

``KitchenExpert(env, seed)`` is a TorchRL-style policy: ``expert(td)`` writes ``"action"``;
``env.rollout(T, expert)`` records a demonstration.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np
import torch
from tensordict import TensorDictBase

from lavaman_rl import keys

from .kitchen import KitchenEnv

__all__ = ["KitchenExpert"]

_DT = 0.08  # seconds per env step


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """3 × 3 rotation by ``angle`` about the unit ``axis``."""
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), float(angle))
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, q)
    return r.reshape(3, 3)


def _rot_about(p: np.ndarray, anchor: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    return anchor + _rot(axis, angle) @ (p - anchor)


def _rot_err(R_goal: np.ndarray, R_cur: np.ndarray) -> np.ndarray:
    """Rotation vector [3] (world frame, rad) that turns ``R_cur`` into ``R_goal``."""
    q, w = np.zeros(4), np.zeros(3)
    mujoco.mju_mat2Quat(q, (R_goal @ R_cur.T).reshape(-1))
    mujoco.mju_quat2Vel(w, q, 1.0)
    return w


def _dls(J: np.ndarray, err: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares: joint step for the task-space error ``err`` of Jacobian ``J [6, n]``."""
    return J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), err)


@dataclass
class _Phase:
    """target(s) -> (position [3], rotation [3,3] relative to start, gripper +1 open / -1 close).

    ``control``: ``"site"`` moves the ``end_effector`` site with the velocity controller, ``"tip"``
    the finger-pad point ``tip()`` with the exact controller, ``"joint"`` moves in joint space to an
    IK solution of the target (solved once, when the phase starts). The phase ends after
    ``max_steps``, or once the moved point is within ``tol`` of the target position (``"joint"``:
    every joint within ``_JOINT_TOL`` of its goal; ``tol=None``: only ``max_steps``)."""

    target: Callable
    max_steps: int
    tol: float | None = None
    control: str = "site"
    q_goal: np.ndarray | None = None


# joint-space moves end within this many rad of the goal on every joint
_JOINT_TOL = 0.05
# velocity per unit action of the arm joints: joints 1-4 (servo kp 870, damping 100) and 5-7
# (kp 120, damping 10) turn at about 139 a / 100 and 19.2 a / 10 rad/s
_JOINT_SPEED = np.array([1.39, 1.39, 1.39, 1.39, 1.92, 1.92, 1.92])


class KitchenExpert:
    """Scripted expert for ``env`` (a ``KitchenEnv``); ``noise`` is the action noise std."""

    def __init__(self, env: KitchenEnv, seed: int = 0, noise: float = 0.05):
        if not isinstance(env, KitchenEnv):
            raise TypeError(f"env: expected a KitchenEnv, got {type(env).__name__}")
        self.env = env
        self.m, self.d = env.model, env.data
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        self._ee = self.m.site("end_effector").id
        # the joint range the servos can reach: the robot's bounds within the actuators' ctrlrange
        bound, ctrl = env._gym.robot_env.robot_pos_bound[:7], self.m.actuator_ctrlrange[:7]
        self._limits = np.stack([np.maximum(bound[:, 0], ctrl[:, 0]), np.minimum(bound[:, 1], ctrl[:, 1])], 1)
        self._kp = self.m.actuator_gainprm[:7, 0].copy()
        m = self.m
        self._pads = [g for g in range(m.ngeom) if m.geom_contype[g] and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
                      and m.body(m.geom_bodyid[g]).name.endswith(("leftfinger", "rightfinger"))]
        if not self._pads:
            raise RuntimeError("KitchenExpert: no finger-pad capsules (bodies *leftfinger / *rightfinger) in the model")
        self._scratch = mujoco.MjData(m)
        self._q_nom = np.array([0.0, -0.9, 0.0, -2.2, 0.0, 1.6, 0.8])
        self.null_gain = 0.5
        self.door_yaw, self.door_pitch, self.door_dz = 0.55, 0.5, -0.06
        self.reset()

    # -- state accessors ------------------------------------------------------------------------
    def site(self, name: str) -> np.ndarray:
        return self.d.site(name).xpos.copy()

    def ee(self) -> np.ndarray:
        return self.d.site_xpos[self._ee].copy()

    def tip(self, d: mujoco.MjData | None = None) -> np.ndarray:
        """The point between the finger pads [3] (what a grasp closes on)."""
        d = self.d if d is None else d
        return d.geom_xpos[self._pads].mean(0)

    def qpos(self, joint: str) -> float:
        return float(self.d.joint(joint).qpos[0])

    def reset(self) -> None:
        """Restart the plan from the current (reset) state: hinge anchors, axes, start orientation."""
        mujoco.mj_kinematics(self.m, self.d)
        self.k = 0
        self.steps_in_phase = 0
        self.R0 = self.d.site_xmat[self._ee].reshape(3, 3).copy()
        self.phases = getattr(self, f"_plan_{self.env.task_name}")()

    # -- control --------------------------------------------------------------------------------
    def _ik(self, pos: np.ndarray, rot: np.ndarray, max_speed: float = 0.8) -> np.ndarray:
        """Arm joint velocities [7] (rad/s) that move the end effector towards (pos, rot @ R0)."""
        jacp = np.zeros((3, self.m.nv))
        jacr = np.zeros((3, self.m.nv))
        mujoco.mj_jacSite(self.m, self.d, jacp, jacr, self._ee)
        J = np.vstack([jacp[:, :7], jacr[:, :7]])
        v = (pos - self.ee()) / _DT * 0.7
        speed = np.linalg.norm(v)
        if speed > max_speed:
            v *= max_speed / speed
        w = _rot_err(rot @ self.R0, self.d.site_xmat[self._ee].reshape(3, 3))
        w = np.clip(w / _DT * 0.4, -1.5, 1.5)
        err = np.concatenate([v, w])
        q = self.d.qpos[:7]
        lo, hi = self._limits[:, 0] + 0.05, self._limits[:, 1] - 0.05
        free = np.ones(7, bool)
        dq = np.zeros(7)
        for _ in range(3):  # lock joints that would cross a limit, re-solve with the others
            Jf = J[:, free]
            dq_f = _dls(Jf, err, 0.05**2)
            # nullspace pull towards the nominal posture keeps the arm away from its limits
            null = np.eye(Jf.shape[1]) - np.linalg.pinv(Jf) @ Jf
            dq_f += null @ (self.null_gain * (self._q_nom[free] - q[free]))
            dq[:] = 0.0
            dq[free] = dq_f
            bad = free & (((q + dq * _DT) < lo) & (dq < 0) | ((q + dq * _DT) > hi) & (dq > 0))
            if not bad.any():
                break
            free &= ~bad
        return dq

    def _gravity(self) -> np.ndarray:
        """Arm action [7] whose servo torque holds the arm against gravity (the servo target is the
        measured position + 2 a dt, so a = bias torque / (kp 2 dt))."""
        return self.d.qfrc_bias[:7] / (self._kp * 2 * _DT)

    def _solve_pose(self, tip: np.ndarray, R: np.ndarray, iters: int = 300, margin: float = 0.05) -> np.ndarray:
        """Joint positions [7] that put ``tip()`` at ``tip`` with hand orientation ``R``: damped least
        squares on the scratch copy from the current posture, ``margin`` rad inside the joint limits.
        Many small iterations (``iters`` > 10) find a posture; a few full ones track a small step."""
        m, d = self.m, self._scratch
        d.qpos[:] = self.d.qpos
        lo, hi = self._limits[:, 0] + margin, self._limits[:, 1] - margin
        rate, damping = (0.3, 1e-3) if iters > 10 else (1.0, 1e-4)
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        for _ in range(iters):
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            p = self.tip(d)
            mujoco.mj_jac(m, d, jacp, jacr, p, m.site_bodyid[self._ee])
            err = np.concatenate([tip - p, _rot_err(R, d.site_xmat[self._ee].reshape(3, 3))])
            dq = _dls(np.vstack([jacp[:, :7], jacr[:, :7]]), err, damping)
            d.qpos[:7] = np.clip(d.qpos[:7] + rate * dq, lo, hi)
        return d.qpos[:7].copy()

    def _ik_tip(self, pos: np.ndarray, rot: np.ndarray, speed: float = 0.5, turn: float = 1.0) -> np.ndarray:
        """Arm action [7] that moves ``tip()`` towards ``pos`` (at most ``speed`` m/s) and the hand
        towards ``rot @ R0`` (at most ``turn`` rad/s): the joint step is solved exactly for the
        clamped pose, with gravity feed-forward."""
        cur = self.tip()
        step = pos - cur
        n = np.linalg.norm(step)
        if n > speed * _DT:
            step *= speed * _DT / n
        R_cur = self.d.site_xmat[self._ee].reshape(3, 3)
        w = _rot_err(rot @ self.R0, R_cur)
        angle = np.linalg.norm(w)
        R_goal = _rot(w / angle, min(angle, turn * _DT)) @ R_cur if angle > 1e-9 else R_cur
        q = self._solve_pose(cur + step, R_goal, iters=4, margin=0.02)
        a = (q - self.d.qpos[:7]) / _DT / _JOINT_SPEED
        peak = np.abs(a).max()
        if peak > 0.9:  # keep the direction of the joint step
            a *= 0.9 / peak
        return a + self._gravity()

    def _goal_posture(self, ph: _Phase) -> np.ndarray:
        """The joint phase's IK solution [7], solved on first use (when the phase starts)."""
        if ph.q_goal is None:
            pos, rot, _ = ph.target(self)
            ph.q_goal = self._solve_pose(pos, rot @ self.R0)
        return ph.q_goal

    def _joint_move(self, ph: _Phase) -> np.ndarray:
        """Arm action [7] towards the phase's IK solution (joint speed ≤ 1.2 rad/s)."""
        v = (self._goal_posture(ph) - self.d.qpos[:7]) / _DT * 0.5
        v *= min(1.0, 1.2 / max(np.abs(v).max(), 1e-9))
        return v / _JOINT_SPEED + self._gravity()

    def _done(self, ph: _Phase) -> bool:
        if ph.control == "joint":
            return bool(np.abs(self._goal_posture(ph) - self.d.qpos[:7]).max() < _JOINT_TOL)
        if ph.tol is None:
            return False
        point = self.tip() if ph.control == "tip" else self.ee()
        return bool(np.linalg.norm(point - ph.target(self)[0]) < ph.tol)

    def action(self) -> np.ndarray:
        """The next action (float64 [9] in [-1, 1]) for the current simulator state."""
        while self.k < len(self.phases) - 1:
            ph = self.phases[self.k]
            if self._done(ph) or self.steps_in_phase >= ph.max_steps:
                self.k += 1
                self.steps_in_phase = 0
            else:
                break
        ph = self.phases[self.k]
        pos, rot, grip = ph.target(self)
        self.steps_in_phase += 1
        a = np.zeros(9)
        if ph.control == "joint":
            a[:7] = self._joint_move(ph)
        elif ph.control == "tip":
            a[:7] = self._ik_tip(pos, rot)
        else:
            a[:7] = self._ik(pos, rot)
        a[7:] = grip
        a[:7] += self.rng.normal(0.0, self.noise, size=7)
        return np.clip(a, -1.0, 1.0)

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        if self.env._t == 0:  # first step of an episode: restart the plan from the reset state
            self.reset()
        td.set(keys.ACTION, torch.as_tensor(self.action(), dtype=torch.float32))
        return td

    # -- plans ------------------------------------------------------------------------------------
    _I = np.eye(3)
    _Y = np.array([0.0, -1.0, 0.0])  # towards the robot

    def _approach(self, site: str, offset, standoff: float = 0.12, grip: float = 1.0,
                  pre_tol: float = 0.04, at_tol: float = 0.025):
        """Two phases: stand off from (site + offset) towards the robot, then reach it, the hand in
        its start orientation."""
        off = np.asarray(offset, float)
        R = self._I
        pre = lambda s: s.site(site) + off + standoff * self._Y  # noqa: E731
        at = lambda s: s.site(site) + off  # noqa: E731
        return [
            _Phase(lambda s: (pre(s), R, grip), 30, pre_tol),
            _Phase(lambda s: (at(s), R, grip), 10, at_tol),
        ]

    def _grasp(self, hold):
        return _Phase(lambda s: (hold(s), self._I, -1.0), 4)

    def _plan_slide_door(self):
        # push the handle of the sliding door to the right (+x)
        site = self.env.task.site
        off = np.array([-0.07, 0.0, 0.0])
        ph = self._approach(site, off, grip=-1.0)
        push = lambda s: s.site(site) + off + np.array([0.12, 0.0, 0.0])  # noqa: E731
        ph.append(_Phase(lambda s: (push(s), self._I, -1.0), 10**6))
        return ph

    def _plan_flip_switch(self):
        # the switch lever turns about z and its tip moves towards -x: push it from its right side,
        # raising the target by the fingers' sag below the lever (contact pushes them down)
        site = self.env.task.site
        off = np.array([0.07, 0.0, 0.01])
        ph = self._approach(site, off, grip=-1.0, at_tol=0.012)

        def push(s):
            p = s.site(site)
            sag = p[2] - s.ee()[2]
            return p + off + np.array([-0.16, 0.0, 1.5 * sag]), self._I, -1.0

        ph.append(_Phase(push, 10**6))
        return ph

    def _plan_turn_knob(self):
        # grasp the knob, then turn the wrist about the knob's axis (the knob follows)
        site = self.env.task.site
        axis = self.d.joint("knob_Joint_2").xaxis.copy()
        ph = self._approach(site, np.zeros(3), pre_tol=0.025)  # the knob is small: align first

        def hold(s):
            s._hold = s.site(site)
            return s._hold, self._I, -1.0

        def turn(s):
            return s._hold, _rot(axis, s.qpos("knob_Joint_2") - 0.35), -1.0

        ph.append(_Phase(hold, 4))
        ph.append(_Phase(turn, 10**6))
        return ph

    def _plan_open_microwave(self):
        """Grasp the microwave handle, then pull it along its arc about the hinge (0.2 rad ahead), the
        hand turning by half the door angle."""
        site, joint, off = self.env.task.site, "microwave", np.zeros(3)
        anchor = self.d.joint(joint).xanchor.copy()
        axis = self.d.joint(joint).xaxis.copy()
        ph = self._approach(site, off)
        ph.append(self._grasp(lambda s: s.site(site) + off))

        def pull(s):
            # move the grasp point along its own arc about the hinge (the handle stays in the hand)
            p = _rot_about(s.ee(), anchor, axis, -0.2)
            p[2] = s.site(site)[2] + off[2]
            return p, _rot(axis, 0.5 * s.qpos(joint)), -1.0

        ph.append(_Phase(pull, 10**6))
        return ph

    def _plan_open_door(self):
        """Side grasp of the hinge-cabinet handle bar (vertical, z 2.44-2.76 m): fingers pointing left,
        forwards and up (yaw ``door_yaw`` from +y towards -x, pitch ``door_pitch``), closing
        horizontally across the bar, so that one finger sits between bar and door and the pull presses
        on it. The hand keeps its orientation while the bar turns inside the grasp (the bar is a
        cylinder about a vertical axis, parallel to the hinge)."""
        site = self.env.task.site
        joint = "right_hinge_cabinet"
        anchor = self.d.joint(joint).xanchor.copy()
        up = np.array([0.0, 0.0, 1.0])
        yaw, pitch = self.door_yaw, self.door_pitch
        along = np.array([-np.sin(yaw) * np.cos(pitch), np.cos(yaw) * np.cos(pitch), np.sin(pitch)])
        across = -np.cross(up, along)
        across /= np.linalg.norm(across)
        R = np.stack([np.cross(across, along), across, along], 1) @ self.R0.T  # relative to the start
        door = lambda s: _rot(up, s.qpos(joint))  # noqa: E731
        grasp = lambda s: s.site(site) + np.array([0.0, 0.0, self.door_dz])  # noqa: E731
        # pre-grasp: the fingers 10 cm back along themselves (the bar then slides in between them),
        # reached from 5 cm nearer the robot
        pre = lambda s: grasp(s) - door(s) @ (0.10 * along)  # noqa: E731
        pre_near = lambda s: pre(s) - np.array([0.0, 0.05, 0.0])  # noqa: E731
        return [
            _Phase(lambda s: (pre_near(s), R, 1.0), 50, control="joint"),
            _Phase(lambda s: (pre_near(s), R, 1.0), 10, 0.02, "tip"),
            _Phase(lambda s: (pre(s), R, 1.0), 10, 0.02, "tip"),
            _Phase(lambda s: (grasp(s), R, 1.0), 20, 0.01, "tip"),
            _Phase(lambda s: (grasp(s), R, -1.0), 4, control="tip"),
            # pull the bar along its arc about the hinge, 0.1 rad ahead
            _Phase(lambda s: (_rot_about(grasp(s), anchor, up, 0.1), R, -1.0), 10**6, control="tip"),
        ]

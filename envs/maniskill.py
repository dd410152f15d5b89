"""ManiSkill3 tabletop tasks behind a TorchRL ``EnvBase``, with language and motion-planned demos.

ManiSkill returns torch tensors with a leading sub-env dimension of 1 and an unbatched action
space, which TorchRL's ``GymWrapper`` mis-reads; this env talks to the ManiSkill env directly and
exposes the project's keys:

- ``("observation", "image")`` uint8 ``[3, H, W]`` from the task's ``base_camera`` (``pixels=True``),
- ``("observation", "state")`` float32 ``[S]``: robot qpos, qvel and the task's extra state, flattened
  (``env.state_layout``: part name → ``(start, stop)``),
- ``"language_instruction"``: the task's instruction,
- ``"action"`` float32 ``[A]``, the controller's action within the action spec's bounds. With
  ``pd_joint_pos`` (the default, which the motion planner needs) ``A = 8``: the 7 arm-joint position
  targets in radians (absolute, within the joint limits; ManiSkill does not clip them) and the gripper
  in ``[-1, 1]`` (1 open, -1 closed),
- ``"success"`` bool ``[1]``, an observation entry (``observation_spec``, False at reset): ManiSkill's
  ``info["success"]``,
- ``reward`` float32 ``[1]``; ``terminated`` (bool ``[1]``) is ManiSkill's own, and always set on
  success (none of the listed tasks has a failure condition), ``truncated`` after the task's registered
  ``max_steps`` (or ``max_steps=``), ``done`` = either.

Seeding (the rule of every env in ``lavaman_rl.envs``): after ``env.set_seed(s)`` the next reset builds
scene ``s`` (``reset(seed=s)`` of the ManiSkill env) and each further reset the next one (``s + 1``,
``s + 2``, ...), whatever the env did before; ``env.episode_seed`` is the seed of the current episode.
``set_seed`` returns TorchRL's next seed (``torchrl._utils.seed_generator(s)``), the one ``ParallelEnv``
gives its next worker. Before the first ``set_seed`` the resets build scenes 0, 1, ...

Motion-planned demonstrations (:meth:`ManiSkillEnv.plan_demo`): a planner failure (the solution gives
up, the episode ends unsolved, or mplib raises its ``RuntimeError`` for a path it cannot plan or
time-parameterise) is a failed demo (``None``, the reason in ``env.last_plan_status``); any other
exception propagates.

Needs a Vulkan device even without pixels (Debian: Mesa >= 23 lavapipe, see scripts/setup_system.sh);
``render_backend="cpu"`` is used. Tasks that download assets are not listed.
"""

from __future__ import annotations

import importlib.util
import os
import traceback
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, NonTensor, Unbounded
from torchrl.envs import EnvBase

from lavaman_rl import keys

os.environ.setdefault("MS_SKIP_ASSET_DOWNLOAD_PROMPT", "1")

# task -> (instruction, max_steps as registered by ManiSkill); none of these download assets
TASKS = {
    "PickCube-v1": ("pick up the red cube and move it to the green target", 50),
    "StackCube-v1": ("stack the red cube on top of the green cube", 50),
    "PushCube-v1": ("push the cube onto the red and white target", 50),
    "PullCube-v1": ("pull the cube back onto the red and white target", 50),
    "PlaceSphere-v1": ("place the blue ball into the bin", 50),
    "StackPyramid-v1": ("stack the three cubes into a pyramid", 250),
    "PegInsertionSide-v1": ("insert the peg into the hole on the side of the box", 100),
}


def _state_parts(obs: dict) -> list[tuple[str, torch.Tensor]]:
    """``(name, value)`` of the state's parts in order: qpos, qvel, then the ``extra`` entries by name."""
    return [("qpos", obs["agent"]["qpos"]), ("qvel", obs["agent"]["qvel"])] + [(k, obs["extra"][k]) for k in sorted(obs["extra"])]


def _flat_state(obs: dict) -> torch.Tensor:
    """qpos, qvel and every ``extra`` entry of a ManiSkill observation, flattened to float32 ``[S]``."""
    return torch.cat([torch.as_tensor(x).reshape(1, -1).float() for _, x in _state_parts(obs)], dim=-1)[0]


def _state_layout(obs: dict) -> dict[str, tuple[int, int]]:
    """Part name → ``(start, stop)`` of its entries in the flattened state."""
    layout, at = {}, 0
    for name, x in _state_parts(obs):
        n = torch.as_tensor(x).reshape(1, -1).shape[-1]
        layout[name], at = (at, at + n), at + n
    return layout


class ManiSkillEnv(EnvBase):
    """One ManiSkill3 tabletop task (CPU physics, one sub-env) as a TorchRL env.

    ``ManiSkillEnv("StackCube-v1", pixels=True, image_size=(128, 128))``. Seeds: after
    ``set_seed(s)`` the next reset builds scene ``s``, the one after ``s + 1``, ... (``episode_seed``).
    """

    batch_locked = True

    def __init__(self, task: str = "PickCube-v1", *, pixels: bool = True, image_size=(128, 128),
                 control_mode: str = "pd_joint_pos", max_steps: int | None = None, device="cpu"):
        if task not in TASKS:
            raise ValueError(f"unknown ManiSkill task {task!r}; known: {sorted(TASKS)}")
        super().__init__(device=device, batch_size=[])
        import gymnasium as gym
        import mani_skill.envs  # noqa: F401  (registers the tasks)

        self.task, self.pixels, self.control_mode = task, pixels, str(control_mode)
        self.instruction, default_steps = TASKS[task]
        self.max_steps = int(max_steps or default_steps)
        h, w = image_size
        self._gym = gym.make(task, obs_mode="rgb" if pixels else "state_dict", control_mode=control_mode,
                             render_backend="cpu", sensor_configs=dict(width=int(w), height=int(h)),
                             max_episode_steps=None)
        self.image_size = (int(h), int(w))
        self._next_seed, self._t = 0, 0
        self.episode_seed: int | None = None
        self.last_plan_status: str | None = None  # outcome of the last plan_demo / replay_demo / demo
        self._planner: "ManiSkillEnv | None" = None  # demo(): the state-only pd_joint_pos twin that plans
        obs, _ = self._gym.reset(seed=0)
        self.state_layout = _state_layout(obs)  # e.g. {"qpos": (0, 9), "qvel": (9, 18), "tcp_pose": (18, 25)}
        self._make_spec(self._gym.unwrapped.single_action_space, _flat_state(obs).numel())

    def _make_spec(self, action_space, state_dim: int) -> None:
        obs = {keys.OBS_STATE: Unbounded(shape=(state_dim,), dtype=torch.float32),
               keys.INSTRUCTION: NonTensor(shape=(), example_data=self.instruction),
               keys.SUCCESS: Categorical(2, shape=(1,), dtype=torch.bool)}
        if self.pixels:
            obs[keys.OBS_IMAGE] = Bounded(0, 255, shape=(3, *self.image_size), dtype=torch.uint8)
        self.observation_spec = Composite(obs)
        self.action_spec = Composite({keys.ACTION: Bounded(torch.as_tensor(action_space.low), torch.as_tensor(action_space.high),
                                                           shape=action_space.shape, dtype=torch.float32)})
        self.reward_spec = Composite({keys.REWARD: Unbounded(shape=(1,), dtype=torch.float32)})
        self.done_spec = Composite({k: Categorical(2, shape=(1,), dtype=torch.bool)
                                    for k in (keys.DONE, keys.TERMINATED, keys.TRUNCATED)})

    def _observation(self, obs: dict) -> dict:
        out = {keys.OBS_STATE: _flat_state(obs), keys.INSTRUCTION: self.instruction}
        if self.pixels:
            rgb = obs["sensor_data"]["base_camera"]["rgb"][0]  # [H, W, 3] uint8
            out[keys.OBS_IMAGE] = torch.as_tensor(rgb).permute(2, 0, 1).contiguous()
        return out

    def _set_seed(self, seed: int | None) -> None:
        self._next_seed = int(seed or 0)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        self.episode_seed = self._next_seed
        self._next_seed += 1
        obs, _ = self._gym.reset(seed=self.episode_seed)
        self._t = 0
        false = torch.zeros(1, dtype=torch.bool)
        return TensorDict({**self._observation(obs), keys.DONE: false, keys.TERMINATED: false.clone(),
                           keys.TRUNCATED: false.clone(), keys.SUCCESS: false.clone()}, batch_size=[])

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get(keys.ACTION)
        shape = self.full_action_spec[keys.ACTION].shape
        if action.shape != shape or not action.is_floating_point():
            raise ValueError(f"action: expected float {tuple(shape)}, got {action.dtype} {tuple(action.shape)}")
        if not torch.isfinite(action).all():
            raise ValueError(f"action: expected finite values, got {action.tolist()}")
        obs, reward, terminated, _, info = self._gym.step(action.detach().cpu().numpy()[None])
        self._t += 1
        success = bool(torch.as_tensor(info.get("success", False)).reshape(-1)[0])
        term = bool(torch.as_tensor(terminated).reshape(-1)[0]) or success
        trunc = self._t >= self.max_steps and not term
        flag = lambda b: torch.tensor([b], dtype=torch.bool)  # noqa: E731
        return TensorDict({**self._observation(obs),
                           keys.REWARD: torch.as_tensor(reward, dtype=torch.float32).reshape(1),
                           keys.DONE: flag(term or trunc), keys.TERMINATED: flag(term), keys.TRUNCATED: flag(trunc),
                           keys.SUCCESS: flag(success)}, batch_size=[])

    def close(self, *, raise_if_closed: bool = True):
        if getattr(self, "_planner", None) is not None:
            self._planner.close()
            self._planner = None
        if getattr(self, "_gym", None) is not None:
            self._gym.close()
            self._gym = None
        super().close(raise_if_closed=raise_if_closed)

    # -- motion-planned demonstrations -----------------------------------------------------------
    def plan_demo(self, seed: int) -> TensorDict | None:
        """Solves scene ``seed`` with ManiSkill's motion-planning solution for the task (mplib; needs
        ``control_mode="pd_joint_pos"``). Returns the steps ``[T]`` (observation, action, reward,
        success) or None when the planner fails or the episode does not succeed (why: the string
        ``self.last_plan_status``). Exceptions other than the planner's own failures propagate."""
        from mani_skill.examples.motionplanning.panda import solutions

        solve = getattr(solutions, "solve" + self.task.split("-")[0], None)
        if solve is None:
            raise ValueError(f"no motion-planning solution for {self.task}")
        recorder = _Recorder(self._gym, self)
        try:
            res = solve(recorder, seed=int(seed), debug=False, vis=False)
        except RuntimeError as e:
            if not raised_by_planner(e):
                raise
            self.last_plan_status = f"planner failed: {e}"
            return None
        if isinstance(res, int):
            self.last_plan_status = "planner failed: no plan to a target pose"
        elif not recorder.steps or not bool(recorder.steps[-1][keys.SUCCESS]):
            self.last_plan_status = "planned episode did not succeed"
        else:
            self.last_plan_status = "solved"
            return torch.stack(recorder.steps)
        return None


    def demo(self, seed: int) -> TensorDict | None:
        """A motion-planned demonstration of scene ``seed`` in this env's controller and observations:
        ``plan_demo`` under ``pd_joint_pos``; under another controller, the plan of a state-only
        ``pd_joint_pos`` twin (no rendering) replayed here by ``replay_demo``. None when planning or the
        replay fails (``self.last_plan_status`` says which)."""
        if self.control_mode == "pd_joint_pos":
            return self.plan_demo(seed)
        if self._planner is None:
            self._planner = ManiSkillEnv(self.task, pixels=False, control_mode="pd_joint_pos")
        plan = self._planner.plan_demo(seed)
        if plan is None:
            self.last_plan_status = self._planner.last_plan_status
            return None
        return self.replay_demo(plan.get(keys.ACTION), seed)

    def replay_demo(self, joint_actions: torch.Tensor, seed: int) -> TensorDict | None:
        """Replays a ``pd_joint_pos`` demonstration of scene ``seed`` (its actions ``[T, 8]``, e.g. those of
        ``plan_demo``) into this env's controller (``pd_ee_delta_pose``, ``pd_ee_delta_pos``,
        ``pd_joint_delta_pos``, ...) with ManiSkill's own conversion, the one ``replay_trajectory`` uses
        (``mani_skill.trajectory.utils.actions.conversion.from_pd_joint_pos``: a state-only twin env runs
        the original actions, and each of its joint targets becomes this controller's action, retried
        while clipped). Returns the steps ``[T']`` in this env's action space (observation, action,
        reward, success), or None when the replay does not end in success (``self.last_plan_status``)."""
        import gymnasium as gym
        from mani_skill.trajectory.utils.actions.conversion import from_pd_joint_pos

        if self.control_mode == "pd_joint_pos":
            raise ValueError("replay_demo converts pd_joint_pos demonstrations into another controller; this env "
                             "already uses pd_joint_pos (use plan_demo's steps as they are)")
        actions = torch.as_tensor(joint_actions, dtype=torch.float32)
        if actions.ndim != 2 or actions.shape[-1] != 8:
            raise ValueError(f"joint_actions: expected [T, 8] pd_joint_pos actions (7 arm targets + gripper), "
                             f"got {tuple(actions.shape)}")
        twin = gym.make(self.task, obs_mode="state_dict", control_mode="pd_joint_pos", render_backend="cpu",
                        max_episode_steps=None)
        try:
            twin.reset(seed=int(seed))
            recorder = _Recorder(self._gym, self)
            recorder.reset(seed=int(seed))
            from_pd_joint_pos(self.control_mode, actions.numpy(), twin, recorder)
        finally:
            twin.close()
        if not recorder.steps or not bool(recorder.steps[-1][keys.SUCCESS]):
            self.last_plan_status = f"replay under {self.control_mode} did not succeed"
            return None
        self.last_plan_status = "solved"
        return torch.stack(recorder.steps)


_PLANNER_PACKAGES = ("mplib", "toppra")


def raised_by_planner(exc: BaseException) -> bool:
    """True for a ``RuntimeError`` raised inside the motion planner (mplib, or toppra, which mplib uses
    for time parameterisation): mplib's way of saying a path cannot be planned or timed (e.g. "Fail to
    parameterize path"). Anything else (a TypeError from an API mismatch, an error in the env or the
    recorder) is not a planner failure."""
    frames = traceback.extract_tb(exc.__traceback__)
    if not isinstance(exc, RuntimeError) or not frames:
        return False
    roots = [Path(spec.origin).resolve().parent for spec in map(importlib.util.find_spec, _PLANNER_PACKAGES)
             if spec is not None and spec.origin]
    inner = Path(frames[-1].filename).resolve()
    return any(inner.is_relative_to(r) for r in roots)


class _Recorder:
    """Stands in for the gym env during planning: forwards everything and records each step."""

    def __init__(self, gym_env, env: ManiSkillEnv):
        self._gym, self._env = gym_env, env
        self.steps: list[TensorDict] = []
        self._obs = None

    def __getattr__(self, name):
        return getattr(self._gym, name)

    def reset(self, **kwargs):
        obs, info = self._gym.reset(**kwargs)
        self._obs, self.steps = self._env._observation(obs), []
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self._gym.step(action)
        a = torch.as_tensor(np.asarray(action, np.float32)).reshape(-1)
        self.steps.append(TensorDict({
            **{k: v for k, v in self._obs.items() if k != keys.INSTRUCTION},
            keys.ACTION: a, keys.REWARD: torch.as_tensor(reward, dtype=torch.float32).reshape(1),
            keys.SUCCESS: torch.as_tensor(info["success"]).reshape(1).bool()}, batch_size=[]))
        self._obs = self._env._observation(obs)
        return obs, reward, terminated, truncated, info

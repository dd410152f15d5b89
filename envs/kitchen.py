"""Franka Kitchen (gymnasium-robotics ``FrankaKitchen-v1``, MuJoCo) behind a TorchRL ``EnvBase``.

The benchmark protocol is R3M's (also used by Voltron, MPI and LaVA-Man, paper Table 3b): five
single-task episodes, a 9-D joint-velocity action and pixels from two fixed cameras.

- action ``"action"`` float32 ``[9]`` in ``[-1, 1]``: 7 arm joint velocities + 2 finger velocities,
  scaled by 2 rad/s (m/s) inside the simulator, frame skip 40 at 2 ms → one step is 0.08 s;
- ``("observation", "state")`` float32 ``[9]``: the 9 robot joint positions (R3M's ``proprio=9``),
  with the simulator's observation noise;
- ``("observation", "image")`` uint8 ``[3, 224, 224]``: the first of ``views``, rendered at 256 × 256 and
  centre-cropped to 224 (R3M's ``Resize(256) + CenterCrop(224)``); every further view goes to
  ``("observation", "image_<view>")``;
- ``"language_instruction"``: the task's instruction;
- ``"success"`` bool ``[1]``, an observation entry (``observation_spec``, False at reset): the simulator's
  task-completion signal (joint state within 0.3 of the goal). ``terminated`` is set on success (reward 1
  at that step), ``truncated`` at the task's horizon, ``done`` = either.

Seeding (the rule of every env in ``lavaman_rl.envs``): after ``env.set_seed(s)`` the next reset builds
episode ``s`` and each further reset the next one (``s + 1``, ``s + 2``, ...), whatever the env did
before; ``env.episode_seed`` is the seed of the current episode. Episode ``s`` draws, from
``numpy.random.default_rng(s)``, the simulator's reset seed (its observation noise) and then the arm's
start perturbation (``init_noise``). ``set_seed`` returns TorchRL's next seed
(``torchrl._utils.seed_generator(s)``), the one ``ParallelEnv`` gives its next worker. Before the first
``set_seed`` the resets build episodes 0, 1, ...

Cameras: the model in gymnasium-robotics has ``left_cap`` and ``right_cap``. R3M rendered the relay-kitchen
variants ``left_cap2`` / ``right_cap2`` of a mujoco-py model that is not installable here; by default
both cameras are moved to R3M-like viewpoints (``CAMERA_POS``, see ``docs/kitchen.md``). Rendering
defaults to the fast settings (no shadows, no reflections, no offscreen multisampling): ~20-40× faster
on CPU, the same scene without shadows (``benchmarks/kitchen_render_speed.py``).
"""

from __future__ import annotations

import atexit
import ctypes
import importlib
import os
import sys
import weakref
from dataclasses import dataclass


def _select_gl_backend() -> str:
    """Headless MuJoCo rendering: ``MUJOCO_GL`` if set, else EGL when libEGL loads, else OSMesa.

    MuJoCo fixes its GL backend when it is first imported (torchrl imports it early, before
    ``MUJOCO_GL`` may be set); the chosen backend's context class is then installed explicitly."""
    backend = os.environ.get("MUJOCO_GL", "").lower()
    if not backend:
        try:
            ctypes.CDLL("libEGL.so.1")
            backend = "egl"
        except OSError:
            backend = "osmesa"
        os.environ["MUJOCO_GL"] = backend
    if backend in ("egl", "osmesa") and "mujoco" in sys.modules:
        from mujoco.rendering.classic import gl_context

        current = getattr(gl_context, "GLContext", None)
        if current is None or not current.__module__.startswith(f"mujoco.{backend}"):
            gl_context.GLContext = importlib.import_module(f"mujoco.{backend}").GLContext
    return backend


GL_BACKEND = _select_gl_backend()

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, NonTensor, Unbounded
from torchrl.envs import EnvBase

from lavaman_rl import keys

__all__ = ["CAMERA_POS", "GL_BACKEND", "KitchenEnv", "KitchenTask", "TASKS", "VIEWS", "image_key", "make_renderer"]

VIEWS = ("left_cap", "right_cap")
# gymnasium-robotics places left_cap/right_cap at z = 1.8 m, looking into the counter top; R3M's
# relay-kitchen views (left_cap2/right_cap2) show the whole scene from above. The positions of the
# same-orientation cameras of RoboHive's kitchen (left_cam/right_cam) reproduce that viewpoint.
CAMERA_POS = {"left_cap": (-1.4, -0.75, 3.0), "right_cap": (1.4, -0.75, 3.0)}


@dataclass(frozen=True)
class KitchenTask:
    """One benchmark task.

    Attributes:
        element: the gymnasium-robotics task name (``tasks_to_complete``).
        instruction: the language instruction (paper Fig. "Tasks in the Franka Kitchen benchmark").
        horizon: episode length in steps of 0.08 s (R3M used 50 with its own demonstrations; ours are
            sized so the scripted expert finishes with slack, see docs/kitchen.md).
        site: the model site the expert interacts with.
        r3m_name: the R3M / mj_envs environment id of the same task (its demo pickles' file name).
    """

    element: str
    instruction: str
    horizon: int
    site: str
    r3m_name: str


TASKS: dict[str, KitchenTask] = {
    "turn_knob": KitchenTask(
        "bottom burner", "turn the stove top knob", 70, "knob2_site", "kitchen_knob1_on-v3"
    ),
    "open_door": KitchenTask(
        "hinge cabinet", "open the left door", 100, "hinge_site2", "kitchen_ldoor_open-v3"
    ),
    "flip_switch": KitchenTask(
        "light switch", "turn on the light", 50, "light_site", "kitchen_light_on-v3"
    ),
    "open_microwave": KitchenTask(
        "microwave", "open the microwave", 70, "microhandle_site", "kitchen_micro_open-v3"
    ),
    "slide_door": KitchenTask(
        "slide cabinet", "slide the right door", 60, "slide_site", "kitchen_sdoor_open-v3"
    ),
}


def image_key(view: str, views: tuple[str, ...]) -> tuple[str, str]:
    """TensorDict key of ``view``'s image: ``("observation","image")`` for ``views[0]``, else
    ``("observation", "image_<view>")``."""
    if view not in views:
        raise ValueError(f"view: expected one of {views}, got {view!r}")
    return keys.OBS_IMAGE if view == views[0] else ("observation", f"image_{view}")


_LIVE_RENDERERS: "weakref.WeakSet" = weakref.WeakSet()


def _close_live_renderers() -> None:
    """Close every renderer still open while the GL bindings are alive: left to the garbage collector
    at interpreter exit, MuJoCo's EGL context frees itself after its module globals are gone (or
    after ``mujoco.egl``'s own exit hook terminated the display) and prints a traceback per renderer."""
    for r in list(_LIVE_RENDERERS):
        r.close()
    _LIVE_RENDERERS.clear()


def make_renderer(model, size: int, fast: bool = True):
    """A ``mujoco.Renderer`` of ``size × size``; ``fast`` turns off shadows, reflections and
    offscreen multisampling (must run before the model's first render context is made). Closed at
    interpreter exit if still open."""
    import mujoco

    if fast:
        model.vis.quality.offsamples = 0
        model.vis.quality.shadowsize = 0
    renderer = mujoco.Renderer(model, height=size, width=size)
    if fast:
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    if not _LIVE_RENDERERS:  # registered after the GL backend's own exit hooks, so it runs before them
        atexit.unregister(_close_live_renderers)
        atexit.register(_close_live_renderers)
    _LIVE_RENDERERS.add(renderer)
    return renderer


class KitchenEnv(EnvBase):
    """One Franka Kitchen task as a TorchRL env (batch size ``[]``).

    Args:
        task: a key of ``TASKS`` (``turn_knob``, ``open_door``, ``flip_switch``, ``open_microwave``,
            ``slide_door``).
        views: cameras to render, each of ``VIEWS``; ``()`` renders nothing (state only).
        image_size: crop size (224); ``render_size``: rendered size before the centre crop (256).
        horizon: steps before truncation (default: the task's).
        fast_render: shadows / reflections / multisampling off (default True).
        init_noise: std (rad) of a seeded Gaussian perturbation of the arm's start joints; 0 gives
            the benchmark's fixed start.
        robot_noise_ratio, object_noise_ratio: the simulator's observation noise scales.
        r3m_cameras: move both cameras to ``CAMERA_POS`` (R3M-like viewpoints; default True); False
            keeps the model's own low camera positions.
    """

    def __init__(
        self,
        task: str = "open_microwave",
        views: tuple[str, ...] | list[str] = ("left_cap",),
        image_size: int = 224,
        render_size: int = 256,
        horizon: int | None = None,
        fast_render: bool = True,
        init_noise: float = 0.02,
        robot_noise_ratio: float = 0.01,
        object_noise_ratio: float = 0.0005,
        r3m_cameras: bool = True,
        device: str | torch.device = "cpu",
    ):
        if task not in TASKS:
            raise ValueError(f"task: expected one of {sorted(TASKS)}, got {task!r}")
        views = tuple(views)
        for v in views:
            if v not in VIEWS:
                raise ValueError(f"views: expected cameras from {VIEWS}, got {v!r}")
        if image_size > render_size:
            raise ValueError(
                f"image_size ({image_size}) must not exceed render_size ({render_size})"
            )
        super().__init__(device=device, batch_size=torch.Size([]))
        import gymnasium as gym
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        self.task_name = task
        self.task = TASKS[task]
        self.views = views
        self.image_size = int(image_size)
        self.render_size = int(render_size)
        self.horizon = int(horizon if horizon is not None else self.task.horizon)
        self.init_noise = float(init_noise)
        self._gym = gym.make(
            "FrankaKitchen-v1",
            tasks_to_complete=[self.task.element],
            terminate_on_tasks_completed=True,
            robot_noise_ratio=robot_noise_ratio,
            object_noise_ratio=object_noise_ratio,
            max_episode_steps=10**6,  # truncation is ours
        ).unwrapped
        self.model, self.data = self._gym.model, self._gym.data
        if r3m_cameras:
            for name, pos in CAMERA_POS.items():
                self.model.cam_pos[self.model.camera(name).id] = pos
        import mujoco

        mujoco.mj_forward(self.model, self.data)  # valid kinematics before the first reset
        self._renderer = (
            make_renderer(self.model, self.render_size, fast_render) if views else None
        )
        self._next_seed = 0
        self.episode_seed: int | None = None
        self._t = 0
        self._make_spec()

    # -- specs ----------------------------------------------------------------------------------
    def _make_spec(self) -> None:
        s = self.image_size
        obs = Composite(
            state=Unbounded(shape=(9,), dtype=torch.float32, device=self.device),
            shape=(),
        )
        spec = Composite(
            observation=obs,
            language_instruction=NonTensor(
                shape=(), example_data=self.task.instruction, device=self.device
            ),
            success=Categorical(2, dtype=torch.bool, shape=(1,), device=self.device),
            shape=(),
        )
        for v in self.views:
            spec[image_key(v, self.views)] = Bounded(
                0, 255, shape=(3, s, s), dtype=torch.uint8, device=self.device
            )
        self.observation_spec = spec
        self.action_spec = Bounded(
            low=-1.0, high=1.0, shape=(9,), dtype=torch.float32, device=self.device
        )
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=self.device)
        self.done_spec = Composite(
            done=Categorical(2, dtype=torch.bool, shape=(1,), device=self.device),
            terminated=Categorical(2, dtype=torch.bool, shape=(1,), device=self.device),
            truncated=Categorical(2, dtype=torch.bool, shape=(1,), device=self.device),
            shape=(),
        )

    # -- helpers --------------------------------------------------------------------------------
    def render_view(self, view: str) -> np.ndarray:
        """Render ``view`` now: uint8 ``[image_size, image_size, 3]`` (centre crop of the render)."""
        if self._renderer is None:
            raise RuntimeError("render_view: this env was built with views=() (no renderer)")
        self._renderer.update_scene(self.data, camera=view)
        img = self._renderer.render()
        o = (self.render_size - self.image_size) // 2
        return img[o : o + self.image_size, o : o + self.image_size]

    def _observe(self, proprio: np.ndarray, success: bool) -> TensorDict:
        out = TensorDict(
            {
                keys.OBS_STATE: torch.as_tensor(proprio[:9], dtype=torch.float32),
                keys.INSTRUCTION: self.task.instruction,
                keys.SUCCESS: torch.tensor([success]),
            },
            batch_size=[],
            device=self.device,
        )
        for v in self.views:
            img = torch.from_numpy(np.ascontiguousarray(self.render_view(v)))
            out[image_key(v, self.views)] = img.permute(2, 0, 1).contiguous()
        return out

    # -- EnvBase --------------------------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        import mujoco

        self.episode_seed = self._next_seed
        self._next_seed += 1
        rng = np.random.default_rng(self.episode_seed)
        seed = int(rng.integers(2**31 - 1))
        # gymnasium-robotics resets qvel to a *reference* of data.qvel (the previous episode's
        # velocities); clearing the whole simulator state first makes every episode depend on its
        # seed only
        mujoco.mj_resetData(self.model, self.data)
        self._gym.reset(seed=seed)
        if self.init_noise > 0:
            self.data.qpos[:7] += rng.normal(0.0, self.init_noise, size=7)
            mujoco.mj_forward(self.model, self.data)
        proprio = self._gym.robot_env._get_obs()  # also refreshes the controller's reference
        self._t = 0
        return self._observe(proprio, False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict.get(keys.ACTION)
        if not isinstance(a, torch.Tensor) or not a.dtype.is_floating_point:
            raise TypeError(f"action: expected a float tensor of shape (9,), got {getattr(a, 'dtype', type(a).__name__)}")
        if tuple(a.shape) != (9,):
            raise ValueError(f"action: expected shape (9,), got {tuple(a.shape)}")
        if not torch.isfinite(a).all():
            raise ValueError(f"action: expected finite values, got {a.tolist()}")
        action = a.detach().cpu().numpy().astype(np.float64)
        obs, reward, terminated, _, info = self._gym.step(action)
        self._t += 1
        success = self.task.element in info["episode_task_completions"]
        truncated = self._t >= self.horizon and not success
        out = self._observe(obs["observation"], success)
        out.set(keys.REWARD, torch.tensor([float(success)], dtype=torch.float32))
        out.set(keys.TERMINATED, torch.tensor([bool(success)]))
        out.set(keys.TRUNCATED, torch.tensor([bool(truncated)]))
        out.set(keys.DONE, torch.tensor([bool(success or truncated)]))
        return out

    def _set_seed(self, seed: int | None) -> None:
        self._next_seed = 0 if seed is None else int(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if getattr(self, "_renderer", None) is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "_gym", None) is not None:
            self._gym.close()
        super().close(raise_if_closed=raise_if_closed)

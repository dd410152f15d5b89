"""Franka Kitchen demonstrations: scripted-expert generation, R3M pickle import, BC datasets.

Every demo is one :class:`~lavaman_rl.data.demos.DemoStore` episode: the TorchRL rollout ``[T]`` of the
expert (the layout of every collector's episodes), with

- ``("observation", "image_<view>")`` uint8 ``[T, 3, 224, 224]`` per camera (``left_cap``, ``right_cap``;
  named by view whatever the env's order of views),
- ``("observation", "state")`` float32 ``[T, 9]`` joint positions, ``"language_instruction"``,
  ``"success"`` (before the action), ``"action"`` float32 ``[T, 9]``,
- ``("next", ...)``: ``"reward"`` float32 ``[T, 1]``, ``"success"`` / ``"done"`` / ``"terminated"`` /
  ``"truncated"`` bool ``[T, 1]`` and the next state; the next images are not stored (step ``t + 1``'s
  root images are step ``t``'s next ones),

and metadata ``{"task", "seed", "instruction", "views", "success", "length", "total_reward", "source"}``.
Stores written before the rollout layout kept ``"reward"`` / ``"success"`` at the root; their readers
(BC data, pairs) read only the root images, state and action, which both layouts share.

R3M's demonstrations (``final_paths_multiview_rb_200/<camera>/<env id>.pickle``, one pickle per camera
and task) are lists of paths, each a dict with ``"observations"`` ``[T, obs_dim]`` (the first 9 entries
are the joint positions, R3M's ``proprio=9``), ``"actions"`` ``[T, 9]``, ``"images"`` uint8
``[T, H, W, 3]`` (rendered at 256 × 256) and ``"rewards"`` ``[T]``. :func:`import_r3m_demos` converts a
local copy into the same store layout (images resized to 256 and centre-cropped to 224, as R3M's
``Resize(256) + CenterCrop(224)``).
"""

from __future__ import annotations

import os
import pickle
from functools import partial
from pathlib import Path

import numpy as np
import torch
from tensordict import NonTensorData, TensorDict

from lavaman_rl import keys
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.images import resize_uint8
from lavaman_rl.envs.kitchen import TASKS, VIEWS, KitchenEnv, image_key

__all__ = [
    "R3M_CAMERAS", "demo_image_key", "record_demo", "generate_kitchen_demos", "task_demos",
    "load_r3m_pickle", "import_r3m_demos",
]

# R3M's relay-kitchen camera names → this project's views
R3M_CAMERAS = {"left_cap2": "left_cap", "right_cap2": "right_cap"}
TASKS_INDEX = {t: i for i, t in enumerate(TASKS)}


def demo_seed(task: str, i: int, seed: int = 0) -> int:
    """Seed of the ``i``-th demo attempt of ``task`` (task blocks of 10,000 seeds, offset by ``seed``)."""
    return seed + 10_000 * TASKS_INDEX[task] + i


def demo_image_key(view: str) -> tuple[str, str]:
    if view not in VIEWS:
        raise ValueError(f"view: expected one of {VIEWS}, got {view!r}")
    return ("observation", f"image_{view}")


def record_demo(task: str, seed: int, views=VIEWS, noise: float = 0.05, env: KitchenEnv | None = None):
    """Runs the scripted expert for one seeded episode → ``(steps TensorDict [T], meta)``."""
    from lavaman_rl.envs.kitchen_expert import KitchenExpert

    own = env is None
    env = KitchenEnv(task, views=tuple(views)) if own else env
    try:
        env.set_seed(int(seed))
        expert = KitchenExpert(env, seed=int(seed), noise=noise)
        td = env.rollout(env.horizon, expert, break_when_any_done=True, auto_reset=True)
    finally:
        if own:
            env.close()
    images = {v: td.get(image_key(v, env.views)) for v in env.views}
    steps = td.exclude(*(image_key(v, env.views) for v in env.views),
                       *(("next", *image_key(v, env.views)) for v in env.views))
    for v, img in images.items():
        steps.set(demo_image_key(v), img)
    ok = bool(steps.get(("next", keys.SUCCESS)).any())
    meta = {
        "task": task, "seed": int(seed), "instruction": env.task.instruction, "views": list(env.views),
        "success": ok, "length": int(td.batch_size[0]),
        "total_reward": float(steps.get(("next", keys.REWARD)).sum()), "source": "scripted_expert",
    }
    return steps, meta


def kitchen_episode(env: KitchenEnv, seed: int, *, task: str, views=VIEWS, noise: float = 0.05):
    """One scripted-expert episode: ``(steps [T], meta, success)`` (the ``store_seeds`` episode form)."""
    steps, meta = record_demo(task, seed, views, noise, env=env)
    return steps, meta, meta["success"]


def kitchen_demo_task(root: str, task: str, views: list[str], noise: float, seeds: list[int]) -> list[dict]:
    """One task of ``generate_kitchen_demos``: the expert demos of ``seeds`` of ``task`` into ``root``."""
    from lavaman_rl.data.seeded_demos import store_seeds

    return store_seeds(root, seeds, partial(KitchenEnv, task, views=tuple(views)),
                       partial(kitchen_episode, task=task, views=tuple(views), noise=float(noise)),
                       match={"task": task})


def generate_kitchen_demos(root: str | os.PathLike, tasks=tuple(TASKS), per_task: int = 25, views=VIEWS,
                           seed: int = 0, noise: float = 0.05, max_attempts: int = 4,
                           strict: bool = True, executor=None, seeds_per_task: int = 5) -> DemoStore:
    """Stores ``per_task`` successful expert demos per task under ``root`` (resumable).

    Task ``k``'s episodes use seeds ``seed + 10_000 k + i``, ``i = 0, 1, ...``; seeds already in the
    store are skipped, failed episodes are not stored, and at most ``max_attempts × per_task`` seeds
    are tried per task (then ``strict`` raises, otherwise the task keeps fewer demos). The seeds run
    in tasks of ``seeds_per_task`` seeds on ``executor`` (a ``lavaman_rl.data.executors.Executor``:
    local processes or Ray; default: this process); the stored demos are the first successful seeds
    of each task whatever runs them."""
    from lavaman_rl.data.executors import Executor, Quota, fill_quotas
    from lavaman_rl.data.seeded_demos import close_cached_env

    for t in tasks:
        if t not in TASKS:
            raise ValueError(f"tasks: expected names from {sorted(TASKS)}, got {t!r}")
    store = DemoStore(root)
    metas = store.metas()
    have = {t: sum(1 for m in metas if m.get("task") == t and m.get("success")) for t in tasks}
    tried = {(m.get("task"), m.get("seed")) for m in metas}
    quotas = {}
    for task in tasks:
        seeds = [demo_seed(task, i, seed) for i in range(max_attempts * per_task)]
        quotas[task] = Quota((str(Path(root).absolute()), task, list(views), float(noise)),
                             [s for s in seeds if (task, s) not in tried], per_task - have[task])
    fill_quotas(kitchen_demo_task, quotas, executor or Executor(), seeds_per_task, desc="kitchen demos")
    close_cached_env()  # the environment of tasks run in this process
    metas = store.metas()
    for task in tasks:
        have[task] = sum(1 for m in metas if m.get("task") == task and m.get("success"))
        if have[task] < per_task and strict:
            raise RuntimeError(f"task {task}: only {have[task]} of {per_task} expert demos succeeded "
                               f"in {max_attempts * per_task} seeds")
    return store



def task_demos(store: DemoStore, task: str, n: int | None = None) -> list[tuple[TensorDict, dict]]:
    """The first ``n`` successful demos of ``task`` in ``store`` (all when ``n`` is None)."""
    out = []
    dirs = store.metas()
    for i, m in enumerate(dirs):
        if m.get("task") == task and m.get("success", True):
            out.append(store[i])
            if n is not None and len(out) >= n:
                break
    return out


# -- R3M pickles ------------------------------------------------------------------------------------
def _resize_crop(images: np.ndarray, size: int = 224, resize: int = 256) -> torch.Tensor:
    """uint8 ``[T, H, W, 3]`` → uint8 ``[T, 3, size, size]``: shorter side to ``resize``, centre crop."""
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != np.uint8:
        raise ValueError(f"images: expected uint8 [T, H, W, 3], got {images.dtype} {list(images.shape)}")
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2)
    h, w = x.shape[-2:]
    s = resize / min(h, w)
    x = resize_uint8(x, (round(h * s), round(w * s)))
    h, w = x.shape[-2:]
    top, left = (h - size) // 2, (w - size) // 2
    return x[..., top : top + size, left : left + size].contiguous()


def load_r3m_pickle(path: str | os.PathLike, view: str = "left_cap") -> list[TensorDict]:
    """One R3M demo pickle (a list of path dicts) → list of steps TensorDicts ``[T]`` in the store layout
    (``("observation", "image_<view>")``, ``("observation", "state")``, ``"action"``, ``("next", "reward")``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"R3M demo pickle not found: {str(path)!r}")
    with open(path, "rb") as f:
        paths = pickle.load(f)
    if not isinstance(paths, (list, tuple)):
        raise ValueError(f"{path}: expected a list of path dicts, got {type(paths).__name__}")
    out = []
    for i, p in enumerate(paths):
        miss = [k for k in ("observations", "actions", "images") if k not in p]
        if miss:
            raise KeyError(f"{path}: path {i} lacks {miss} (has {sorted(p)})")
        obs, act = np.asarray(p["observations"]), np.asarray(p["actions"])
        T = act.shape[0]
        if obs.shape[0] != T or len(p["images"]) != T or obs.shape[-1] < 9 or act.shape[-1] != 9:
            raise ValueError(f"{path}: path {i} has observations {obs.shape}, actions {act.shape}, "
                             f"{len(p['images'])} images; expected T rows each, >= 9 observation dims, 9 actions")
        rew = np.asarray(p.get("rewards", np.zeros(T)), dtype=np.float32).reshape(T, 1)
        out.append(TensorDict({
            demo_image_key(view): _resize_crop(np.asarray(p["images"], dtype=np.uint8)),
            keys.OBS_STATE: torch.as_tensor(obs[:, :9], dtype=torch.float32),
            keys.ACTION: torch.as_tensor(act, dtype=torch.float32),
            ("next", keys.REWARD): torch.as_tensor(rew),
        }, batch_size=[T]))
    return out


def import_r3m_demos(r3m_root: str | os.PathLike, store_root: str | os.PathLike, tasks=tuple(TASKS),
                     cameras=tuple(R3M_CAMERAS), num_demos: int = 25) -> DemoStore:
    """Imports R3M's kitchen pickles from ``r3m_root`` (the directory holding ``<camera>/<env id>.pickle``,
    e.g. ``.../final_paths_multiview_rb_200``) into a :class:`DemoStore`: demo ``i`` of a task joins
    path ``i`` of every camera's pickle (R3M renders the same trajectories per camera)."""
    root = Path(r3m_root)
    store = DemoStore(store_root)
    done = {(m.get("task"), m.get("seed")) for m in store.metas() if m.get("source") == "r3m"}
    for task in tasks:
        spec = TASKS[task]
        per_cam = {c: load_r3m_pickle(root / c / f"{spec.r3m_name}.pickle", R3M_CAMERAS[c]) for c in cameras}
        n = min(num_demos, *(len(v) for v in per_cam.values()))
        for i in range(n):
            if (task, i) in done:
                continue
            steps = per_cam[cameras[0]][i]
            for c in cameras[1:]:
                other = per_cam[c][i]
                if other.batch_size != steps.batch_size:
                    raise ValueError(f"{task}: path {i} has {steps.batch_size[0]} steps in {cameras[0]} "
                                     f"but {other.batch_size[0]} in {c}")
                steps.set(demo_image_key(R3M_CAMERAS[c]), other.get(demo_image_key(R3M_CAMERAS[c])))
            T = steps.batch_size[0]
            # R3M's paths carry no success signal; the demos are successful by construction
            steps.set(("next", keys.SUCCESS), torch.zeros(T, 1, dtype=torch.bool))
            steps.set(keys.INSTRUCTION, NonTensorData(spec.instruction, batch_size=[T]))
            store.append(steps, {"task": task, "seed": i, "instruction": spec.instruction,
                                 "views": [R3M_CAMERAS[c] for c in cameras], "success": True, "length": T,
                                 "total_reward": float(steps.get(("next", keys.REWARD)).sum()), "source": "r3m"})
    return store

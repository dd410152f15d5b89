"""One task of a seeded demonstration run: the episodes of a list of seeds, into one ``DemoStore``.

``store_seeds(root, seeds, make_env, episode)`` is what every generator's task runs (locally or as a
Ray task, see ``lavaman_rl.data.executors``): seeds already in the store are not rolled out again
but reported as saved, so a task that is retried after its process died adds nothing twice. Each
seed gives one record ``{"seed", "saved", "total_reward", ...}``.

The episode functions (``episode(env, seed) -> (steps [T] | None, meta, saved)``) of the simulators:

- ``tabletop_episode``: a CLIPort-style oracle rollout of a ``TabletopEnv`` in the layout of
  ``recipes/generate_demos.py`` (root and ``"next"`` colour images, actions, ``"reward"`` ``[T, 1]``,
  ``"seed"`` ``[T]``), kept when the total reward exceeds 0.99;
- ``oopp_episode``: the same rollout in the layout of ``recipes/generate_oopp.py`` (the full rollout
  and its sub-goals ``[(t_start, t_end, instruction)]`` in the metadata);
- ``maniskill_episode``: ManiSkill's motion-planning solution (``ManiSkillEnv.plan_demo``).

The environment is built once per process (``cached_env``) and reused by the next task with the
same factory, as one worker reuses one environment over many seeds.
"""

from __future__ import annotations

import os
from functools import partial
from typing import Callable, Sequence

import torch

from lavaman_rl import keys
from lavaman_rl.data.seeds import SUCCESS_THRESHOLD
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.instructions import instructions_of

__all__ = ["store_seeds", "cached_env", "close_cached_env", "tabletop_env", "oracle_rollout", "tabletop_episode", "oopp_episode",
           "subgoal_pairs", "maniskill_env", "maniskill_episode", "tabletop_demo_task", "oopp_demo_task",
           "maniskill_demo_task"]

_CACHE: dict = {"key": None, "env": None}


def cached_env(make_env: Callable[[], object]):
    """``make_env()``, built once per process while the same factory (by ``repr``) is asked for."""
    key = repr(make_env)
    if _CACHE["key"] != key:
        close_cached_env()
        _CACHE["env"], _CACHE["key"] = make_env(), key
    return _CACHE["env"]


def close_cached_env() -> None:
    env = _CACHE["env"]
    _CACHE["key"] = _CACHE["env"] = None
    if env is not None:
        env.close()


def store_seeds(root: str | os.PathLike, seeds: Sequence[int], make_env: Callable[[], object],
                episode: Callable, match: dict | None = None) -> list[dict]:
    """Roll out ``episode(env, seed)`` for every seed of ``seeds`` not yet stored under ``root``
    (stored = an episode whose metadata has that ``"seed"`` and agrees with ``match``), store the
    saved ones; returns one record per seed, in order."""
    store = DemoStore(root)
    match = match or {}
    stored = {m["seed"]: m for m in store.metas() if "seed" in m and all(m.get(k) == v for k, v in match.items())}
    records = []
    env = None
    for seed in seeds:
        seed = int(seed)
        if seed in stored:
            records.append({"seed": seed, "saved": True, "total_reward": stored[seed].get("total_reward"),
                            "stored_before": True})
            continue
        env = env or cached_env(make_env)
        td, meta, saved = episode(env, seed)
        if saved:
            store.append(td, meta)
        records.append({"seed": seed, "saved": bool(saved), "total_reward": meta.get("total_reward"),
                        **({"unbuildable": True} if meta.get("unbuildable") else {}),
                        **({"status": meta["status"]} if "status" in meta else {})})
    return records


# ------------------------------------------------------------------------------------- tabletop
def tabletop_env(task: str, split: str, mode: str = "seen", library: str | None = None):
    """A ``TabletopEnv``; ``library``: the OOPP object library manifest (None: the embedded one)."""
    from lavaman_rl.envs.tabletop import TabletopEnv

    return TabletopEnv(task=task, split=split, mode=mode, library=library or None)


def oracle_rollout(env, seed: int):
    """The one oracle loop of the tabletop collectors: ``env.rollout`` of ``OraclePolicy`` on scene
    ``seed`` until the episode ends (solved, or the step limit of that scene's task, ``env.max_steps``
    read after the reset: it depends on the scene, e.g. one step per block).
    ``(td [T], total reward)``, or ``(None, 0.0)`` when the scene cannot be built."""
    from lavaman_rl.envs.tabletop import OraclePolicy, SceneBuildError

    env.set_seed(int(seed))
    try:
        first = env.reset()
        td = env.rollout(max_steps=env.max_steps, policy=OraclePolicy(env), break_when_any_done=True,
                         auto_reset=False, tensordict=first)
    except SceneBuildError:
        return None, 0.0
    return td, float(env.total_reward)


def tabletop_episode(env, seed: int):
    """Oracle episode of scene ``seed`` in the ``generate_demos`` layout: ``(td [T], meta, saved)``."""
    td, total = oracle_rollout(env, seed)
    meta = {"seed": int(seed), "task": env.task_name, "split": env.split, "mode": env.mode, "total_reward": total}
    if td is None:
        return None, {**meta, "unbuildable": True}, False
    td = td.exclude(("next", keys.OBS_HEIGHT[0], keys.OBS_HEIGHT[1]))
    t = td.batch_size[0]
    td.set(keys.REWARD, td.get(("next", keys.REWARD)).clone())
    td.set("seed", torch.full((t,), int(seed), dtype=torch.int64))
    meta.update(instructions=instructions_of(td), steps=int(t))
    return td, meta, total > SUCCESS_THRESHOLD


def subgoal_pairs(td, instr: list[str]) -> list[tuple[int, int, str]]:
    """``[(t_start, t_end, instruction)]``: sub-goals of an episode with step instructions ``instr``,
    split where the instruction changes; the last one ends at the final step (successful episodes only)."""
    nxt = td.get(("next", keys.INSTRUCTION))
    nxt = list(nxt.tolist()) if td.batch_size[0] > 1 else [nxt]
    out, start = [], 0
    for t in range(td.batch_size[0]):
        if t == td.batch_size[0] - 1 or nxt[t] != instr[t]:
            out.append((start, t, instr[t]))
            start = t + 1
    return out


def oopp_episode(env, seed: int):
    """Oracle episode in the ``generate_oopp`` layout (the rollout as is; sub-goals in the metadata)."""
    td, total = oracle_rollout(env, seed)
    meta = {"seed": int(seed), "task": env.task_name, "split": env.split, "total_reward": total}
    if td is None:
        return None, {**meta, "unbuildable": True}, False
    if total <= SUCCESS_THRESHOLD:
        return None, meta, False
    instr = instructions_of(td)
    meta.update(instructions=instr, subgoals=subgoal_pairs(td, instr))
    return td, meta, True


def tabletop_demo_task(root: str, task: str, split: str, mode: str, seeds: list[int]) -> list[dict]:
    """One task of ``recipes/generate_demos.py``: the oracle demos of ``seeds`` into ``root``."""
    return store_seeds(root, seeds, partial(tabletop_env, task, split, mode), tabletop_episode)


def oopp_demo_task(root: str, task: str, split: str, library: str | None, seeds: list[int]) -> list[dict]:
    """One task of ``recipes/generate_oopp.py``: the oracle demos of ``seeds`` into ``root``."""
    return store_seeds(root, seeds, partial(tabletop_env, task, split, "seen", library), oopp_episode)


# ------------------------------------------------------------------------------------ ManiSkill
def maniskill_env(task: str, image_size: tuple[int, int], control_mode: str = "pd_joint_pos"):
    from lavaman_rl.envs.maniskill import ManiSkillEnv

    return ManiSkillEnv(task, pixels=True, image_size=tuple(image_size), control_mode=control_mode)


def maniskill_episode(env, seed: int):
    """Motion-planned demo of scene ``seed`` in the env's controller (``env.demo``): ``(steps [T] | None,
    meta, saved)``; an unsolved scene's meta (never stored) carries the planner's ``status``."""
    steps = env.demo(int(seed))
    meta = {"seed": int(seed), "task": env.task, "instruction": env.instruction, "control_mode": env.control_mode}
    if steps is None:
        return None, {**meta, "status": env.last_plan_status}, False
    meta["steps"] = int(steps.shape[0])
    return steps, meta, True


def maniskill_demo_task(root: str, task: str, image_size: list[int], control_mode: str, seeds: list[int]) -> list[dict]:
    """One task of :func:`lavaman_rl.data.collect.collect_maniskill_demos`: the planned demos of ``seeds``
    under ``control_mode`` into ``root``."""
    return store_seeds(root, seeds, partial(maniskill_env, task, tuple(int(v) for v in image_size), control_mode),
                       maniskill_episode)

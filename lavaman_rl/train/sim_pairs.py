"""Pretraining pairs from the tabletop / OOPP simulator: oracle demonstrations → ``DemoStore`` →
one (before, after, instruction) pair per completed sub-goal (``pairs_from_demos``).

``generate_sim_pairs(pairs_root, demo_root, {task: episodes}, workers=N)`` is resumable: episodes
whose seed is already in a task's ``DemoStore`` are not rolled out again, and pairs are written only
for episodes not converted before (tracked per task in ``pairs_root/sim_episodes/<task>.json``).
With ``workers > 1`` the tasks run in that many processes, all writing shards into the same root
(``PairWriter`` shards are written atomically, and each task owns its own progress file).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
from pathlib import Path

from tqdm import tqdm

from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.importers import pairs_from_demos
from lavaman_rl.data.pairs import PairWriter, instructions_of


def source_name(task: str) -> str:
    """Pair source of a simulator task: OOPP packing tasks are ``oopp``, the others ``tabletop``."""
    return "oopp" if task.startswith("packing-") else "tabletop"


def rollout_demos(task: str, store: DemoStore, seeds: list[int], split: str = "train", mode: str = "seen",
                  desc: str | None = None) -> tuple[int, list[int]]:
    """Oracle episodes for ``seeds`` not yet in ``store``; returns (how many were added, the seeds
    whose scene cannot be built and so have no episode)."""
    from lavaman_rl.envs.tabletop import OraclePolicy, SceneBuildError, TabletopEnv

    have = store.seeds()
    todo = [s for s in seeds if s not in have]
    if not todo:
        return 0, []
    env = TabletopEnv(task, split=split, mode=mode)
    unbuildable = []
    try:
        for s in tqdm(todo, desc=desc or f"demos {task}", leave=False):
            env.set_seed(s)
            try:
                td = env.rollout(env.max_steps, OraclePolicy(env), break_when_any_done=True)
            except SceneBuildError:
                unbuildable.append(s)
                continue
            td = td.exclude(keys.OBS_HEIGHT, ("next", *keys.OBS_HEIGHT))
            store.append(td, {"seed": s, "task": task, "split": split, "mode": mode, "instructions": instructions_of(td),
                              "total_reward": float(env.total_reward)})
    finally:
        env.close()
    return len(todo) - len(unbuildable), unbuildable


def _task_pairs(pairs_root: Path, demo_root: Path, task: str, n: int, seed: int, split: str, mode: str) -> dict:
    """Roll out and convert one task's episodes (one process); returns its report."""
    done_file = pairs_root / "sim_episodes" / f"{task}.json"
    store = DemoStore(demo_root / task)
    _, unbuildable = rollout_demos(task, store, list(range(seed, seed + int(n))), split, mode)
    seen = set(json.loads(done_file.read_text())) if done_file.is_file() else set()
    metas = store.metas()
    new = [i for i, m in enumerate(metas) if m["seed"] not in seen]
    with PairWriter(pairs_root) as w:
        rep = pairs_from_demos((store[i] for i in new), w, source=source_name(task), on_error="skip")
    atomic_write_text(done_file, json.dumps(sorted(seen | {m["seed"] for m in metas})))
    return {"episodes": len(metas), "new_pairs": rep.imported, "skipped_steps": rep.skipped,
            "unbuildable_seeds": unbuildable}


def _task_pairs_star(args) -> tuple[str, dict]:
    return args[2], _task_pairs(*args)


def generate_sim_pairs(pairs_root: str | os.PathLike, demo_root: str | os.PathLike, episodes: dict[str, int],
                       seed: int = 0, split: str = "train", mode: str = "seen", workers: int = 1) -> dict:
    """Roll out ``episodes[task]`` oracle demos per task (seeds ``seed, seed+1, ...``) and write
    their sub-goal pairs to ``pairs_root``; returns ``{task: {"episodes", "new_pairs", ...}}``.
    ``workers > 1`` runs the tasks in that many processes (the output does not depend on it)."""
    pairs_root, demo_root = Path(pairs_root), Path(demo_root)
    (pairs_root / "sim_episodes").mkdir(parents=True, exist_ok=True)
    jobs = [(pairs_root, demo_root, task, int(n), seed, split, mode) for task, n in episodes.items()]
    if workers <= 1 or len(jobs) <= 1:
        return dict(_task_pairs_star(j) for j in jobs)
    jobs.sort(key=lambda j: -j[3])  # longest first
    with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
        done = dict(pool.imap_unordered(_task_pairs_star, jobs))
    return {task: done[task] for task in episodes}

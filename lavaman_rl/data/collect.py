"""Oracle demonstrations from ``TabletopEnv`` into a ``DemoStore``, in this process (library form of
``recipes/generate_demos.py``, through the same collector: ``fill_quotas`` of
:func:`~lavaman_rl.data.seeded_demos.tabletop_demo_task`).

Seeds follow CLIPort (:mod:`lavaman_rl.data.seeds`); only episodes whose total reward exceeds 0.99 are
kept; stored seeds are skipped, so an interrupted collection resumes. Episodes are stored in the
TorchRL rollout layout of :func:`~lavaman_rl.data.seeded_demos.tabletop_episode`.
"""

from __future__ import annotations

import os

from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.executors import Executor, Quota, fill_quotas
from lavaman_rl.data.seeded_demos import close_cached_env, tabletop_demo_task
from lavaman_rl.data.seeds import split_seeds

__all__ = ["collect_oracle_demos"]

def collect_oracle_demos(task: str, split: str, n: int, root: str | os.PathLike, mode: str = "seen",
                         max_tries: int | None = None, progress: bool = True) -> DemoStore:
    """Fill ``root`` with ``n`` successful oracle episodes of ``task`` (tries at most ``max_tries`` seeds,
    default ``3 n``); returns the store."""
    store = DemoStore(root)
    if len(store) >= n:
        return store
    have = store.seeds()
    seeds = [s for s in split_seeds(split, max_tries or 3 * n) if s not in have]
    quota = {task: Quota((str(store.root), task, split, mode), seeds, n - len(store))}
    try:
        fill_quotas(tabletop_demo_task, quota, Executor(workers=1, progress=progress), seeds_per_task=n,
                    desc=f"demos {task} [{split}]")
    finally:
        close_cached_env()
    return store

"""Oracle demonstrations from ``TabletopEnv`` into a ``DemoStore`` (library form of demo generation).

Seeds follow CLIPort (train 0, 2, 4, …; val 1, 3, …; test 10001, 10003, …); only episodes whose total
reward exceeds 0.99 are kept; stored seeds are skipped, so an interrupted collection resumes. Episodes
are stored in TorchRL rollout layout (root observation + action, ``"next"`` observation + reward).
"""

from __future__ import annotations

import os

from tqdm import tqdm

from lavaman_rl.data.demos import DemoStore

__all__ = ["collect_oracle_demos", "SUCCESS_THRESHOLD", "FIRST_SEED", "first_seed", "split_seeds"]

SUCCESS_THRESHOLD = 0.99
FIRST_SEED = {"train": 0, "val": 1, "test": 10001}


def first_seed(split: str) -> int:
    """The first CLIPort seed of ``split``; its seeds then step by 2."""
    if split not in FIRST_SEED:
        raise ValueError(f"split: expected one of {sorted(FIRST_SEED)}, got {split!r}")
    return FIRST_SEED[split]


def split_seeds(split: str, n: int) -> list[int]:
    """CLIPort's first ``n`` seeds of ``split``: train 0, 2, 4, …; val 1, 3, 5, …; test 10001, 10003, …"""
    start = first_seed(split)
    return [start + 2 * i for i in range(n)]


def collect_oracle_demos(task: str, split: str, n: int, root: str | os.PathLike, mode: str = "seen",
                         max_tries: int | None = None, progress: bool = True) -> DemoStore:
    """Fill ``root`` with ``n`` successful oracle episodes of ``task`` (tries at most ``max_tries`` seeds,
    default ``3 n``); returns the store."""
    from lavaman_rl.envs.tabletop import OraclePolicy, TabletopEnv

    seeds = split_seeds(split, max_tries or 3 * n)
    store = DemoStore(root)
    have = store.seeds()
    if len(store) >= n:
        return store
    env = TabletopEnv(task=task, split=split, mode=mode)
    bar = tqdm(total=n, initial=len(store), desc=f"demos {task} [{split}]", disable=not progress, dynamic_ncols=True)
    try:
        for seed in seeds:
            if len(store) >= n:
                break
            if seed in have:
                continue
            env.set_seed(seed)
            td = env.rollout(max_steps=env.max_steps, policy=OraclePolicy(env), break_when_any_done=True)
            total = float(env.total_reward)
            if total > SUCCESS_THRESHOLD:
                store.append(td, {"seed": seed, "task": task, "split": split, "mode": mode, "total_reward": total})
                bar.update(1)
    finally:
        env.close()
        bar.close()
    return store

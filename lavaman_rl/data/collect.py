"""Demonstrations into a ``DemoStore`` through the one collector (``fill_quotas`` of a
:mod:`~lavaman_rl.data.seeded_demos` task): the library form of the generator recipes.

- :func:`collect_oracle_demos`: oracle episodes of a ``TabletopEnv`` task, in this process
  (``recipes/generate_demos.py``). Seeds follow CLIPort (:mod:`lavaman_rl.data.seeds`); only episodes
  whose total reward exceeds 0.99 are kept; stored seeds are skipped, so an interrupted collection
  resumes. Episodes are stored in the TorchRL rollout layout of
  :func:`~lavaman_rl.data.seeded_demos.tabletop_episode`.
- :func:`collect_maniskill_demos`: motion-planned ManiSkill episodes (``recipes/generate_maniskill_demos.py``,
  ``recipes/bc_maniskill.py``) on scenes ``seed0, seed0 + 1, ...``, every scene tried logged in
  ``attempts.jsonl`` so that a rerun plans no scene twice.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.executors import Executor, Quota, fill_quotas
from lavaman_rl.data.seeded_demos import close_cached_env, maniskill_demo_task, tabletop_demo_task
from lavaman_rl.data.seeds import split_seeds

__all__ = ["collect_oracle_demos", "collect_maniskill_demos"]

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


def collect_maniskill_demos(task: str, root: str | os.PathLike, n: int, image_size=(128, 128), seed0: int = 0,
                            max_tries: int | None = None, executor: Executor | None = None,
                            seeds_per_task: int = 4, control_mode: str = "pd_joint_pos") -> dict:
    """Motion-planned demos of ManiSkill ``task`` into ``root/episodes`` until ``n`` are stored (scenes
    ``seed0 ...``, at most ``max_tries``, default ``3 n``; the first ``n`` solved scenes whatever runs the
    tasks). Every scene tried is appended to ``root/attempts.jsonl`` (``{"seed", "saved"}``, plus the
    planner's ``"status"`` when unsolved) and never planned again. ``control_mode``: the controller the
    demos are stored in (``ManiSkillEnv.demo``: planned under ``pd_joint_pos``, replayed into another one);
    a store holds one controller's demos (an episode recorded under another is an error). Returns ``{"saved", "tried",
    "failures": {status: count}, "seconds"}`` over every scene the log lists."""
    root = Path(root).absolute()  # tasks may run in other processes and on other nodes
    root.mkdir(parents=True, exist_ok=True)
    store = DemoStore(root / "episodes")
    other = sorted({m.get("control_mode", "pd_joint_pos") for m in store.metas()} - {control_mode})
    if other:
        raise ValueError(f"{store.root}: holds demos recorded under {other}, asked for {control_mode!r}; "
                         f"give each controller its own root")
    log = root / "attempts.jsonl"
    tried = {r["seed"]: r for r in (json.loads(x) for x in (log.read_text().splitlines() if log.exists() else [])
                                    if x.strip())}
    done = set(tried) | store.seeds()
    untried = [s for s in range(seed0, seed0 + (max_tries or 3 * n)) if s not in done]
    t0 = time.time()

    def record(_key, records):
        with open(log, "a") as f:
            for r in records:
                if r["seed"] not in tried:
                    tried[r["seed"]] = {"seed": r["seed"], "saved": r["saved"],
                                        **({"status": r["status"]} if "status" in r else {})}
                    f.write(json.dumps(tried[r["seed"]]) + "\n")

    if len(store) < n:
        quota = Quota((str(root / "episodes"), task, [int(v) for v in image_size], str(control_mode)), untried,
                      n - len(store))
        ex = executor or Executor(workers=1)
        try:
            fill_quotas(maniskill_demo_task, {task: quota}, ex, seeds_per_task, desc=f"{task} demos", on_records=record)
        finally:
            if ex.backend == "local" and ex.workers == 1:
                close_cached_env()
    failures: dict[str, int] = {}
    for r in tried.values():
        if not r["saved"]:
            failures[r.get("status", "failed")] = failures.get(r.get("status", "failed"), 0) + 1
    return {"saved": len(store), "tried": len(tried), "failures": failures, "seconds": round(time.time() - t0, 1)}

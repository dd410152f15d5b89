"""Pretraining pairs from the tabletop / OOPP simulator: oracle demonstrations → ``DemoStore`` →
one (before, after, instruction) pair per completed sub-goal (``pairs_from_demos``).

``generate_sim_pairs(pairs_root, demo_root, {task: episodes})`` is resumable: episodes whose seed is
already in a task's ``DemoStore`` are not rolled out again, and pairs are written only for
episodes not converted before (tracked in ``pairs_root/sim_episodes.json``).
"""

from __future__ import annotations

import json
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
                  desc: str | None = None) -> int:
    """Oracle episodes for ``seeds`` not yet in ``store``; returns how many were added."""
    from lavaman_rl.envs.tabletop import OraclePolicy, TabletopEnv

    have = store.seeds()
    todo = [s for s in seeds if s not in have]
    if not todo:
        return 0
    env = TabletopEnv(task, split=split, mode=mode)
    try:
        for s in tqdm(todo, desc=desc or f"demos {task}", leave=False):
            env.set_seed(s)
            td = env.rollout(env.max_steps, OraclePolicy(env), break_when_any_done=True)
            td = td.exclude(keys.OBS_HEIGHT, ("next", *keys.OBS_HEIGHT))
            store.append(td, {"seed": s, "task": task, "split": split, "mode": mode, "instructions": instructions_of(td),
                              "total_reward": float(env.total_reward)})
    finally:
        env.close()
    return len(todo)


def generate_sim_pairs(pairs_root: str | os.PathLike, demo_root: str | os.PathLike, episodes: dict[str, int],
                       seed: int = 0, split: str = "train", mode: str = "seen") -> dict:
    """Roll out ``episodes[task]`` oracle demos per task (seeds ``seed, seed+1, ...``) and write
    their sub-goal pairs to ``pairs_root``; returns ``{task: {"episodes", "new_pairs", ...}}``."""
    pairs_root, demo_root = Path(pairs_root), Path(demo_root)
    done_file = pairs_root / "sim_episodes.json"
    done = json.loads(done_file.read_text()) if done_file.is_file() else {}
    out = {}
    for task, n in episodes.items():
        store = DemoStore(demo_root / task)
        rollout_demos(task, store, list(range(seed, seed + int(n))), split, mode)
        seen = set(done.get(task, []))
        metas = store.metas()
        new = [i for i, m in enumerate(metas) if m["seed"] not in seen]
        with PairWriter(pairs_root) as w:
            rep = pairs_from_demos((store[i] for i in new), w, source=source_name(task), on_error="skip")
        done[task] = sorted(seen | {m["seed"] for m in metas})
        atomic_write_text(done_file, json.dumps(done))
        out[task] = {"episodes": len(metas), "new_pairs": rep.imported, "skipped_steps": rep.skipped}
    return out


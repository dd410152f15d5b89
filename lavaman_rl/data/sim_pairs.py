"""Pretraining pairs from the tabletop / OOPP simulator: oracle demonstrations → ``DemoStore`` →
one (before, after, instruction) pair per completed sub-goal (``pairs_from_demos``).

``generate_sim_pairs(pairs_root, demo_root, {task: episodes}, executor=...)`` splits every task's
seeds into tasks of ``seeds_per_task`` seeds (each checked against the seed range of the set's ``purpose``,
``lavaman_rl.data.seeds``: pretraining pairs never come from a fine-tuning train, val or test scene),
run in local processes or on a Ray cluster
(``lavaman_rl.data.executors``); every task rolls out its seeds not yet in the task's ``DemoStore``
and writes the pairs of its episodes not converted before as one shard into the shared
``pairs_root``. The shard records which episodes it holds (``origin`` = {"task", "seeds"}), so the
shards alone tell what is converted: a task retried after its process died, or a rerun, adds no
episode and no pair twice, and the output does not depend on the executor (pairs roots written by
earlier versions kept that list in ``pairs_root/sim_episodes/<task>.json``, which is still read).
``pairs_root/seeds.json`` records, per task, the purpose, split, mode and the seed spans converted.
"""

from __future__ import annotations

import json
import os
from functools import partial
from pathlib import Path

from lavaman_rl import keys
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.executors import Executor, run_tasks, seed_chunks
from lavaman_rl.data.importers import pairs_from_demos
from lavaman_rl.data.pairs import PairWriter, shard_origins
from lavaman_rl.data.seeds import check_seeds, seed_spans
from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.instructions import instructions_of
from lavaman_rl.data.seeded_demos import close_cached_env, oracle_rollout, store_seeds, tabletop_env


def source_name(task: str) -> str:
    """Pair source of a simulator task: OOPP packing tasks are ``oopp``, the others ``tabletop``."""
    return "oopp" if task.startswith("packing-") else "tabletop"


def sim_episode(env, seed: int):
    """Oracle episode of scene ``seed``, kept whatever its reward (its rewarded steps become pairs):
    ``(td [T] | None, meta, saved)``; not saved only when the scene cannot be built."""
    meta = {"seed": int(seed), "task": env.task_name, "split": env.split, "mode": env.mode}
    td, total = oracle_rollout(env, seed)
    if td is None:
        return None, {**meta, "unbuildable": True}, False
    td = td.exclude(keys.OBS_HEIGHT, ("next", *keys.OBS_HEIGHT))
    meta.update(instructions=instructions_of(td), total_reward=total)
    return td, meta, True


def rollout_demos(task: str, store: DemoStore, seeds: list[int], split: str = "train",
                  mode: str = "seen") -> tuple[int, list[int]]:
    """Oracle episodes for ``seeds`` not yet in ``store``; returns (how many were added, the seeds
    whose scene cannot be built and so have no episode)."""
    recs = store_seeds(store.root, seeds, partial(tabletop_env, task, split, mode), sim_episode)
    added = sum(1 for r in recs if r["saved"] and not r.get("stored_before"))
    return added, [r["seed"] for r in recs if r.get("unbuildable")]


def converted_by_task(pairs_root: str | os.PathLike) -> dict[str, set[int]]:
    """``{task: seeds whose episodes already have their pairs in pairs_root}`` (one pass over the shards)."""
    seen: dict[str, set[int]] = {}
    legacy = Path(pairs_root) / "sim_episodes"
    if legacy.is_dir():
        for f in legacy.glob("*.json"):
            seen.setdefault(f.stem, set()).update(json.loads(f.read_text()))
    for origin in shard_origins(pairs_root):
        if "task" in origin:
            seen.setdefault(origin["task"], set()).update(origin.get("seeds", []))
    return seen


def converted_seeds(pairs_root: str | os.PathLike, task: str) -> set[int]:
    """Seeds of ``task`` whose episodes already have their pairs in ``pairs_root``."""
    return converted_by_task(pairs_root).get(task, set())


def sim_pairs_task(pairs_root: str, demo_root: str, task: str, split: str, mode: str, seeds: list[int]) -> dict:
    """One task: roll out ``seeds`` of ``task`` and write the pairs of its unconverted episodes as
    one shard (the shard is the unit that is on disk or not). Returns its report."""
    store = DemoStore(Path(demo_root) / task)
    added, unbuildable = rollout_demos(task, store, seeds, split, mode)
    done = converted_seeds(pairs_root, task)
    new_seeds = sorted(s for s in store.seeds() & {int(s) for s in seeds} if s not in done)
    with PairWriter(pairs_root, shard_size=1 << 30, origin={"task": task, "seeds": new_seeds}) as w:
        rep = pairs_from_demos(store.by_seed(new_seeds), w, source=source_name(task), on_error="skip")
    return {"task": task, "rolled_out": added, "new_pairs": rep.imported, "skipped_steps": rep.skipped,
            "unbuildable_seeds": unbuildable}


def write_seed_record(pairs_root: str | os.PathLike, purpose: str, split: str, mode: str) -> dict:
    """``pairs_root/seeds.json``: per task, the seeds whose pairs the root holds (``[[first, last], ...]``),
    with the purpose, split and mode they were generated for. Rebuilt from the shards' origins."""
    tasks = sorted({o["task"] for o in shard_origins(pairs_root) if "task" in o})
    done = converted_by_task(pairs_root)
    rec = {"purpose": purpose, "split": split, "mode": mode,
           "tasks": {t: {"n_seeds": len(done[t]), "spans": seed_spans(done[t])} for t in tasks}}
    atomic_write_text(Path(pairs_root) / "seeds.json", json.dumps(rec, indent=1))
    return rec


def generate_sim_pairs(pairs_root: str | os.PathLike, demo_root: str | os.PathLike, episodes: dict[str, int],
                       seed: int = 1_000_000, split: str = "train", mode: str = "seen", workers: int = 1,
                       executor: Executor | None = None, seeds_per_task: int = 25,
                       purpose: str = "pretrain") -> dict:
    """Roll out ``episodes[task]`` oracle demos per task (seeds ``seed, seed+1, ...``) and write
    their sub-goal pairs to ``pairs_root``; returns ``{task: {"episodes", "new_pairs", ...}}``.
    Every seed must lie in ``purpose``'s range (``pretrain`` or ``pretext_heldout``; ``check_seeds``
    raises naming the first seed of another split). ``executor`` (default: ``workers`` local
    processes) runs tasks of ``seeds_per_task`` seeds; the output does not depend on it."""
    for task, n in episodes.items():
        check_seeds(range(seed, seed + int(n)), purpose, task)
    pairs_root, demo_root = Path(pairs_root).absolute(), Path(demo_root).absolute()
    pairs_root.mkdir(parents=True, exist_ok=True)
    ex = executor or Executor(workers=workers, progress=True)
    done = converted_by_task(pairs_root)  # chunks whose every seed is converted need no process
    tasks = [(str(pairs_root), str(demo_root), task, split, mode, chunk)
             for task, n in episodes.items() for chunk in seed_chunks(range(seed, seed + int(n)), seeds_per_task)
             if not {int(x) for x in chunk} <= done.get(task, set())]
    reports = run_tasks(sim_pairs_task, tasks, ex, desc="simulator pairs")
    close_cached_env()  # the environment of tasks run in this process
    write_seed_record(pairs_root, purpose, split, mode)
    out = {}
    for task in episodes:
        mine = [r for r in reports if r["task"] == task]
        out[task] = {"episodes": len(DemoStore(demo_root / task)), "new_pairs": sum(r["new_pairs"] for r in mine),
                     "skipped_steps": sum(r["skipped_steps"] for r in mine),
                     "unbuildable_seeds": sorted(s for r in mine for s in r["unbuildable_seeds"])}
    return out


def generate_pair_sets(generate, data_dir: str | os.PathLike) -> dict[str, Path]:
    """The pretraining recipe's pair sets under ``data_dir`` (generated, or resumed): ``pairs_train``
    (episodes ``generate["train"]`` from seed ``generate["seed"]``, the pretraining range),
    ``pairs_heldout`` (``generate["heldout"]`` from ``generate["heldout_seed"]``, the pretext held-out
    range) and, when ``generate["heldout_inter"]`` names tasks, ``pairs_heldout_inter`` (OOPP held-out
    classes). ``generate`` is the recipe's ``data.generate`` node (a dict or DictConfig, with the
    executor settings of ``Executor.from_cfg``). Writes ``data_dir/generation.json`` (this call's
    report and the pairs per source of every set); returns ``{set name: pair root}``."""
    from omegaconf import OmegaConf

    from lavaman_rl.data.pairs import PairDataset

    g = OmegaConf.create(OmegaConf.to_container(generate, resolve=True) if OmegaConf.is_config(generate) else generate)
    sets = {"train": (g.train, g.seed, "train", "pretrain"),
            "heldout": (g.heldout, g.heldout_seed, "val", "pretext_heldout")}
    if g.get("heldout_inter"):
        sets["heldout_inter"] = (g.heldout_inter, g.heldout_seed, "val", "pretext_heldout")
    data = Path(data_dir)
    reports, roots = {}, {}
    for name, (tasks, seed, split, purpose) in sets.items():
        roots[name] = data / f"pairs_{name}"
        reports[name] = generate_sim_pairs(roots[name], data / f"demos_{name}", OmegaConf.to_container(tasks, resolve=True),
                                           seed=int(seed), split=split, purpose=purpose, executor=Executor.from_cfg(g),
                                           seeds_per_task=int(g.get("seeds_per_task", 25)))
    totals = {k: PairDataset(r).summary() for k, r in roots.items()}
    atomic_write_text(data / "generation.json", json.dumps({"this_call": reports, "pairs_per_source": totals}, indent=1))
    return roots

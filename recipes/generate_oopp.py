"""Generate OOPP demonstrations and pretraining pairs.

    python recipes/generate_oopp.py out=data/oopp n=100 split=train workers=2
    python recipes/generate_oopp.py tasks='[packing-objects-seq]' n=5 out=/tmp/oopp
    python recipes/generate_oopp.py out=/shared/oopp n=5000 executor=ray ray.address=auto   # a Ray cluster

For every task, oracle episodes are rolled out in ``TabletopEnv`` with CLIPort's seeds (train 0, 2,
4, ...; val 1, 3, ...; test 10001, 10003, ...); only episodes with total reward > 0.99 are kept, each
stored as one ``DemoStore`` episode (TorchRL rollout layout: root and ``"next"`` observations,
actions, reward, done) under ``out/<task>/``. The seeds are tried in rounds of tasks of
``seeds_per_task`` seeds, for all tasks at once, by ``executor=local`` (``workers`` processes) or
``executor=ray`` (``lavaman_rl.data.executors``); the kept episodes are the first ``n`` successful
seeds of each task whatever the executor. Tried seeds are logged in ``out/<task>/attempts.jsonl``;
a rerun resumes: stored and tried seeds are skipped.
``out/<task>/summary.json`` = {task, split, n_requested, n_saved, oracle_success_rate, seconds}.

Pretraining pairs (paper: first frame, last frame, instruction) are then written from the stored
episodes into ``out/pairs`` (``PairWriter`` format), one per completed sub-goal: for *seq* tasks
each packed object, for *group* tasks the whole episode. Pairs are rebuilt from the stores on every
run (episodes in seed order), so they always match the demonstrations on disk.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.data.seeds import split_seed_range
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.executors import Executor, Quota, fill_quotas
from lavaman_rl.data.pairs import PairWriter
from lavaman_rl.data.seeded_demos import oopp_demo_task


def _attempts(path: Path) -> dict[int, bool]:
    out = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                out[int(rec["seed"])] = bool(rec["saved"])
    return out


def generate_tasks(tasks, split: str, n: int, out: Path, executor: Executor, seeds_per_task: int = 5,
                   library: str | None = None) -> list[dict]:
    """``n`` successful demos of every task under ``out/<task>`` (at most ``4 n + 10`` seeds tried
    per task and call); returns one summary per task."""
    t0 = time.time()
    quotas, logs = {}, {}
    for task in tasks:
        store = DemoStore(out / task)
        logs[task] = _attempts(out / task / "attempts.jsonl")
        done = store.seeds() | set(logs[task])
        untried = (s for s in split_seed_range(split) if s not in done)
        quotas[task] = Quota((str(out / task), task, split, library), untried, n - len(store), 4 * n + 10)

    def log(task, records):
        with open(out / task / "attempts.jsonl", "a") as f:
            for r in records:
                if not r.get("stored_before"):
                    f.write(json.dumps({"seed": r["seed"], "saved": r["saved"], "total_reward": r["total_reward"]}) + "\n")

    records = fill_quotas(oopp_demo_task, quotas, executor, seeds_per_task, desc="oopp", on_records=log)
    summaries = []
    for task in tasks:
        tried = [r for r in records[task] if not r.get("stored_before")]
        ok = sum(1 for r in tried if r["saved"])
        summary = {"task": task, "split": split, "n_requested": n, "n_saved": len(DemoStore(out / task)),
                   "oracle_success_rate": (ok / len(tried)) if tried else None,
                   "episodes_tried_this_run": len(tried), "seconds": round(time.time() - t0, 2)}
        atomic_write_text(out / task / "summary.json", json.dumps(summary, indent=1))
        summaries.append(summary)
    return summaries


def write_pairs(out: Path, tasks, pairs_dir: Path, source: str = "oopp") -> int:
    """(first frame, last frame, instruction) per completed sub-goal of every stored episode."""
    tmp = pairs_dir.with_name(pairs_dir.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    n = 0
    with PairWriter(tmp) as writer:
        for task in tasks:
            for td, meta in DemoStore(out / task).by_seed():
                img, nxt = td.get(keys.OBS_IMAGE), td.get(("next", *keys.OBS_IMAGE))
                pick, place = td.get(keys.ACTION_PICK), td.get(keys.ACTION_PLACE)
                for t0, t1, text in meta["subgoals"]:
                    one = t0 == t1
                    writer.add(img[t0], nxt[t1], text, source, pick[t0] if one else None,
                               place[t0] if one else None)
                    n += 1
    shutil.rmtree(pairs_dir, ignore_errors=True)
    os.replace(tmp, pairs_dir)
    return n


@hydra.main(version_base=None, config_path="config", config_name="generate_oopp")
def main(cfg: DictConfig) -> None:
    print(OmegaConf.to_yaml(cfg))
    out = Path(cfg.out).absolute()  # tasks may run in other processes and on other nodes
    out.mkdir(parents=True, exist_ok=True)
    from lavaman_rl.envs.oopp.library import load_library

    load_library(cfg.library or None)  # build the cache once before workers start
    summaries = generate_tasks(list(cfg.tasks), cfg.split, int(cfg.n), out, Executor.from_cfg(cfg),
                               int(cfg.seeds_per_task), str(Path(cfg.library).absolute()) if cfg.library else None)
    with open(out / "summary.jsonl", "a") as f:
        for s in summaries:
            f.write(json.dumps(s) + "\n")
            print(json.dumps(s))
    if cfg.pairs:
        n = write_pairs(out, list(cfg.tasks), out / "pairs")
        print(json.dumps({"pairs": n, "root": str(out / "pairs")}))


if __name__ == "__main__":
    main()

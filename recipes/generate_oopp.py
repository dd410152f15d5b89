"""Generate OOPP demonstrations and pretraining pairs.

    python recipes/generate_oopp.py out=data/oopp n=100 split=train workers=2
    python recipes/generate_oopp.py tasks='[packing-objects-seq]' n=5 out=/tmp/oopp

For every task, oracle episodes are rolled out in ``TabletopEnv`` with CLIPort's seeds (train 0, 2,
4, ...; val 1, 3, ...; test 10001, 10003, ...); only episodes with total reward > 0.99 are kept, each
stored as one ``DemoStore`` episode (TorchRL rollout layout: root and ``"next"`` observations,
actions, reward, done) under ``out/<task>/``. A rerun resumes: stored seeds are skipped.
``out/<task>/summary.json`` = {task, split, n_requested, n_saved, oracle_success_rate, seconds}.

Pretraining pairs (paper: first frame, last frame, instruction) are then written from the stored
episodes into ``out/pairs`` (``PairWriter`` format), one per completed sub-goal: for *seq* tasks
each packed object, for *group* tasks the whole episode. Pairs are rebuilt from the stores on every
run, so they always match the demonstrations on disk.
"""

from __future__ import annotations

import itertools
import json
import multiprocessing as mp
import os
import shutil
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm


from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.data.collect import FIRST_SEED, SUCCESS_THRESHOLD, first_seed
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.pairs import PairWriter, instructions_of


def run_episode(env, seed: int):
    """Oracle rollout of scene ``seed``: ``(td [T], total_reward)``."""
    from lavaman_rl.envs.tabletop import OraclePolicy

    env.set_seed(seed)
    td = env.rollout(max_steps=50, policy=OraclePolicy(env), break_when_any_done=True)
    return td, float(env.total_reward)


def subgoal_pairs(td, instr: list[str]):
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


def _worker(task: str, split: str, out: str, quota: int, rank: int, workers: int, max_tries: int,
            progress: bool) -> dict:
    torch.set_num_threads(1)
    from lavaman_rl.envs.tabletop import TabletopEnv

    store = DemoStore(Path(out) / task)
    done = store.seeds()
    env = TabletopEnv(task=task, split=split)
    saved = sum(1 for s in done if _owner(s, split, workers) == rank)
    tried = ok = 0
    bar = tqdm(total=quota, initial=min(saved, quota), desc=f"{task}[{rank}]", disable=not progress, position=rank)
    for i, seed in enumerate(itertools.count(first_seed(split), 2)):
        if saved >= quota or tried >= max_tries:
            break
        if i % workers != rank or seed in done:
            continue
        td, total = run_episode(env, seed)
        tried += 1
        if total > SUCCESS_THRESHOLD:
            ok += 1
            instr = instructions_of(td)
            store.append(td, {"seed": seed, "task": task, "split": split, "instructions": instr,
                              "total_reward": total, "subgoals": subgoal_pairs(td, instr)})
            saved += 1
            bar.update(1)
    bar.close()
    env.close()
    return {"tried": tried, "ok": ok}


def _owner(seed: int, split: str, workers: int) -> int:
    return ((seed - FIRST_SEED[split]) // 2) % workers


def generate_task(task: str, split: str, n: int, out: Path, workers: int, progress: bool = True) -> dict:
    t0 = time.time()
    quotas = [n // workers + (1 if r < n % workers else 0) for r in range(workers)]
    args = [(task, split, str(out), quotas[r], r, workers, 4 * quotas[r] + 10, progress) for r in range(workers)]
    if workers == 1:
        results = [_worker(*args[0])]
    else:
        with mp.get_context("spawn").Pool(workers) as pool:
            results = pool.starmap(_worker, args)
    tried = sum(r["tried"] for r in results)
    summary = {"task": task, "split": split, "n_requested": n, "n_saved": len(DemoStore(out / task)),
               "oracle_success_rate": (sum(r["ok"] for r in results) / tried) if tried else None,
               "episodes_tried_this_run": tried, "seconds": round(time.time() - t0, 2)}
    atomic_write_text(out / task / "summary.json", json.dumps(summary, indent=1))
    return summary


def write_pairs(out: Path, tasks, pairs_dir: Path, source: str = "oopp") -> int:
    """(first frame, last frame, instruction) per completed sub-goal of every stored episode."""
    tmp = pairs_dir.with_name(pairs_dir.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    n = 0
    with PairWriter(tmp) as writer:
        for task in tasks:
            for td, meta in DemoStore(out / task):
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
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if cfg.library:
        os.environ["LAVAMAN_OOPP_LIBRARY"] = str(cfg.library)
    from lavaman_rl.envs.oopp.library import load_library

    load_library(cfg.library or None)  # build the cache once before workers start
    summaries = [generate_task(t, cfg.split, int(cfg.n), out, int(cfg.workers), bool(cfg.progress)) for t in cfg.tasks]
    with open(out / "summary.jsonl", "a") as f:
        for s in summaries:
            f.write(json.dumps(s) + "\n")
            print(json.dumps(s))
    if cfg.pairs:
        n = write_pairs(out, list(cfg.tasks), out / "pairs")
        print(json.dumps({"pairs": n, "root": str(out / "pairs")}))


if __name__ == "__main__":
    main()

"""Oracle demonstrations of a tabletop task, stored as a ``DemoStore``.

    python recipes/generate_demos.py task=put-block-in-bowl split=train n=100 out=DIR workers=2

Seeds follow CLIPort (train 0, 2, 4, ...; val 1, 3, 5, ...; test 10001, 10003, ...). Each seed is
rolled out with the oracle; episodes with total reward > 0.99 are kept as one ``DemoStore``
episode under ``DIR`` (the TorchRL rollout ``[T]``: root ``("observation", "image"|"height")``,
``"language_instruction"``, ``("action", "pick"|"place")``, plus ``"reward"`` ``[T, 1]`` and
``"seed"`` ``[T]``, and ``("next", ...)`` with the next colour image, reward and done flags).
Every attempted seed is logged in ``DIR/attempts.jsonl``, so an interrupted run resumes where it
stopped (done seeds, saved or failed, are skipped). ``DIR/summary.json`` = {task, split,
n_requested, n_saved, oracle_success_rate, seconds}.
"""

from __future__ import annotations

import itertools
import json
import multiprocessing as mp
import os
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig
from tqdm import tqdm


from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.data.collect import SUCCESS_THRESHOLD, first_seed
from lavaman_rl.data.demos import DemoStore

_ENV = None


def _init_worker(task: str, split: str, mode: str, threads: int) -> None:
    global _ENV
    torch.set_num_threads(threads)
    from lavaman_rl.envs.tabletop import TabletopEnv

    _ENV = TabletopEnv(task=task, split=split, mode=mode)


def oracle_episode(seed: int):
    """Roll out the oracle on scene ``seed`` in this process's env: ``(seed, td [T], total)``."""
    from lavaman_rl.envs.tabletop import OraclePolicy

    env = _ENV
    env.set_seed(seed)
    td = env.rollout(max_steps=1000, policy=OraclePolicy(env), break_when_any_done=True)
    td = td.exclude(("next", keys.OBS_HEIGHT[0], keys.OBS_HEIGHT[1]))
    t = td.batch_size[0]
    td.set(keys.REWARD, td.get(("next", keys.REWARD)).clone())
    td.set("seed", torch.full((t,), seed, dtype=torch.int64))
    return seed, td, float(env.total_reward)


def _read_attempts(path: Path) -> dict[int, float]:
    out = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                out[int(rec["seed"])] = float(rec["total_reward"])
    return out


def generate(task: str, split: str, n: int, out: str | os.PathLike, *, mode: str = "seen",
             workers: int = 2, progress: bool = True, threads: int = 1) -> dict:
    """Fill ``out`` with ``n`` successful oracle demonstrations; returns the summary dict."""
    from lavaman_rl.envs.tabletop import TASKS

    if task not in TASKS:
        raise ValueError(f"task: unknown task {task!r}; known tasks: {sorted(TASKS)}")
    if n < 0:
        raise ValueError(f"n: expected a non-negative number of demonstrations, got {n}")
    out = Path(out)
    store = DemoStore(out)
    attempts_path = out / "attempts.jsonl"
    attempts = _read_attempts(attempts_path)
    done = set(attempts) | store.seeds()
    t0 = time.time()
    seeds = (s for s in itertools.count(first_seed(split), 2) if s not in done)
    saved = len(store)
    bar = tqdm(total=n, initial=min(saved, n), desc=f"{task} {split}", disable=not progress)
    workers = max(1, int(workers))

    def record(seed, td, total):
        nonlocal saved
        ok = total > SUCCESS_THRESHOLD
        if ok and saved < n:
            instr = [str(x) for x in td.get(keys.INSTRUCTION).tolist()]
            store.append(td, {"seed": seed, "task": task, "split": split, "mode": mode,
                              "instruction": instr, "total_reward": total,
                              "steps": int(td.batch_size[0])})
            saved += 1
            bar.update(1)
        with open(attempts_path, "a") as f:
            f.write(json.dumps({"seed": seed, "total_reward": total, "success": ok}) + "\n")
        attempts[seed] = total

    if workers == 1:  # in-process: no start-up cost
        _init_worker(task, split, mode, threads)
        while saved < n:
            record(*oracle_episode(next(seeds)))
    else:
        ctx = mp.get_context("spawn")
        with ctx.Pool(workers, initializer=_init_worker,
                      initargs=(task, split, mode, threads)) as pool:
            while saved < n:
                k = min(2 * workers, n - saved + workers - 1)
                for result in pool.imap(oracle_episode, [next(seeds) for _ in range(k)]):
                    record(*result)
    bar.close()
    n_ok = sum(1 for v in attempts.values() if v > SUCCESS_THRESHOLD)
    summary = {
        "task": task, "split": split, "n_requested": int(n), "n_saved": len(store),
        "oracle_success_rate": n_ok / len(attempts) if attempts else 0.0,
        "seconds": round(time.time() - t0, 3),
    }
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    return summary


@hydra.main(version_base=None, config_path="config", config_name="generate_demos")
def main(cfg: DictConfig) -> None:
    torch.set_num_threads(int(cfg.threads))
    summary = generate(cfg.task, cfg.split, int(cfg.n), cfg.out, mode=cfg.mode,
                       workers=int(cfg.workers), progress=bool(cfg.progress),
                       threads=int(cfg.threads))
    print(json.dumps(summary))


if __name__ == "__main__":
    main()

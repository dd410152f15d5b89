"""Oracle demonstrations of a tabletop task, stored as a ``DemoStore``.

    python recipes/generate_demos.py task=put-block-in-bowl split=train n=100 out=DIR workers=2
    python recipes/generate_demos.py task=put-block-in-bowl n=5000 out=DIR executor=ray ray.address=auto

Seeds follow CLIPort (train 0, 2, 4, ...; val 1, 3, 5, ...; test 10001, 10003, ...). Each seed is
rolled out with the oracle; episodes with total reward > 0.99 are kept as one ``DemoStore``
episode under ``DIR`` (the TorchRL rollout ``[T]``: root ``("observation", "image"|"height")``,
``"language_instruction"``, ``("action", "pick"|"place")``, plus ``"reward"`` ``[T, 1]`` and
``"seed"`` ``[T]``, and ``("next", ...)`` with the next colour image, reward and done flags).
The seeds are tried in rounds of tasks of ``seeds_per_task`` seeds, run by ``executor=local``
(``workers`` processes) or ``executor=ray`` (a Ray cluster; ``lavaman_rl.data.executors``); the
kept episodes are the first ``n`` successful seeds whatever the executor. Every attempted seed is
logged in ``DIR/attempts.jsonl``, so an interrupted run resumes where it stopped (done seeds,
saved or failed, are skipped). ``DIR/summary.json`` = {task, split, n_requested, n_saved,
oracle_success_rate, seconds}.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig

from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.data.seeds import SUCCESS_THRESHOLD, split_seed_range
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.executors import Executor, Quota, fill_quotas
from lavaman_rl.data.seeded_demos import tabletop_demo_task
from lavaman_rl.threads import set_threads


def _read_attempts(path: Path) -> dict[int, float]:
    out = {}
    if path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                rec = json.loads(line)
                out[int(rec["seed"])] = float(rec["total_reward"])
    return out


def generate(task: str, split: str, n: int, out: str | os.PathLike, *, mode: str = "seen",
             workers: int = 2, progress: bool = True, executor: Executor | None = None,
             seeds_per_task: int = 10, max_tries: int | None = None) -> dict:
    """Fill ``out`` with ``n`` successful oracle demonstrations; returns the summary dict.
    ``executor`` (default: ``workers`` local processes) runs the tasks of ``seeds_per_task`` seeds;
    ``max_tries`` bounds the seeds tried by this call (None: until ``n`` are stored)."""
    from lavaman_rl.envs.tabletop import TASKS

    if task not in TASKS:
        raise ValueError(f"task: unknown task {task!r}; known tasks: {sorted(TASKS)}")
    if n < 0:
        raise ValueError(f"n: expected a non-negative number of demonstrations, got {n}")
    ex = executor or Executor(workers=workers, progress=progress)
    out = Path(out).absolute()  # tasks may run in other processes and on other nodes
    store = DemoStore(out)
    attempts_path = out / "attempts.jsonl"
    attempts = _read_attempts(attempts_path)
    done = set(attempts) | store.seeds()
    t0 = time.time()
    untried = (s for s in split_seed_range(split) if s not in done)

    def log(_key, records):
        with open(attempts_path, "a") as f:
            for r in records:
                if r["seed"] not in attempts:
                    total = float(r["total_reward"] or 0.0)
                    f.write(json.dumps({"seed": r["seed"], "total_reward": total,
                                        "success": total > SUCCESS_THRESHOLD}) + "\n")
                    attempts[r["seed"]] = total

    fill_quotas(tabletop_demo_task, {task: Quota((str(out), task, split, mode), untried, n - len(store), max_tries)},
                ex, seeds_per_task, desc=f"{task} {split}", on_records=log)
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
    set_threads(int(cfg.threads))
    summary = generate(cfg.task, cfg.split, int(cfg.n), cfg.out, mode=cfg.mode,
                       executor=Executor.from_cfg(cfg), seeds_per_task=int(cfg.seeds_per_task),
                       max_tries=cfg.max_tries)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()

"""Motion-planned demonstrations of a ManiSkill3 tabletop task, stored as a ``DemoStore``.

    python recipes/generate_maniskill_demos.py task=StackCube-v1 n=20 out=DIR
    python recipes/generate_maniskill_demos.py task=StackCube-v1 n=2000 max_tries=4000 out=DIR executor=ray ray.address=auto

Scenes ``seed0, seed0 + 1, ...`` are solved with ManiSkill's motion-planning solutions (mplib, which
is why the environment holds numpy < 2); successful episodes are kept, the first ``n`` successful
seeds whatever runs the tasks of ``seeds_per_task`` seeds: ``executor=local`` (``workers``
processes) or ``executor=ray`` (a Ray cluster; ``lavaman_rl.data.executors``). Each episode holds per step
``("observation", "image")``, ``("observation", "state")``, ``"action"`` (``pd_joint_pos``), ``"reward"``,
``"success"``; its metadata the seed, task and instruction. A rerun skips seeds already tried
(``DIR/attempts.jsonl``). With ``pairs=true`` the first and last frame of every demonstration and
the instruction are written as pretraining pairs (``DIR/pairs``, source ``maniskill``; episodes in
seed order).
``DIR/summary.json`` = {task, n_requested, n_saved, planner_success_rate, seconds}.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig

from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.collect import collect_maniskill_demos
from lavaman_rl.data.executors import Executor
from lavaman_rl.data.pairs import PairWriter
from lavaman_rl.envs.maniskill import TASKS


def generate(cfg: DictConfig) -> dict:
    if cfg.task not in TASKS:
        raise ValueError(f"task: unknown ManiSkill task {cfg.task!r}; known: {sorted(TASKS)}")
    out = Path(cfg.out).absolute()  # tasks may run in other processes and on other nodes
    t0 = time.time()
    planner = collect_maniskill_demos(cfg.task, out, int(cfg.n), cfg.image_size, int(cfg.seed0), int(cfg.max_tries),
                                      Executor.from_cfg(cfg), int(cfg.get("seeds_per_task", 4)))
    store = DemoStore(out / "episodes")
    if cfg.pairs and len(store):  # rebuilt from all stored episodes, then swapped in
        tmp = out / "pairs.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        with PairWriter(tmp) as writer:
            for steps, meta in store.by_seed():
                writer.add(steps[keys.OBS_IMAGE][0], steps[keys.OBS_IMAGE][-1], meta["instruction"], "maniskill")
        shutil.rmtree(out / "pairs", ignore_errors=True)
        tmp.rename(out / "pairs")
    solved = planner["tried"] - sum(planner["failures"].values())
    summary = {"task": cfg.task, "n_requested": cfg.n, "n_saved": len(store),
               "planner_success_rate": solved / max(planner["tried"], 1), "seconds": round(time.time() - t0, 1)}
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    print(json.dumps(summary))
    return summary


@hydra.main(config_path="config", config_name="generate_maniskill_demos", version_base=None)
def main(cfg: DictConfig) -> dict:
    return generate(cfg)


if __name__ == "__main__":
    main()

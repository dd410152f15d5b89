"""Motion-planned demonstrations of a ManiSkill3 tabletop task, stored as a ``DemoStore``.

    python recipes/generate_maniskill_demos.py task=StackCube-v1 n=20 out=DIR

Scenes ``seed0, seed0 + 1, ...`` are solved with ManiSkill's motion-planning solutions (mplib, which
is why the environment holds numpy < 2); successful episodes are kept. Each episode holds per step
``("observation", "image")``, ``("observation", "state")``, ``"action"`` (``pd_joint_pos``), ``"reward"``,
``"success"``; its metadata the seed, task and instruction. A rerun skips seeds already tried
(``DIR/attempts.jsonl``). With ``pairs=true`` the first and last frame of every demonstration and
the instruction are written as pretraining pairs (``DIR/pairs``, source ``maniskill``).
``DIR/summary.json`` = {task, n_requested, n_saved, planner_success_rate, seconds}.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig
from tqdm import tqdm


from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.pairs import PairWriter
from lavaman_rl.envs.maniskill import ManiSkillEnv


def generate(cfg: DictConfig) -> dict:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    store = DemoStore(out / "episodes")
    log = out / "attempts.jsonl"
    rows = [json.loads(x) for x in log.read_text().splitlines()] if log.exists() else []
    tried = {r["seed"]: r["saved"] for r in rows}
    env = ManiSkillEnv(cfg.task, pixels=True, image_size=tuple(cfg.image_size), control_mode="pd_joint_pos")
    t0 = time.time()
    bar = tqdm(total=cfg.n, initial=min(len(store), cfg.n), desc=f"{cfg.task} demos")
    seed = cfg.seed0
    try:
        while len(store) < cfg.n and seed < cfg.seed0 + cfg.max_tries:
            if seed not in tried:
                steps = env.plan_demo(seed)
                if steps is not None:
                    store.append(steps, {"seed": seed, "task": cfg.task, "instruction": env.instruction,
                                         "steps": int(steps.shape[0])})
                    bar.update(1)
                tried[seed] = steps is not None
                with open(log, "a") as f:
                    f.write(json.dumps({"seed": seed, "saved": tried[seed]}) + "\n")
            seed += 1
    finally:
        bar.close()
        env.close()
    if cfg.pairs and len(store):  # rebuilt from all stored episodes, then swapped in
        tmp = out / "pairs.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        with PairWriter(tmp) as writer:
            for steps, meta in store:
                writer.add(steps[keys.OBS_IMAGE][0], steps[keys.OBS_IMAGE][-1], meta["instruction"], "maniskill")
        shutil.rmtree(out / "pairs", ignore_errors=True)
        tmp.rename(out / "pairs")
    summary = {"task": cfg.task, "n_requested": cfg.n, "n_saved": len(store),
               "planner_success_rate": sum(tried.values()) / max(len(tried), 1), "seconds": round(time.time() - t0, 1)}
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
    print(json.dumps(summary))
    return summary


@hydra.main(config_path="config", config_name="generate_maniskill_demos", version_base=None)
def main(cfg: DictConfig) -> dict:
    return generate(cfg)


if __name__ == "__main__":
    main()

"""Speed of the tabletop suite: seconds per primitive step, reset and demo, and demos per minute
for every task, with the raw physics rate and render rate measured in the same run (so the
overhead of a step reads as a ratio). Single process; ``recipes/generate_demos.py workers=2``
uses both cores.

    python benchmarks/tabletop_speed.py                 # 3 oracle demos per task
    python benchmarks/tabletop_speed.py --demos 10 --tasks put-block-in-bowl --json out.jsonl

CLIPort's own environment + oracle, measured on this machine type (480 Hz physics, three
480x640 renders per step): 1.4-1.8 s per pick-and-place step, reset 3.9-7.0 s, put-block-in-bowl
8-9 s per demo, packing-boxes-pairs 23-25 s, stack-block-pyramid-seq 18-24 s per saved demo.
"""

from __future__ import annotations

import argparse
import json
import time

import pybullet as p
import torch

from lavaman_rl import keys
from lavaman_rl.data.collect import SUCCESS_THRESHOLD, first_seed, split_seeds
from lavaman_rl.envs.tabletop import TASKS, TabletopEnv

CLIPORT_S_PER_DEMO = {"put-block-in-bowl": 8.5, "packing-boxes-pairs": 24.0, "stack-block-pyramid-seq": 21.0}
CLIPORT_S_PER_STEP = 1.6


def raw_rates(env: TabletopEnv, n_phys: int = 1000, n_render: int = 30) -> tuple[float, float]:
    """Physics steps/s and render images/s of the env's current scene."""
    c = env.world.client
    t = time.perf_counter()
    for _ in range(n_phys):
        p.stepSimulation(physicsClientId=c)
    phys = n_phys / (time.perf_counter() - t)
    t = time.perf_counter()
    for _ in range(n_render):
        env.world.render()
    return phys, n_render / (time.perf_counter() - t)


def bench_task(task: str, n_demos: int, split: str = "test") -> dict:
    env = TabletopEnv(task, split=split)
    resets = steps = demo_s = 0.0
    n_steps = n_ok = 0
    phys0 = env.world.n_physics_steps
    for seed in split_seeds(split, n_demos):
        env.set_seed(seed)
        t0 = time.perf_counter()
        td = env.reset()
        t1 = time.perf_counter()
        resets += t1 - t0
        for _ in range(env.max_steps):
            ts = time.perf_counter()
            td = env.step(td.update(env.oracle()))["next"]
            steps += time.perf_counter() - ts
            n_steps += 1
            if td[keys.DONE].item():
                break
        demo_s += time.perf_counter() - t0
        n_ok += env.total_reward > SUCCESS_THRESHOLD
    phys_per_step = (env.world.n_physics_steps - phys0) / max(n_steps, 1)
    env.set_seed(first_seed(split))
    env.reset()
    phys, render = raw_rates(env)
    env.close()
    s_step = steps / max(n_steps, 1)
    row = {
        "task": task, "demos": n_demos, "success": n_ok / n_demos, "s_per_step": s_step,
        "s_per_reset": resets / n_demos, "s_per_demo": demo_s / n_demos,
        "demos_per_min": 60 * n_demos / demo_s, "physics_steps_per_s": phys, "render_img_per_s": render,
        "physics_steps_per_primitive": phys_per_step,
        # what one step costs in units of its parts
        "step_over_render": s_step * render, "step_over_its_physics": s_step / (phys_per_step / phys),
        "speedup_vs_cliport_step": CLIPORT_S_PER_STEP / s_step,
    }
    if task in CLIPORT_S_PER_DEMO:
        row["speedup_vs_cliport_demo"] = CLIPORT_S_PER_DEMO[task] / (demo_s / n_demos)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demos", type=int, default=3, help="oracle demos per task (test seeds)")
    ap.add_argument("--tasks", nargs="*", default=None, help="task names (default: all)")
    ap.add_argument("--json", default=None, help="append one JSON line per task to this file")
    args = ap.parse_args()
    torch.set_num_threads(1)
    tasks = args.tasks or sorted(TASKS)
    for t in tasks:
        if t not in TASKS:
            raise SystemExit(f"--tasks: unknown task {t!r}; known tasks: {sorted(TASKS)}")
    print(f"{'task':28s} {'ok':>4s} {'s/step':>7s} {'s/reset':>8s} {'s/demo':>7s} {'demo/min':>8s} "
          f"{'phys/s':>7s} {'img/s':>6s} {'phys/prim':>9s} {'step/img':>8s} {'x CLIPort':>9s}")
    for t in tasks:
        r = bench_task(t, args.demos)
        speed = r.get("speedup_vs_cliport_demo", r["speedup_vs_cliport_step"])
        print(f"{t:28s} {r['success']:4.2f} {r['s_per_step']:7.3f} {r['s_per_reset']:8.3f} "
              f"{r['s_per_demo']:7.2f} {r['demos_per_min']:8.1f} {r['physics_steps_per_s']:7.0f} "
              f"{r['render_img_per_s']:6.1f} {r['physics_steps_per_primitive']:9.0f} "
              f"{r['step_over_render']:8.2f} {speed:9.1f}", flush=True)
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    main()

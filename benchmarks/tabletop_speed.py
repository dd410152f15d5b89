"""Speed of the tabletop suite: seconds per primitive step, reset and demo, and demos per minute
for every task, with the raw physics rate and render rate measured in the same run (so the
overhead of a step reads as a ratio). Single process; ``recipes/generate_demos.py workers=2``
uses both cores.

    python benchmarks/tabletop_speed.py                 # 3 oracle demos per task
    python benchmarks/tabletop_speed.py --demos 10 --tasks put-block-in-bowl --json out.jsonl
    python benchmarks/tabletop_speed.py --cliport-root DIR   # also time CLIPort's env + oracle from a checkout

Without ``--cliport-root`` the "x CLIPort" column divides by *recorded* figures of CLIPort's own
environment + oracle (``CLIPORT_RECORDED_*`` below, not measured by the run that prints them). With
``--cliport-root DIR`` (a CLIPort checkout with its assets and its Python dependencies installed,
e.g. gym and kornia), CLIPort's environment (480 Hz physics, as its ``demos.py``) and scripted
oracle run on the same tasks and seeds in the same process, and the column divides by those
measured times.
"""

from __future__ import annotations

import argparse
import importlib
import json
import random
import sys
import time
from pathlib import Path

import numpy as np
import pybullet as p

from lavaman_rl import keys
from lavaman_rl.data.seeds import SUCCESS_THRESHOLD, first_seed, split_seeds
from lavaman_rl.envs.tabletop import TASKS, TabletopEnv
from lavaman_rl.threads import set_threads

# Recorded earlier with CLIPort's environment + oracle on a machine of this type (480 Hz physics, three
# 480x640 renders per step): put-block-in-bowl 8-9 s per demo, packing-boxes-pairs 23-25 s,
# stack-block-pyramid-seq 18-24 s (midpoints below), 1.4-1.8 s per pick-and-place step, reset 3.9-7.0 s.
# Reference figures only; --cliport-root measures them instead.
CLIPORT_RECORDED_S_PER_DEMO = {"put-block-in-bowl": 8.5, "packing-boxes-pairs": 24.0, "stack-block-pyramid-seq": 21.0}
CLIPORT_RECORDED_S_PER_STEP = 1.6
# files of a CLIPort checkout this benchmark needs (relative to --cliport-root)
CLIPORT_FILES = ("cliport/environments/environment.py", "cliport/tasks/__init__.py",
                 "cliport/environments/assets/ur5/ur5.urdf", "cliport/environments/assets/ur5/workspace.urdf",
                 "cliport/environments/assets/plane/plane.urdf")


class CLIPortUnavailable(RuntimeError):
    """The CLIPort checkout given by --cliport-root is missing files or Python dependencies."""


def load_cliport(root: str | Path):
    """``(Environment class, task registry)`` from the CLIPort checkout at ``root``; raises
    :class:`CLIPortUnavailable` naming the missing directory, files or Python module."""
    root = Path(root).expanduser().resolve()
    if not root.is_dir():
        raise CLIPortUnavailable(f"--cliport-root {root}: no such directory (expected a CLIPort checkout)")
    missing = [f for f in CLIPORT_FILES if not (root / f).is_file()]
    if missing:
        raise CLIPortUnavailable(f"--cliport-root {root}: not a CLIPort checkout with assets, missing {', '.join(missing)}")
    sys.path.insert(0, str(root))
    try:
        env_mod = importlib.import_module("cliport.environments.environment")
        tasks_mod = importlib.import_module("cliport.tasks")
    except ImportError as e:
        for m in [m for m in sys.modules if m == "cliport" or m.startswith("cliport.")]:
            del sys.modules[m]  # a half-imported checkout must not shadow a later one
        name = getattr(e, "name", None) or str(e)
        raise CLIPortUnavailable(f"--cliport-root {root}: CLIPort needs the Python module {name!r}, which is not "
                                 f"installed here (CLIPort's requirements.txt lists its dependencies): {e}") from e
    finally:
        sys.path.remove(str(root))
    return env_mod.Environment, tasks_mod.names


def cliport_task_name(task: str, names) -> str | None:
    """CLIPort's name of one of our tasks (its seen-colours variant, Google objects for the object
    stand-ins), or None when CLIPort has no such task (OOPP)."""
    for cand in (task, f"{task}-seen-colors", task.replace("-objects-", "-google-objects-")):
        if cand in names:
            return cand
    return None


def make_cliport_env(environment, root: str | Path):
    """CLIPort's environment at 480 Hz (as its demos.py), one per process: it drives PyBullet's default
    connection, so it is made before any of our envs (which pass their own connection ids)."""
    return environment(str(Path(root).expanduser().resolve() / "cliport/environments/assets"), disp=False,
                       shared_memory=False, hz=480)


def bench_cliport(env, names, task: str, n_demos: int, split: str = "test") -> dict | None:
    """CLIPort's env + oracle on the seeds of ``split`` (the loop of its demos.py) → timings, or None
    when CLIPort has no counterpart of ``task``."""
    name = cliport_task_name(task, names)
    if name is None:
        return None
    t = names[name]()
    t.mode = split
    agent = t.oracle(env)
    resets = steps = demo_s = 0.0
    n_steps = n_ok = 0
    for seed in split_seeds(split, n_demos):
        np.random.seed(seed)
        random.seed(seed)
        env.set_task(t)
        t0 = time.perf_counter()
        obs = env.reset()
        info = env.info
        resets += time.perf_counter() - t0
        total = 0.0
        for _ in range(t.max_steps):
            ts = time.perf_counter()  # oracle + step, as timed for our env
            obs, reward, done, info = env.step(agent.act(obs, info))
            steps += time.perf_counter() - ts
            n_steps += 1
            total += reward
            if done:
                break
        demo_s += time.perf_counter() - t0
        n_ok += total > SUCCESS_THRESHOLD
    return {"cliport_task": name, "success": n_ok / n_demos, "s_per_step": steps / max(n_steps, 1),
            "s_per_reset": resets / n_demos, "s_per_demo": demo_s / n_demos}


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
        "speedup_vs_cliport_recorded_step": CLIPORT_RECORDED_S_PER_STEP / s_step,
    }
    if task in CLIPORT_RECORDED_S_PER_DEMO:
        row["speedup_vs_cliport_recorded_demo"] = CLIPORT_RECORDED_S_PER_DEMO[task] / (demo_s / n_demos)
    return row


def speedup(row: dict) -> str:
    """The "x CLIPort" cell: measured CLIPort demo time over ours when measured, else the recorded
    demo (or step) time, labelled."""
    if "speedup_vs_cliport_measured_demo" in row:
        return f"{row['speedup_vs_cliport_measured_demo']:.1f} measured"
    if "speedup_vs_cliport_recorded_demo" in row:
        return f"{row['speedup_vs_cliport_recorded_demo']:.1f} rec. demo"
    return f"{row['speedup_vs_cliport_recorded_step']:.1f} rec. step"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--demos", type=int, default=3, help="oracle demos per task (test seeds)")
    ap.add_argument("--tasks", nargs="*", default=None, help="task names (default: all)")
    ap.add_argument("--json", default=None, help="append one JSON line per task to this file")
    ap.add_argument("--cliport-root", default=None, metavar="DIR",
                    help="a CLIPort checkout (with assets and its Python dependencies): time its env + oracle "
                         "on the same tasks and seeds in this run")
    args = ap.parse_args()
    set_threads(1)
    tasks = args.tasks or sorted(TASKS)
    for t in tasks:
        if t not in TASKS:
            raise SystemExit(f"--tasks: unknown task {t!r}; known tasks: {sorted(TASKS)}")
    cliport_env = names = None
    if args.cliport_root:
        try:
            environment, names = load_cliport(args.cliport_root)
        except CLIPortUnavailable as e:
            raise SystemExit(str(e)) from e
        cliport_env = make_cliport_env(environment, args.cliport_root)
    print(f"{'task':28s} {'ok':>4s} {'s/step':>7s} {'s/reset':>8s} {'s/demo':>7s} {'demo/min':>8s} "
          f"{'phys/s':>7s} {'img/s':>6s} {'phys/prim':>9s} {'step/img':>8s} {'x CLIPort':>16s}")
    for t in tasks:
        r = bench_task(t, args.demos)
        if cliport_env is not None:
            c = bench_cliport(cliport_env, names, t, args.demos)
            if c is not None:
                r["cliport"] = c
                r["speedup_vs_cliport_measured_demo"] = c["s_per_demo"] / r["s_per_demo"]
                r["speedup_vs_cliport_measured_step"] = c["s_per_step"] / r["s_per_step"]
        print(f"{t:28s} {r['success']:4.2f} {r['s_per_step']:7.3f} {r['s_per_reset']:8.3f} "
              f"{r['s_per_demo']:7.2f} {r['demos_per_min']:8.1f} {r['physics_steps_per_s']:7.0f} "
              f"{r['render_img_per_s']:6.1f} {r['physics_steps_per_primitive']:9.0f} "
              f"{r['step_over_render']:8.2f} {speedup(r):>16s}", flush=True)
        if "cliport" in r:
            c = r["cliport"]
            print(f"{'  CLIPort ' + c['cliport_task']:28s} {c['success']:4.2f} {c['s_per_step']:7.3f} "
                  f"{c['s_per_reset']:8.3f} {c['s_per_demo']:7.2f} {60 / c['s_per_demo']:8.1f}", flush=True)
        if args.json:
            with open(args.json, "a") as f:
                f.write(json.dumps(r) + "\n")


if __name__ == "__main__":
    main()

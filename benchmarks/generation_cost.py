"""Cost of a pretraining pair and of a demonstration per core, for every simulator source, in one
process: the CPU seconds (this process's user + system time, which the load of other jobs does not
inflate) and the wall seconds of a few seeds run through the generators' own task functions (the
unit ``lavaman_rl.data.executors`` runs locally or on Ray).

    python benchmarks/generation_cost.py                                   # every source, 3 seeds each
    python benchmarks/generation_cost.py --sources tabletop:put-block-in-bowl,oopp:packing-objects-seq --seeds 6
    python benchmarks/generation_cost.py --json cost.jsonl

Sources (``kind:task``) and what one seed gives:

- ``tabletop:<task>`` / ``oopp:<packing task>``: an oracle episode, kept whatever its reward, and one
  pair per completed sub-goal (``lavaman_rl.data.sim_pairs.sim_pairs_task``, what the pretraining
  recipe generates);
- ``kitchen:<task>``: a scripted-expert demo (kept when it succeeds) with two camera views, and
  ``starts_per_demo`` (4) pairs per view (``recipes/bc_franka_kitchen.py``);
- ``maniskill:<task>``: a motion-planned demo (kept when it succeeds) and one pair (first, last frame).

The environment is built once before the timed seeds (its cost is printed apart: a worker pays it
once). Per source one JSON line: seeds, demos kept, pairs, cpu/wall seconds and their ratios, and
the disk size of a stored demo and of a written pair (tabletop/OOPP pairs only: the other sources'
pairs are written later by their recipes).
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import time
from functools import partial
from pathlib import Path

from lavaman_rl.threads import set_threads

DEFAULT = ("tabletop:put-block-in-bowl,tabletop:stack-block-pyramid-seq,oopp:packing-objects-seq,"
           "oopp:packing-objects-group,kitchen:slide_door,maniskill:PickCube-v1")
KITCHEN_PAIRS_PER_VIEW = 4  # recipes/config/bc_franka_kitchen.yaml pretrain.starts_per_demo


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _timed(fn):
    c, w = cpu_seconds(), time.perf_counter()
    out = fn()
    return out, cpu_seconds() - c, time.perf_counter() - w


def _bytes(root: Path) -> int:
    return sum(f.stat().st_size for f in root.rglob("*") if f.is_file())


def measure(source: str, seeds: list[int], tmp: Path) -> dict:
    """Build the source's environment, then run its generator task on ``seeds``; returns the costs."""
    from lavaman_rl.data.seeded_demos import cached_env, close_cached_env

    kind, _, task = source.partition(":")
    root = tmp / source.replace(":", "_")
    if kind in ("tabletop", "oopp"):
        from lavaman_rl.data.seeds import first_seed
        from lavaman_rl.data.seeded_demos import tabletop_env
        from lavaman_rl.data.sim_pairs import sim_pairs_task

        seeds = [first_seed("train") + s for s in seeds]
        make = partial(tabletop_env, task, "train", "seen")
        run = lambda: sim_pairs_task(str(root / "pairs"), str(root / "demos"), task, "train", "seen", seeds)  # noqa: E731
        count = lambda rep: (len(seeds) - len(rep["unbuildable_seeds"]), rep["new_pairs"])  # noqa: E731
    elif kind == "kitchen":
        from lavaman_rl.data.kitchen_demos import demo_seed, kitchen_demo_task
        from lavaman_rl.envs.kitchen import KitchenEnv

        views = ["left_cap", "right_cap"]
        seeds = [demo_seed(task, s) for s in seeds]
        make = partial(KitchenEnv, task, views=tuple(views))
        run = lambda: kitchen_demo_task(str(root), task, views, 0.05, seeds)  # noqa: E731
        count = lambda recs: (sum(r["saved"] for r in recs), sum(r["saved"] for r in recs) * KITCHEN_PAIRS_PER_VIEW * len(views))  # noqa: E731
    elif kind == "maniskill":
        from lavaman_rl.data.seeded_demos import maniskill_demo_task, maniskill_env

        make = partial(maniskill_env, task, (128, 128))
        run = lambda: maniskill_demo_task(str(root), task, [128, 128], "pd_joint_pos", seeds)  # noqa: E731
        count = lambda recs: (sum(r["saved"] for r in recs), sum(r["saved"] for r in recs))  # noqa: E731
    else:
        raise ValueError(f"source {source!r}: expected tabletop:, oopp:, kitchen: or maniskill:<task>")
    _, build_cpu, build_wall = _timed(lambda: cached_env(make))
    rep, cpu, wall = _timed(run)
    close_cached_env()
    demos, pairs = count(rep)
    demo_bytes = _bytes(root / "demos" if (root / "demos").is_dir() else root)
    pair_bytes = _bytes(root / "pairs") if (root / "pairs").is_dir() else None
    return {"source": source, "seeds": len(seeds), "demos": int(demos), "pairs": int(pairs),
            "mb_per_demo": round(demo_bytes / demos / 1e6, 3) if demos else None,
            "mb_per_pair": round(pair_bytes / pairs / 1e6, 3) if pair_bytes and pairs else None,
            "cpu_s": round(cpu, 2), "wall_s": round(wall, 2), "env_build_cpu_s": round(build_cpu, 2),
            "cpu_s_per_demo": round(cpu / demos, 3) if demos else None,
            "cpu_s_per_pair": round(cpu / pairs, 3) if pairs else None,
            "pairs_per_demo": round(pairs / demos, 2) if demos else None,
            "wall_s_per_pair": round(wall / pairs, 3) if pairs else None}


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sources", default=DEFAULT, help="comma-separated kind:task")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per source")
    ap.add_argument("--json", default=None, help="append the rows to this JSONL file")
    args = ap.parse_args(argv)
    set_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for source in args.sources.split(","):
            row = measure(source.strip(), list(range(args.seeds)), Path(tmp))
            rows.append(row)
            print(json.dumps(row), flush=True)
            if args.json:
                with open(args.json, "a") as f:
                    f.write(json.dumps(row) + "\n")
    return rows


if __name__ == "__main__":
    main()

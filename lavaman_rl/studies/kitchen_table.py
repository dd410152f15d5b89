"""Paper Table 3(b) at CPU scale, as committed per-cell records: Franka Kitchen behaviour cloning on a
frozen backbone (R3M's protocol: 25 demonstrations per task, five tasks, two camera views, three seeds).

A cell (``KitchenCell``) is one backbone × view × seed × task: frozen features of the task's first
``per_task`` demonstrations in that view, the BatchNorm → 256 → 256 → 9 MLP trained by
``lavaman_rl.train.bc`` with the cell's seed, and, where R3M reports the best of its evaluations, a
choice on val rollouts: every ``bc.eval_every`` steps the policy runs ``n_val`` val episodes (seeds
``KITCHEN_VAL_SEED + i``), the best one (the latest on ties) then runs ``n_test`` test episodes
(``KITCHEN_TEST_SEED + i``) once. Val and test seeds are the same for every cell and far from the
demonstrations' (``kitchen_demos.demo_seed``: below 50,000), so backbones compare paired.

``run_cell`` writes ``<records>/table3b/<backbone>/<view>/seed<s>/<task>.json``: the cell, the backbone
weights' SHA-256, the BC and protocol settings, the demonstrations' seeds, every val evaluation, the
chosen step, every test episode, the machine and the wall times. ``summarise`` rebuilds the table from
the records alone in the shape of ``lavaman_rl.evaluate.results`` (runs = views × seeds, the run-episode
bootstrap of rliable), with each row's paired difference against the baseline row.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from lavaman_rl.evaluate import results
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies.replicates import read_record_as, weights_sha256

__all__ = ["KITCHEN_VAL_SEED", "KITCHEN_TEST_SEED", "KitchenCell", "cells", "record_path", "read_record", "run_cell",
           "run_cell_with", "summarise", "markdown"]

RECORD_VERSION = 1
KITCHEN_VAL_SEED = 100_000  # val episode i: seed KITCHEN_VAL_SEED + i (demonstrations use seeds below 50,000)
KITCHEN_TEST_SEED = 200_000  # test episode i: seed KITCHEN_TEST_SEED + i, read once per cell


@dataclass(frozen=True)
class KitchenCell:
    """One BC run of Table 3(b)."""

    backbone: str  # row name, e.g. "shipped", "scratch"
    init: str | None  # shipped name or save_lavaman directory; None = random init of ``scratch_like``
    view: str
    seed: int
    task: str

    @property
    def name(self) -> str:
        return f"{self.backbone}/{self.view}/seed{self.seed}/{self.task}"

    @property
    def run(self) -> tuple[str, int]:
        """The (view, seed) replicate the cell belongs to (the statistics' run)."""
        return self.view, self.seed


def cells(backbones: dict, tasks: list[str], views: list[str], seeds: int) -> list[KitchenCell]:
    """Every row × view × seed × task, seed-major (a partial study holds whole seeds of every row first)."""
    from lavaman_rl.envs.kitchen import TASKS, VIEWS

    for t in tasks:
        if t not in TASKS:
            raise ValueError(f"kitchen.tasks: expected names from {sorted(TASKS)}, got {t!r}")
    for v in views:
        if v not in VIEWS:
            raise ValueError(f"kitchen.views: expected names from {list(VIEWS)}, got {v!r}")
    return [KitchenCell(name, init, view, s, task) for s in range(int(seeds)) for view in views
            for name, init in backbones.items() for task in tasks]


def record_path(records: str | os.PathLike, cell: KitchenCell) -> Path:
    return Path(records) / "table3b" / f"{cell.name}.json"


def _bc_config(bc: dict):
    from lavaman_rl.train.bc import BCConfig

    return BCConfig(**bc)


def read_record(records: str | os.PathLike, cell: KitchenCell, bc: dict | None = None,
                protocol: dict | None = None) -> dict | None:
    """The cell's record (None when it has none); one of another cell, other weights or other BC or
    protocol settings is an error naming the difference."""
    return read_record_as(record_path(records, cell), cell,
                          {"bc": None if bc is None else asdict(_bc_config(bc)), "protocol": protocol})


def _backbone(cell: KitchenCell, scratch_like: str):
    """The cell's frozen backbone; ``init`` None: ``scratch_like``'s architecture initialised from the seed."""
    from lavaman_rl.modules import LavaMan, random_like

    if cell.init is None:
        return random_like(LavaMan.from_pretrained(scratch_like), 1000 + cell.seed)
    return LavaMan.from_pretrained(cell.init).eval()


def run_cell(cell: KitchenCell, records: str | os.PathLike, demos_root: str | os.PathLike, bc: dict, protocol: dict,
             threads: int = 1) -> dict:
    """Train, select on val and test one cell; write its record. ``protocol``: ``{per_task, n_val, n_test,
    pool, scratch_like}``; ``demos_root`` holds at least ``per_task`` demonstrations of the task with the
    cell's view. A cell with a record is not run again."""
    from lavaman_rl.core.precision import machine_info
    from lavaman_rl.data.demos import DemoStore
    from lavaman_rl.data.bc_samples import bc_dataset
    from lavaman_rl.data.kitchen_demos import demo_image_key, task_demos
    from lavaman_rl.evaluate.kitchen import KitchenEvaluator
    from lavaman_rl.modules.heads.mlp_policy import make_mlp_policy
    from lavaman_rl.threads import set_threads
    from lavaman_rl.train.bc import BestOnVal, train_bc
    from lavaman_rl.transforms import LavaManTransform

    if (rec := read_record(records, cell, bc, protocol)) is not None:
        return rec
    set_threads(int(threads))
    t0 = time.time()
    n = int(protocol["per_task"])
    demos = task_demos(DemoStore(demos_root), cell.task, n)
    if len(demos) < n:
        raise RuntimeError(f"{demos_root}: {len(demos)} demonstrations of {cell.task}, the protocol needs {n}")
    model = _backbone(cell, protocol["scratch_like"])
    feats = bc_dataset(demos, LavaManTransform(model, pool=protocol["pool"]), demo_image_key(cell.view))
    t_feats = time.time() - t0
    cfg = replace(_bc_config(bc), seed=int(bc.get("seed", 0)) + cell.seed)
    torch.manual_seed(cfg.seed)
    policy = make_mlp_policy(feats.get(("lavaman", "embedding")).shape[-1])
    ev = KitchenEvaluator(model, cell.task, cell.view, pool=protocol["pool"])
    best = BestOnVal(policy, lambda: ev.evaluate(policy, int(protocol["n_val"]), seed=KITCHEN_VAL_SEED))
    try:
        rows = train_bc(policy, feats, cfg, evaluate=best, desc=cell.name)
        t_train = time.time() - t0 - t_feats
        best.restore()
        test = ev.evaluate(policy, int(protocol["n_test"]), seed=KITCHEN_TEST_SEED)
    finally:
        ev.close()
    rec = {
        "version": RECORD_VERSION,
        "cell": asdict(cell),
        "init_sha256": weights_sha256(cell.init),
        "bc": asdict(_bc_config(bc)),  # the study's seed; the cell trained with seed + cell.seed
        "protocol": dict(protocol),
        "demo_seeds": [int(m["seed"]) for _, m in demos],
        "val": [{"step": r["step"], "loss": round(float(r["loss"]), 6), "success": r["success"],
                 "outcomes": r["outcomes"]} for r in rows],
        "checkpoint": best.step,
        "test": [{"seed": KITCHEN_TEST_SEED + i, "success": int(o)} for i, o in enumerate(test["outcomes"])],
        "score": test["success"],
        "machine": {**machine_info(), "precision": "fp32"},  # frozen features and the MLP run in fp32
        "wall_s": {"features": round(t_feats, 1), "train_and_val": round(t_train, 1),
                   "test": round(time.time() - t0 - t_feats - t_train, 1)},
    }
    write_json(rec, record_path(records, cell))
    return rec


def run_cell_with(cell: KitchenCell, kwargs: dict) -> dict:
    """``run_cell(cell, **kwargs)``: the module-level form a process pool pickles."""
    return run_cell(cell, **kwargs)


def summarise(cell_list: list[KitchenCell], records: str | os.PathLike, baseline: str = "scratch",
              bc: dict | None = None, protocol: dict | None = None) -> dict:
    """The summary of :func:`lavaman_rl.evaluate.results.summarise` (rows = backbones, runs = ``<view>/seed<s>``,
    test success × 100; a row counts the runs it has for every task, a difference the runs both rows
    have) and ``status: {done, left}``, from the records alone."""
    tasks = list(dict.fromkeys(c.task for c in cell_list))
    entries, done = [], 0
    for c in cell_list:
        rec = read_record(records, c, bc, protocol)
        done += rec is not None
        if rec is not None:
            entries.append((c.backbone, f"{c.view}/seed{c.seed}", c.task, [100.0 * e["success"] for e in rec["test"]]))
    return {**results.summarise(results.collect(entries, tasks), tasks, baseline),
            "status": {"done": done, "left": len(cell_list) - done}}


def markdown(res: dict) -> str:
    """Table 3(b)'s layout (success %, val-selected policy, test episodes) with 95 % intervals; the
    paper's LaVA-Man row (the best of R3M-style evaluations, recorded) beside."""
    from lavaman_rl.evaluate.kitchen import PAPER_TABLE_3B, TABLE_COLUMNS

    tasks = res["tasks"]
    paper = ("| paper: LaVA-Man B/16 (max over evaluations, recorded) | | " + " | ".join(f"{PAPER_TABLE_3B[t]:.1f}" for t in tasks)
             + f" | {sum(PAPER_TABLE_3B[t] for t in tasks) / len(tasks):.1f} |")
    return results.markdown(res, results.percent, TABLE_COLUMNS, extra=[paper]).rstrip("\n")

"""The paper's tabletop tables in its own protocol, as committed per-cell records (paper Tables 1 and 2).

A *target* is one of the paper's tables: its tasks, the seen-class twin each unseen-class task trains on
(CLIPort's protocol: one multi-task model trained on the seen tasks' demonstrations, evaluated on
every task) and the paper's published values. A *cell* (``TableCell``) is one multi-task fine-tuning of
one backbone at one budget (demonstrations per training task) and run: run r trains on episodes
``r·n … r·n + n − 1`` of every training task's store with seed ``train.seed + r`` (the same sets for
every backbone, so backbones compare paired), chooses its checkpoint on the val average over the
table's tasks and reads every task's test seeds once.

``run_cell`` writes the cell's record (``<records>/table<k>/<n>demos/<backbone>/run<r>.json``): the
config, every training task's demonstration seeds, each checkpoint's val score per task, the chosen
checkpoint, every test episode per task, the machine and the wall times. Checkpoints and demos stay in
``work`` and are never needed again. ``summarise`` rebuilds the table from the records alone, with
the run-episode bootstrap of ``lavaman_rl.evaluate.study_stats`` (rliable).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from lavaman_rl.core.checkpoint import list_checkpoints
from lavaman_rl.core.precision import autocast_dtype, machine_info
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.evaluate import results, study_stats
from lavaman_rl.evaluate.tables import OOPP_TASKS, RAVENS_TASKS, write_json
from lavaman_rl.studies.lift_study import summarise_records
from lavaman_rl.studies.replicates import (best_checkpoint, cell_config, read_checked_record, study_status,
                                           val_scores, weights_sha256)
from lavaman_rl.threads import set_threads

__all__ = ["Target", "TARGETS", "TableCell", "target", "cells", "record_path", "read_record", "run_cell", "run_cell_with", "status",
           "summarise", "markdown"]

RECORD_VERSION = 1

# Published values, as recorded from the paper (mean reward 0–1 per task, then the average), not measured here.
PAPER_TABLE1 = {  # paper Table 1: Ravens, multi-task, 1,000 demonstrations
    "No pre-training": [0.59, 0.72, 0.40, 0.56, 0.33, 0.22, 0.18, 0.64, 0.55, 0.46, 0.47],
    "Voltron": [0.58, 0.70, 0.43, 0.57, 0.80, 0.36, 0.24, 0.70, 0.60, 0.43, 0.54],
    "MPI‡": [0.56, 0.75, 0.41, 0.66, 0.67, 0.22, 0.42, 0.42, 0.46, 0.46, 0.50],
    "CLIPort": [0.78, 0.83, 0.57, 0.77, 0.84, 0.69, 0.82, 0.83, 0.54, 0.58, 0.73],
    "LaVA-Man": [0.83, 0.84, 0.77, 0.83, 0.98, 0.57, 0.67, 0.94, 0.75, 0.93, 0.81],
}
PAPER_TABLE2 = {  # paper Table 2: OOPP, 1,000 demonstrations, 100 test episodes per task
    "CLIPort": [0.62, 0.60, 0.48, 0.65, 0.57, 0.60, 0.587],
    "Voltron": [0.74, 0.68, 0.54, 0.80, 0.71, 0.72, 0.698],
    "MPI‡": [0.69, 0.59, 0.58, 0.73, 0.65, 0.67, 0.651],
    "LaVA-Man": [0.84, 0.74, 0.73, 0.84, 0.86, 0.77, 0.796],
}


@dataclass(frozen=True)
class Target:
    """One of the paper's tables: ``tasks`` in its column order, ``demo_task`` the seen-class twin an
    unseen-class task trains on, ``paper`` its published rows and ``paper_row`` the published row
    each of our backbones is read beside (``{backbone: paper row name}``)."""

    name: str
    title: str
    tasks: tuple[str, ...]
    demo_task: dict = field(default_factory=dict)
    paper: dict = field(default_factory=dict)
    paper_row: dict = field(default_factory=dict)

    @property
    def train_tasks(self) -> list[str]:
        """The tasks whose demonstrations the multi-task model trains on, in column order."""
        return list(dict.fromkeys(self.demo_task.get(t, t) for t in self.tasks))


TARGETS = {
    "1": Target("1", "Ravens, one multi-task model (paper Table 1)", tuple(RAVENS_TASKS),
                {"packing-unseen-objects-seq": "packing-seen-objects-seq",
                 "packing-unseen-objects-group": "packing-seen-objects-group"},
                PAPER_TABLE1, {"scratch": "No pre-training", "shipped": "LaVA-Man"}),
    "2": Target("2", "OOPP, one multi-task model (paper Table 2)", tuple(OOPP_TASKS),
                {"packing-objects-intra-seq": "packing-objects-seq", "packing-objects-inter-seq": "packing-objects-seq",
                 "packing-objects-intra-group": "packing-objects-group",
                 "packing-objects-inter-group": "packing-objects-group"},
                PAPER_TABLE2, {"shipped": "LaVA-Man"}),
}


def target(name: str) -> Target:
    if str(name) not in TARGETS:
        raise ValueError(f"table: expected one of {sorted(TARGETS)}, got {name!r}")
    return TARGETS[str(name)]


@dataclass(frozen=True)
class TableCell:
    """One multi-task fine-tuning of a table: backbone × budget × run."""

    table: str
    backbone: str  # column name, e.g. "shipped", "scratch"
    init: str | None  # shipped name or save_lavaman directory; None = random init
    n_demos: int  # demonstrations per training task
    run: int
    steps: int
    save_every: int

    @property
    def name(self) -> str:
        return f"{self.n_demos}demos/{self.backbone}/run{self.run}"

    @property
    def first_episode(self) -> int:
        return self.run * self.n_demos


def cells(table: str, backbones: dict, budgets: list[dict]) -> list[TableCell]:
    """The table's cells, budget by budget (``{n_demos, runs, steps, save_every}``), run-major within one."""
    target(table)
    return [TableCell(str(table), name, init, int(b["n_demos"]), r, int(b["steps"]), int(b["save_every"]))
            for b in budgets for r in range(int(b["runs"])) for name, init in backbones.items()]


def record_path(records: str | os.PathLike, cell: TableCell) -> Path:
    return Path(records) / f"table{cell.table}" / f"{cell.name}.json"


def read_record(records: str | os.PathLike, cell: TableCell, train: dict | None = None,
                model: dict | None = None) -> dict | None:
    """The cell's record, None when it has none; one of another cell, other backbone weights or (when
    given) other fine-tuning / backbone settings is an error naming the difference."""
    return read_checked_record(record_path(records, cell), cell, train, model)


def run_cell(cell: TableCell, records: str | os.PathLike, work: str | os.PathLike, demos_root: str | os.PathLike,
             train: dict, model: dict, n_val: int, n_test: int, mode: str | None = None, threads: int = 1,
             progress: bool = False) -> dict:
    """Train the cell's multi-task model, choose its checkpoint on val, test every task once, write the
    record. A cell with a record is not run again; a crashed one resumes its training and val scores."""
    import torch

    from lavaman_rl.evaluate.tabletop import evaluate_policy
    from lavaman_rl.modules.heads.affordance import load_affordance
    from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
    from lavaman_rl.data.affordance_samples import AffordanceDemos
    from lavaman_rl.train.affordance import build_model, finetune

    if (rec := read_record(records, cell, train, model)) is not None:
        return rec
    tgt = target(cell.table)
    set_threads(int(threads))
    need = cell.first_episode + cell.n_demos
    stores = {}
    for task in tgt.train_tasks:
        stores[task] = DemoStore(Path(demos_root) / task)
        if len(stores[task]) < need:
            raise ValueError(f"table {cell.table} {cell.name}: {stores[task].root} holds {len(stores[task])} episodes; "
                             f"run {cell.run} needs episodes {cell.first_episode}…{need - 1}")
    cfg = cell_config(cell, train)
    cell_dir = Path(work) / f"table{cell.table}" / cell.name
    cell_dir.mkdir(parents=True, exist_ok=True)
    wall = {}
    t = time.time()
    net = build_model(cell.init, model["preset"], model.get("text_encoder", "minilm"), tuple(model["image_size"]),
                      freeze_backbone=cfg.freeze_backbone, model_overrides=model.get("overrides"),
                      **cfg.head_options())
    data = AffordanceDemos(list(stores.values()), max_episodes=cell.n_demos, first_episode=cell.first_episode)
    finetune(net, data, cfg, cell_dir, progress=progress, desc=f"finetune table {cell.table} {cell.name}")
    wall["train_s"] = time.time() - t
    ckpts = list_checkpoints(cell_dir / "checkpoints")
    if not ckpts or int(ckpts[-1].name[5:]) < cell.steps:
        raise RuntimeError(f"table {cell.table} {cell.name}: {cell_dir} has no checkpoint at step {cell.steps}")
    t = time.time()
    val = val_scores(ckpts, list(tgt.tasks), n_val, mode, cell_dir / "val_scores.json", progress)
    wall["val_s"] = time.time() - t
    best = best_checkpoint(ckpts, val)
    t = time.time()
    episodes = cell_dir / "episodes.jsonl"
    episodes.unlink(missing_ok=True)
    res = evaluate_policy(AffordancePolicy(load_affordance(best)), list(tgt.tasks), "test", n_test, mode=mode,
                          method=cell.name, progress=progress, episodes_path=episodes)
    wall["test_s"] = time.time() - t
    rows = [json.loads(ln) for ln in episodes.read_text().splitlines() if ln.strip()]
    rec = {
        "version": RECORD_VERSION,
        "target": tgt.title,
        "cell": asdict(cell),
        "init_sha256": weights_sha256(cell.init),
        "train": asdict(cfg),
        "model": dict(model),
        "mode": mode,
        "demos": {task: {"episodes": [cell.first_episode, need - 1],
                         "seeds": [int(m["seed"]) for m in s.metas()[cell.first_episode:need]],
                         "fingerprint": s.fingerprint(cell.n_demos, first=cell.first_episode)}
                  for task, s in stores.items()},
        "val": {"n_episodes": n_val, "scores": {k: val[k] for k in sorted(val)}},
        "checkpoint": best.name,
        "test": {task: {"score": res[task]["score"], "success_rate": res[task]["success_rate"],
                        "unbuildable_seeds": res[task].get("unbuildable_seeds", []),
                        "episodes": [{"seed": int(r["seed"]), "total_reward": float(r["total_reward"]),
                                      "success": bool(r["success"])} for r in rows if r["task"] == task]}
                 for task in tgt.tasks},
        "machine": {**machine_info(), "threads": int(threads),
                    "precision": "bf16" if autocast_dtype(cfg.amp, torch.device("cpu")) else "fp32"},
        "wall_s": wall,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    write_json(rec, record_path(records, cell))
    return rec


def status(cells_: list[TableCell], records: str | os.PathLike, train: dict | None = None,
           model: dict | None = None) -> dict:
    """``replicates.study_status``: a left cell's estimate is the mean wall time of the done cells of its
    budget, else of all done cells (None before any is done)."""
    return study_status(cells_, {c: read_record(records, c, train, model) for c in cells_}, lambda c: c.n_demos)


def summarise(cells_: list[TableCell], records: str | os.PathLike, baseline: str = "scratch",
              reps: int = study_stats.REPS, train: dict | None = None, model: dict | None = None) -> dict:
    """Per budget, the statistics of ``lift_study.summarise_records`` over the table's tasks (each
    backbone's runs with a record, paired differences to ``baseline``), from the records alone."""
    if not cells_:
        raise ValueError("cells: none given")
    tgt = target(cells_[0].table)
    out: dict = {"table": tgt.name, "title": tgt.title, "tasks": list(tgt.tasks), "budgets": {}}
    for n in dict.fromkeys(c.n_demos for c in cells_):
        mine = [c for c in cells_ if c.n_demos == n]
        recs: dict = {}
        for c in mine:
            rec = read_record(records, c, train, model)
            if rec is None:
                continue
            for task in tgt.tasks:  # one pseudo-record per (task, run), the shape summarise_records reads
                recs.setdefault(c.backbone, {})[task, c.run] = {
                    "test": {"episodes": rec["test"][task]["episodes"]},
                    "demos": {"seeds": rec["demos"][tgt.demo_task.get(task, task)]["seeds"]},
                    "val": {"scores": {k: v[task] for k, v in rec["val"]["scores"].items()}},
                    "checkpoint": rec["checkpoint"], "machine": rec["machine"]}
        backbones = list(dict.fromkeys(c.backbone for c in mine))
        res = summarise_records(recs, backbones, list(tgt.tasks), baseline, reps)
        res.pop("targets", None)
        out["budgets"][str(n)] = res
    return out


def markdown(res: dict, labels: dict[str, str] | None = None) -> str:
    """Per budget: each backbone's mean reward per task and on average (95 % run-episode intervals),
    its paired difference to the baseline, then the paper's rows and the gap of each backbone to the
    paper row it corresponds to (``Target.paper_row``)."""
    labels = labels or {}
    tgt = target(res["table"])
    columns = {t: RAVENS_TASKS.get(t) or OOPP_TASKS.get(t) or t for t in tgt.tasks}
    out = [f"## {res['title']}\n"]
    for n, b in res["budgets"].items():
        extra = [f"| paper: {row} | – | " + " | ".join(f"{v:.2f}" for v in vals[:-1]) + f" | {vals[-1]:.2f} |"
                 for row, vals in tgt.paper.items()]
        for name, a in b["rows"].items():
            if (row := tgt.paper_row.get(name)) is None:
                continue
            ours = [a["per_task"][t]["mean"] / 100 for t in tgt.tasks] + [a["mean"] / 100]
            extra.append(f"| gap: {labels.get(name, name)} − paper {row} | – | "
                         + " | ".join(f"{o - p:+.2f}" for o, p in zip(ours, tgt.paper[row])) + " |")
        out += [f"### {n} demonstrations per training task\n", results.markdown(b, results.fraction, columns, labels, extra=extra)]
    return "\n".join(out)


def run_cell_with(cell: TableCell, kwargs: dict) -> dict:
    """``run_cell(cell, **kwargs)``: the module-level form a process pool pickles
    (``lavaman_rl.data.executors.run_tasks``)."""
    return run_cell(cell, **kwargs)

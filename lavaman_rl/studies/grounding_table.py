"""Paper Table 3(a) at CPU scale, as committed per-cell records: referring-expression grounding on the
project's simulated OCID-style scenes (``lavaman_rl.data.grounding.generate_synthetic``), accuracy at
IoU ≥ 0.25 in total and by clutter level.

A cell (``GroundingCell``) is one backbone and one seed: a box head trained on the backbone's frozen
fused features (``lavaman_rl.train.grounding``, the Voltron protocol the paper follows) with that seed,
then every evaluation expression scored once. Every cell of a study sees the same scenes (training
scenes from seed 0, evaluation scenes from seed 1,000,000, rendered once into ``work``), so backbones
compare paired. The *text-only* row keeps a backbone's weights but replaces every image by one grey
frame: what the instruction alone locates (the layout prior of the scenes), the floor a backbone that
uses the image must clear.

``run_cell`` writes ``<records>/table3a/<backbone>/seed<s>.json``: the config, the backbone weights'
SHA-256, every evaluation expression's IoU, clutter level and hit, the accuracy table, the machine and
the wall time. ``summarise`` rebuilds the table from the records alone in the shape of
``lavaman_rl.evaluate.results`` (per row the mean over seeds with the seed-expression bootstrap of
rliable, each row's paired difference against the baseline row).
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch

from lavaman_rl import keys
from lavaman_rl.evaluate import results
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies.replicates import read_record_as, weights_sha256

__all__ = ["PAPER_TABLE3A", "GroundingCell", "cells", "record_path", "read_record", "run_cell", "run_cell_with",
           "summarise", "markdown", "GreyImages"]

RECORD_VERSION = 1
LEVELS = ("Minimum", "Medium", "Maximum")

# paper Table 3(a), accuracy at IoU >= 0.25 on OCID-Ref, self-supervised rows (as recorded from the paper,
# not measured here; the real benchmark, not these simulated scenes)
PAPER_TABLE3A = {
    "LaVA-Man": {"Minimum": 0.99, "Medium": 0.96, "Maximum": 0.96, "Total": 0.97},
    "Voltron": {"Minimum": 0.88, "Medium": 0.97, "Maximum": 0.90, "Total": 0.91},
    "MVP": {"Minimum": 0.51, "Medium": 0.52, "Maximum": 0.40, "Total": 0.49},
}


@dataclass(frozen=True)
class GroundingCell:
    """One row of Table 3(a) at one seed."""

    backbone: str  # row name, e.g. "shipped", "scratch", "text_only"
    init: str | None  # shipped name or save_lavaman directory; None = random init of the tiny preset
    seed: int
    text_only: bool = False  # every image replaced by one grey frame

    @property
    def name(self) -> str:
        return f"{self.backbone}/seed{self.seed}"


def cells(backbones: dict, seeds: int, text_only: str | None = None) -> list[GroundingCell]:
    """Every row × seed, seed-major: ``backbones`` ``{row: init}``; ``text_only`` names the row whose
    weights the text-only row uses (None: no such row)."""
    if text_only is not None and text_only not in backbones:
        raise ValueError(f"text_only: {text_only!r} is not one of the backbones {sorted(backbones)}")
    rows = [(name, init, False) for name, init in backbones.items()]
    if text_only is not None:
        rows.append(("text_only", backbones[text_only], True))
    return [GroundingCell(name, init, s, grey) for s in range(int(seeds)) for name, init, grey in rows]


def record_path(records: str | os.PathLike, cell: GroundingCell) -> Path:
    return Path(records) / "table3a" / f"{cell.name}.json"


def read_record(records: str | os.PathLike, cell: GroundingCell, train: dict | None = None,
                data: dict | None = None) -> dict | None:
    """The cell's record (None when it has none); one of another cell, other weights or other training or
    data settings is an error naming the difference."""
    return read_record_as(record_path(records, cell), cell, {"train": None if train is None else _train_config(train),
                                                              "data": data})


def _train_config(train: dict) -> dict:
    """The study's ``GroundingConfig`` as recorded (its ``seed``; a cell trains with ``seed + cell.seed``)."""
    from lavaman_rl.train.grounding import GroundingConfig

    return asdict(GroundingConfig(**train))


class GreyImages(torch.utils.data.Dataset):
    """``dataset`` with every ``OBS_IMAGE`` replaced by one mid-grey frame of the same shape."""

    def __init__(self, dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i):
        td = self.dataset[i]
        td.set(keys.OBS_IMAGE, torch.full_like(td.get(keys.OBS_IMAGE), 128))
        return td


def _scenes(work: Path, data: dict, workers: int) -> Path:
    from lavaman_rl.data.grounding import generate_synthetic

    root = work / "data"
    for split, n, seed0 in (("train", data["train_scenes"], 0), ("val", data["eval_scenes"], 1_000_000)):
        generate_synthetic(root, split, int(n), seed0=seed0, object_split=data["object_split"],
                           per_scene=int(data["per_scene"]), workers=int(workers))
    return root


def _backbone(cell: GroundingCell, seed: int, scratch_like: str):
    """The cell's backbone: its weights, or (``init`` None) the architecture of ``scratch_like`` (shipped
    weights' name or directory) randomly initialised from ``seed``."""
    from lavaman_rl.modules import LavaMan, random_like

    if cell.init is None:
        return random_like(LavaMan.from_pretrained(scratch_like), seed)
    return LavaMan.from_pretrained(cell.init)


def run_cell(cell: GroundingCell, records: str | os.PathLike, work: str | os.PathLike, train: dict, data: dict,
             workers: int = 1, threads: int = 1) -> dict:
    """Render the scenes (once per ``work``, ``workers`` processes), train the head with the cell's seed,
    score every evaluation expression, write the record. ``data``: ``{train_scenes, eval_scenes,
    per_scene, object_split, scratch_like}``. A cell with a record is not run again."""
    from lavaman_rl.core.precision import machine_info
    from lavaman_rl.data.grounding import OCIDRefDataset
    from lavaman_rl.evaluate.grounding import IOU_THRESHOLD, accuracy_by_clutter, predict_boxes
    from lavaman_rl.modules.heads.grounding import box_iou
    from lavaman_rl.threads import set_threads
    from lavaman_rl.train.grounding import GroundingConfig, train_grounding

    if (rec := read_record(records, cell, train, data)) is not None:
        return rec
    set_threads(int(threads))
    t0 = time.time()
    work = Path(work)
    root = _scenes(work, data, workers)
    gcfg = GroundingConfig(**{**train, "seed": int(train.get("seed", 0)) + cell.seed})
    model = _backbone(cell, gcfg.seed, data["scratch_like"]).eval()
    size = tuple(model.config.image_size)
    train_set, eval_set = OCIDRefDataset(root, "train", image_size=size), OCIDRefDataset(root, "val", image_size=size)
    if cell.text_only:
        train_set, eval_set = GreyImages(train_set), GreyImages(eval_set)
    backbone, head = train_grounding(model, train_set, gcfg, work / "heads" / cell.name)
    pred, target, clutter = predict_boxes(backbone, head, eval_set)
    iou = box_iou(pred, target)
    rec = {
        "version": RECORD_VERSION,
        "cell": asdict(cell),
        "init_sha256": weights_sha256(cell.init),
        "train": _train_config(train),  # the study's seed; the cell trained with seed + cell.seed
        "data": dict(data),
        "accuracy": accuracy_by_clutter(pred, target, clutter),
        "expressions": [{"clutter": int(c), "iou": round(float(v), 6), "hit": bool(v >= IOU_THRESHOLD)}
                        for c, v in zip(clutter.tolist(), iou.tolist())],
        "machine": {**machine_info(), "precision": "fp32"},  # the head trains and the frozen features run in fp32
        "wall_s": round(time.time() - t0, 1),
    }
    write_json(rec, record_path(records, cell))
    return rec


def run_cell_with(cell: GroundingCell, kwargs: dict) -> dict:
    """``run_cell(cell, **kwargs)``: the module-level form a process pool pickles."""
    return run_cell(cell, **kwargs)


def summarise(cell_list: list[GroundingCell], records: str | os.PathLike, baseline: str = "scratch",
              train: dict | None = None, data: dict | None = None) -> dict:
    """The summary of :func:`lavaman_rl.evaluate.results.summarise` with the clutter levels as tasks
    (rows = backbones, runs = seeds, hit × 100 per expression; the levels hold different numbers of
    expressions, so a row's mean is over every expression: the Total) and ``status: {done, left}``,
    from the records alone."""
    entries, done = [], 0
    for c in cell_list:
        rec = read_record(records, c, train, data)
        done += rec is not None
        if rec is not None:
            for k, level in enumerate(LEVELS):
                entries.append((c.backbone, c.seed, level,
                                [100.0 * e["hit"] for e in rec["expressions"] if e["clutter"] == k]))
    return {**results.summarise(results.collect(entries, LEVELS), LEVELS, baseline),
            "status": {"done": done, "left": len(cell_list) - done}}


def markdown(res: dict) -> str:
    """Table 3(a)'s layout (accuracy at IoU ≥ 0.25, 0–1) with 95 % intervals, the paper's rows beside."""
    paper = [f"| paper: {row} (OCID-Ref, recorded) | | " + " | ".join(f"{vals[c]:.2f}" for c in (*LEVELS, "Total")) + " |"
             for row, vals in PAPER_TABLE3A.items()]
    return results.markdown(res, results.fraction, runs="seeds", average="Total", extra=paper).rstrip("\n")

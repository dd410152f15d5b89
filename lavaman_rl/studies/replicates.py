"""A replicated fine-tuning study that outlives the machine it runs on: one committed record per cell.

A *cell* (``Replicate``) is one (backbone, task, run) at a demonstration budget. Run r fine-tunes on
its own demonstration set, episodes ``r·n … r·n + n − 1`` of the task's store (the store's first
successful train seeds, so the sets of different runs are disjoint), with its own seed
``train.seed + r``; the sets and seeds are the same for every backbone, so backbones compare paired.
Unseen-class tasks train on their seen-class twin's demonstrations (CLIPort's protocol;
``demo_task``), so such a cell reuses that training and only selects and tests on its own scenes.

``run_replicate`` trains in a scratch directory (``work/…``, never needed again), chooses the
checkpoint on ``n_val`` val seeds, reads ``n_test`` test seeds once and writes the cell's *record*
(``records/<n>demos/<backbone>/<task>/run<r>.json``, a small JSON meant to be committed): the
config, the demonstration seeds, the fine-tuning seed, every checkpoint's val score, the chosen one,
every test episode (seed, total reward, success), the machine and precision and the wall times.
``scores`` rebuilds the ``[runs, tasks, episodes]`` arrays of ``lavaman_rl.evaluate.study_stats``
from the records alone.
"""

from __future__ import annotations

import fnmatch
import functools
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lavaman_rl.atomic import read_json
from lavaman_rl.core.checkpoint import list_checkpoints
from lavaman_rl.core.precision import autocast_dtype, machine_info
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.threads import set_threads

__all__ = ["Replicate", "cell_config", "val_scores", "best_checkpoint", "record_path", "read_record", "read_checked_record", "read_record_as", "run_replicate", "run_group", "run_replicates", "select_cells", "study_settings", "study_status", "scores", "paired_runs"]

RECORD_VERSION = 1


@dataclass(frozen=True)
class Replicate:
    """One cell of a replicated study."""

    backbone: str  # column name, e.g. "shipped", "scratch"
    init: str | None  # shipped name or save_lavaman directory; None = random init
    task: str  # the task evaluated
    demo_task: str  # the task whose demonstrations it trains on (its own, or its seen-class twin)
    run: int  # demonstration set and seed index
    n_demos: int
    steps: int
    save_every: int

    @property
    def name(self) -> str:
        return f"{self.n_demos}demos/{self.backbone}/{self.task}/run{self.run}"

    @property
    def training(self) -> str:
        """The fine-tuning it needs: cells with the same one share it."""
        return f"{self.n_demos}demos/{self.backbone}/{self.demo_task}/run{self.run}"

    @property
    def first_episode(self) -> int:
        return self.run * self.n_demos


def weights_sha256(init: str | None) -> str | None:
    """SHA-256 of the backbone weights ``init`` names (a shipped name or a ``save_lavaman`` directory),
    None for a random init: a record says which weights it measured, so replacing them supersedes it."""
    from lavaman_rl.modules.zoo import is_shipped_name, shipped_dir

    if init is None:
        return None
    path = (shipped_dir(init) if is_shipped_name(init) else Path(init)) / "model.safetensors"
    if not path.is_file():
        raise FileNotFoundError(f"backbone weights {init!r}: {path} is missing")
    st = path.stat()
    return _file_sha256(str(path.resolve()), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=16)
def _file_sha256(path: str, mtime_ns: int, size: int) -> str:
    """SHA-256 of a file, computed once per (path, modification time, size): every record of a study
    names the same few weight files."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def record_path(records: str | os.PathLike, cell: Replicate) -> Path:
    return Path(records) / f"{cell.name}.json"


def cell_config(cell: Replicate, train: dict):
    """The ``FinetuneConfig`` a cell trains with: the study's ``train`` settings, the cell's steps and
    checkpoint interval, seed ``train.seed + run``."""
    from lavaman_rl.train.affordance import FinetuneConfig

    return FinetuneConfig(**{**train, "steps": cell.steps, "save_every": cell.save_every,
                             "seed": int(train.get("seed", 0)) + cell.run})


def read_record(records: str | os.PathLike, cell: Replicate, train: dict | None = None,
                model: dict | None = None) -> dict | None:
    """The cell's record, None when it has none; a record of another cell, of other backbone weights
    than ``cell.init`` names now or (when given) of other fine-tuning settings ``train`` or backbone
    settings ``model`` than the study's now is an error."""
    return read_checked_record(record_path(records, cell), cell, train, model)


def read_checked_record(path: Path, cell, train: dict | None = None, model: dict | None = None) -> dict | None:
    """The record at ``path`` of a fine-tuning study's ``cell`` (a dataclass with ``init``, ``run``,
    ``steps`` and ``save_every``), checked against the cell, its weights and (when given) the settings;
    None when absent."""
    return read_record_as(path, cell, {"train": None if train is None else asdict(cell_config(cell, train)),
                                       "model": model})


def read_record_as(path: Path, cell, settings: dict[str, dict | None]) -> dict | None:
    """The record at ``path`` of any study's ``cell`` (a dataclass with ``init``), checked against the
    cell, the SHA-256 of its weights and every ``settings`` entry that is not None (``{record key:
    expected dict}``); None when absent. A mismatch is an error naming the difference."""
    rec = read_json(path, "cell record", missing=None)
    if rec is None:
        return None
    if rec["cell"] != asdict(cell):
        raise ValueError(f"{path}: recorded for {rec['cell']}, the study now asks for {asdict(cell)}; move the old "
                         f"records away or restore the configuration")
    for name, want in settings.items():
        want = None if want is None else json.loads(json.dumps(want))
        if want is not None and rec[name] != want:
            diff = {k: (rec[name].get(k), v) for k, v in want.items() if rec[name].get(k) != v}
            raise ValueError(f"{path}: recorded with other {name} settings (recorded, now): {diff}; move the old "
                             f"records away or restore the configuration")
    if rec["init_sha256"] != weights_sha256(cell.init):
        raise ValueError(f"{path}: measured backbone weights with SHA-256 {rec['init_sha256']}, but {cell.init!r} now "
                         f"holds other weights; that record is superseded (move it away to re-run the cell)")
    return rec


def val_scores(ckpts: list[Path], tasks: list[str], n_val: int, mode: str | None, cache: Path,
               progress: bool = False) -> dict[str, dict[str, float]]:
    """``{checkpoint: {task: val score}}`` on the first ``n_val`` val seeds of each task, resumed from
    ``cache`` (a JSON file rewritten after every checkpoint: a crash loses one checkpoint's work)."""
    from lavaman_rl.evaluate.tabletop import evaluate_checkpoint

    val = read_json(cache, "val scores", missing={})
    for c in ckpts:
        have = val.get(c.name, {})
        missing = [t for t in tasks if have.get(t, {}).get("n_episodes") != n_val]
        if missing:
            res = evaluate_checkpoint(c, missing, "val", n_val, mode=mode, method=f"val:{c.name}", progress=progress)
            val[c.name] = {**have, **{t: {"score": res[t]["score"], "n_episodes": res[t]["n_episodes"]} for t in missing}}
            write_json(val, cache)
    return {c.name: {t: val[c.name][t]["score"] for t in tasks} for c in ckpts}


def best_checkpoint(ckpts: list[Path], val: dict[str, dict[str, float]]) -> Path:
    """The checkpoint with the best val score averaged over its tasks, the latest on ties."""
    return max(ckpts, key=lambda c: (sum(val[c.name].values()) / len(val[c.name]), int(c.name[5:])))


def run_replicate(cell: Replicate, records: str | os.PathLike, work: str | os.PathLike, demos_root: str | os.PathLike,
                  train: dict, model: dict, n_val: int, n_test: int, mode: str | None = None, threads: int = 1,
                  progress: bool = False) -> dict:
    """Train (or reuse the shared training of) ``cell``, select on val, test once, write its record.
    A cell with a record is not run again. Returns the record."""
    import torch

    from lavaman_rl.evaluate.tabletop import evaluate_policy
    from lavaman_rl.modules.heads.affordance import load_affordance
    from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
    from lavaman_rl.data.affordance_samples import AffordanceDemos
    from lavaman_rl.train.affordance import build_model, finetune

    if (rec := read_record(records, cell, train, model)) is not None:
        return rec
    set_threads(int(threads))
    store = DemoStore(Path(demos_root) / cell.demo_task)
    need = cell.first_episode + cell.n_demos
    if len(store) < need:
        raise ValueError(f"{cell.name}: {store.root} holds {len(store)} episodes; run {cell.run} needs episodes "
                         f"{cell.first_episode}…{need - 1}")
    metas = store.metas()[cell.first_episode:need]
    cfg = cell_config(cell, train)
    train_dir, cell_dir = Path(work) / cell.training, Path(work) / cell.name
    cell_dir.mkdir(parents=True, exist_ok=True)
    wall = {}
    t = time.time()
    net = build_model(cell.init, model["preset"], model.get("text_encoder", "minilm"), tuple(model["image_size"]),
                      freeze_backbone=cfg.freeze_backbone, model_overrides=model.get("overrides"),
                      **cfg.head_options())
    data = AffordanceDemos([store], max_episodes=cell.n_demos, first_episode=cell.first_episode)
    finetune(net, data, cfg, train_dir, progress=progress, desc=f"finetune {cell.training}")
    wall["train_s"] = time.time() - t  # ~0 when the training was another cell's
    ckpts = list_checkpoints(train_dir / "checkpoints")
    if not ckpts or int(ckpts[-1].name[5:]) < cell.steps:
        raise RuntimeError(f"{cell.name}: {train_dir} has no checkpoint at step {cell.steps}")
    t = time.time()
    val = val_scores(ckpts, [cell.task], n_val, mode, cell_dir / "val_scores.json", progress)
    wall["val_s"] = time.time() - t
    best = best_checkpoint(ckpts, val)
    t = time.time()
    episodes = cell_dir / "episodes.jsonl"
    episodes.unlink(missing_ok=True)
    res = evaluate_policy(AffordancePolicy(load_affordance(best)), [cell.task], "test", n_test, mode=mode,
                          method=cell.name, progress=progress, episodes_path=episodes)
    wall["test_s"] = time.time() - t
    rows = [json.loads(ln) for ln in episodes.read_text().splitlines() if ln.strip()]
    rec = {
        "version": RECORD_VERSION,
        "cell": asdict(cell),
        "init_sha256": weights_sha256(cell.init),
        "train": asdict(cfg),
        "model": dict(model),
        "mode": mode,
        "demos": {"store_task": cell.demo_task, "episodes": [cell.first_episode, need - 1],
                  "seeds": [int(m["seed"]) for m in metas], "fingerprint": store.fingerprint(cell.n_demos, first=cell.first_episode)},
        "val": {"n_episodes": n_val, "scores": {k: v[cell.task] for k, v in sorted(val.items())}},
        "checkpoint": best.name,
        "test": {"score": res[cell.task]["score"], "success_rate": res[cell.task]["success_rate"],
                 "unbuildable_seeds": res[cell.task].get("unbuildable_seeds", []),
                 "episodes": [{"seed": int(r["seed"]), "total_reward": float(r["total_reward"]),
                               "success": bool(r["success"])} for r in rows]},
        "machine": {**machine_info(), "threads": int(threads),
                    "precision": "bf16" if autocast_dtype(cfg.amp, torch.device("cpu")) else "fp32"},
        "wall_s": wall,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    write_json(rec, record_path(records, cell))
    return rec


def select_cells(cells: list, patterns) -> list:
    """The cells whose ``name`` matches one of the ``fnmatch`` ``patterns`` (all of them when None or empty)."""
    if not patterns:
        return list(cells)
    return [c for c in cells if any(fnmatch.fnmatch(c.name, p) for p in patterns)]


def study_settings(cfg) -> dict:
    """``{"train", "model"}`` of a study's Hydra config: the fine-tuning and backbone settings every
    record must have been measured with (``read_record``'s check)."""
    from omegaconf import OmegaConf

    return {"train": OmegaConf.to_container(cfg.train), "model": OmegaConf.to_container(cfg.model)}


def study_status(cells: list, recs: dict, group) -> dict:
    """``{done, left, wall_s_done, estimate_s_left, rows}`` of any study's ``cells`` given their records
    (``{cell: record or None}``; a record's ``wall_s`` is seconds or ``{stage: seconds}``): a left cell's
    estimate is the mean wall time of the done cells of its ``group(cell)``, else of all done cells
    (None before any is done)."""
    cost = {c: (sum(r["wall_s"].values()) if isinstance(r["wall_s"], dict) else float(r["wall_s"]))
            for c, r in recs.items() if r is not None}
    by_group: dict = {}
    for c, v in cost.items():
        by_group.setdefault(group(c), []).append(v)
    overall = float(np.mean(list(cost.values()))) if cost else None
    rows, left_s = [], 0.0
    for c in cells:
        if c in cost:
            m = recs[c]["machine"]
            rows.append({"cell": c.name, "done": True, "wall_s": cost[c], "machine": f"{m['cpu']} {m['precision']}"})
        else:
            same = by_group.get(group(c))
            est = float(np.mean(same)) if same else overall
            left_s += est or 0.0
            rows.append({"cell": c.name, "done": False, "estimate_s": est})
    return {"done": len(cost), "left": len(cells) - len(cost), "wall_s_done": float(sum(cost.values())),
            "estimate_s_left": left_s if overall is not None else None, "rows": rows}


def run_group(group: list[Replicate], kwargs: dict) -> list[dict]:
    """``run_replicate(cell, **kwargs)`` for cells that share one fine-tuning, in order (the first trains,
    the others reuse its checkpoints): one task of a process pool (``lavaman_rl.data.executors.run_tasks``)."""
    return [run_replicate(c, **kwargs) for c in group]


def run_replicates(todo: list[Replicate], records: str | os.PathLike, work: str | os.PathLike,
                   demos_root: str | os.PathLike, train: dict, model: dict, n_val: int, n_test: int,
                   mode: str | None = None, threads: int = 1, workers: int = 1, on_result=None) -> None:
    """Every cell of ``todo`` (cells without a record): first the oracle demonstrations their runs need
    (``demos_root/<demo task>``, collected or extended), then one pool task per shared fine-tuning
    (``run_group``), ``workers`` at a time; ``on_result(cells, records)`` after each group lands."""
    from lavaman_rl.data.collect import collect_oracle_demos
    from lavaman_rl.data.executors import Executor, run_tasks

    for task in dict.fromkeys(c.demo_task for c in todo):
        n = max(c.first_episode + c.n_demos for c in todo if c.demo_task == task)
        collect_oracle_demos(task, "train", n, Path(demos_root) / task, mode=mode)
    groups: dict[str, list] = {}
    for c in todo:
        groups.setdefault(c.training, []).append(c)
    kw = dict(records=str(records), work=str(work), demos_root=str(demos_root), train=train, model=model,
              n_val=int(n_val), n_test=int(n_test), mode=mode, threads=int(threads))
    jobs = [(g, kw) for g in groups.values()]

    def landed(i: int, recs: list[dict]) -> None:
        if on_result is not None:
            on_result(jobs[i][0], recs)

    run_tasks(run_group, jobs, Executor(workers=max(int(workers), 1)), desc="cell groups", on_result=landed)


def scores(recs: dict[tuple[str, int], dict], tasks: list[str], runs: list[int]) -> np.ndarray:
    """Episode scores ``[R, T, E]`` (total reward × 100) from ``{(task, run): record}``; every cell must
    hold the same number of test episodes, on the same seeds for every run."""
    out = []
    for r in runs:
        row = []
        for t in tasks:
            eps = recs[t, r]["test"]["episodes"]
            row.append([100.0 * e["total_reward"] for e in eps])
        out.append(row)
    lens = {len(e) for row in out for e in row}
    if len(lens) != 1:
        raise ValueError(f"records hold different numbers of test episodes per cell: {sorted(lens)}")
    return np.asarray(out, dtype=np.float64)


def paired_runs(recs_a: dict, recs_b: dict, tasks: list[str]) -> list[int]:
    """Runs recorded for every task in both ``recs_a`` and ``recs_b`` whose test seeds agree
    (the runs two backbones can be compared on, paired)."""
    runs = sorted({r for (_, r) in recs_a} & {r for (_, r) in recs_b})
    keep = []
    for r in runs:
        if all((t, r) in recs_a and (t, r) in recs_b for t in tasks):
            for t in tasks:
                sa = [e["seed"] for e in recs_a[t, r]["test"]["episodes"]]
                sb = [e["seed"] for e in recs_b[t, r]["test"]["episodes"]]
                if sa != sb:
                    raise ValueError(f"run {r}, {t}: the two backbones were tested on different seeds")
                if recs_a[t, r]["demos"]["seeds"] != recs_b[t, r]["demos"]["seeds"]:
                    raise ValueError(f"run {r}, {t}: the two backbones trained on different demonstrations")
            keep.append(r)
    return keep

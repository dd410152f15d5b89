"""The data-efficiency study: score against the number of demonstrations, per backbone (paper Table 1's
"No pre-training" vs "LaVA-Man" rows, at several demo counts).

A *cell* is one (demo count, backbone, task): the affordance model is fine-tuned on the first
``n_demos`` oracle episodes of the task, the checkpoint is chosen on val seeds, and the test seeds
are read once. Every cell lives in ``root/<n>demos/<backbone>/<task>/`` (the layout of
``finetune_and_evaluate``), so an interrupted study resumes cell by cell and inside a cell.

``aggregate(root, ...)`` reads the finished cells and returns the study's results: per cell the test
score with its 95 % bootstrap interval over episodes, the chosen checkpoint and its val score, the
final training loss and the score on the training scenes (memorisation); per (demo count, backbone)
the average over tasks with an interval (episodes resampled within each task); per demo count the
lift of every backbone over ``scratch`` with an interval of the difference.

Cells whose fine-tuning would be the same run share it (``shared_trainings``): same demo count,
backbone, init and schedule, and demonstrations with the same ``DemoStore.fingerprint`` (CLIPort's
unseen-object tasks train on the seen objects' demonstrations, so ``packing-objects-inter-seq`` and
``packing-objects-seq`` do). The follower copies the leader's checkpoints and chooses and tests its
own. Every cell records what it trained on in ``demos.json`` (fingerprint, seeds, ``trained_in``).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lavaman_rl.atomic import read_json, save_figure
from lavaman_rl.core.checkpoint import list_checkpoints
from lavaman_rl.core.metrics_log import read_metrics
from lavaman_rl.data.demos import DemoStore
from lavaman_rl.evaluate.tables import average_interval, bootstrap_interval, format_score, lift, write_json, write_results
from lavaman_rl.evaluate.tabletop import split_episode_scores
from lavaman_rl.threads import set_threads

__all__ = ["Cell", "cell_dir", "shared_trainings", "training_groups", "run_group", "run_cell", "read_cell", "aggregate", "merge", "check_targets", "markdown", "plot"]

BASELINE = "scratch"  # the backbone every lift is measured against


@dataclass(frozen=True)
class Cell:
    """One fine-tuning run of the study."""

    n_demos: int
    backbone: str  # column name, e.g. "pretrained", "scratch"
    task: str
    init: str | None  # shipped name or save_lavaman directory; None = random init
    steps: int
    save_every: int


def cell_dir(root: str | os.PathLike, n_demos: int, backbone: str, task: str) -> Path:
    return Path(root) / f"{n_demos}demos" / backbone / task


def _cell_demos(out: Path) -> dict:
    """A cell's ``demos.json`` (what it trained on), ``{}`` for cells that ran before it was written."""
    return read_json(out / "demos.json", "cell demonstrations", missing={})


def _training_finished(root, cell: Cell) -> bool:
    ckpts = list_checkpoints(cell_dir(root, cell.n_demos, cell.backbone, cell.task) / "checkpoints")
    return bool(ckpts) and int(ckpts[-1].name[5:]) >= cell.steps


def shared_trainings(cells: list[Cell], grid: list[Cell], root, demos_root) -> dict[Cell, Cell]:
    """``{follower: leader}`` for the ``cells`` to run whose fine-tuning is another cell's: same demo
    count, backbone, init and schedule, and the same fingerprint of the first ``n_demos`` episodes.
    The leader is a ``grid`` cell that finished training on those demonstrations (its ``demos.json``
    says so), else the group's first cell in ``cells``."""
    prints: dict[tuple[str, int], str] = {}

    def fingerprint(c: Cell) -> str:
        if (c.task, c.n_demos) not in prints:
            prints[c.task, c.n_demos] = DemoStore(Path(demos_root) / c.task).fingerprint(c.n_demos)
        return prints[c.task, c.n_demos]

    def recorded(c: Cell) -> str | None:
        return _cell_demos(cell_dir(root, c.n_demos, c.backbone, c.task)).get("fingerprint")

    groups: dict[tuple, list[Cell]] = {}
    for c in dict.fromkeys([*cells, *grid]):
        groups.setdefault((c.n_demos, c.backbone, c.init, c.steps, c.save_every), []).append(c)
    lead: dict[Cell, Cell] = {}
    for group in groups.values():
        to_run = [c for c in group if c in cells]
        if len(group) < 2 or not to_run:
            continue
        finished: dict[str, Cell] = {}  # fingerprint -> a cell that trained on it
        for c in group:
            if c not in cells and (fp := recorded(c)) and _training_finished(root, c):
                finished.setdefault(fp, c)
        same: dict[str, list[Cell]] = {}
        for c in to_run:
            same.setdefault(fingerprint(c), []).append(c)
        for fp, run in same.items():
            leader = finished.get(fp, run[0])
            lead.update({c: leader for c in run if c != leader})
    return lead


def _copy_training(src: Path, dst: Path) -> bool:
    """The leader's checkpoints (hard links where the file system allows) and metrics into ``dst``;
    False (nothing copied) when ``dst`` holds checkpoints of its own."""
    if list_checkpoints(dst / "checkpoints"):
        return False
    dst.mkdir(parents=True, exist_ok=True)
    tmp = dst / ".checkpoints_tmp"
    shutil.rmtree(tmp, ignore_errors=True)

    def link(a, b):
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    shutil.copytree(src / "checkpoints", tmp, copy_function=link)
    shutil.copy2(src / "metrics.jsonl", dst / "metrics.jsonl")
    os.replace(tmp, dst / "checkpoints")
    return True


def run_cell(cell: Cell, root: str, demos_root: str, train: dict, model: dict, n_val: int, n_test: int,
             n_train_scenes: int, mode: str | None, threads: int = 1, progress: bool = False,
             leader: Cell | None = None) -> dict:
    """Fine-tune and evaluate one cell (resuming), then score the chosen checkpoint on the scenes of its
    first ``min(n_demos, n_train_scenes)`` demonstrations (their seeds; ``train_scenes.json``).
    ``leader``: a cell that finished the same fine-tuning (``shared_trainings``); its checkpoints are
    copied instead of training. Returns ``read_cell``."""
    from lavaman_rl.evaluate.tabletop import evaluate_checkpoint
    from lavaman_rl.train.finetune_eval import finetune_and_evaluate
    from lavaman_rl.train.affordance import FinetuneConfig

    set_threads(int(threads))
    out = cell_dir(root, cell.n_demos, cell.backbone, cell.task)
    store = DemoStore(Path(demos_root) / cell.task)
    if len(store) < cell.n_demos:
        raise ValueError(f"{cell}: {Path(demos_root) / cell.task} holds {len(store)} episodes, need {cell.n_demos}")
    metas = store.metas()[:cell.n_demos]
    record = {"store": str(store.root), "n_episodes": cell.n_demos, "fingerprint": store.fingerprint(cell.n_demos),
              "seeds": [m.get("seed") for m in metas]}
    prev = _cell_demos(out)
    if leader is not None and _copy_training(cell_dir(root, leader.n_demos, leader.backbone, leader.task), out):
        record["trained_in"] = leader.task
    elif prev.get("fingerprint") == record["fingerprint"] and "trained_in" in prev:
        record["trained_in"] = prev["trained_in"]  # a resumed follower
    write_json(record, out / "demos.json")
    cfg = FinetuneConfig(**{**train, "steps": cell.steps, "save_every": cell.save_every})
    res = finetune_and_evaluate(
        cell.backbone, [cell.task], [store], out, cfg, init=cell.init, preset=model["preset"],
        text_encoder=model.get("text_encoder", "minilm"), image_size=tuple(model["image_size"]),
        model_overrides=model.get("overrides"), n_val=n_val, n_test=n_test, select_on_val=True, mode=mode,
        rrd_path=None, max_episodes=cell.n_demos, progress=progress,
    )
    n_train = min(cell.n_demos, n_train_scenes)
    path = out / "train_scenes.json"
    old = read_json(path, "training-scene results", missing={})
    if n_train > 0 and (old.get("checkpoint") != res["checkpoint"] or "seeds" not in old
                        or old.get(cell.task, {}).get("n_episodes") != n_train):
        seeds = [int(m["seed"]) for m in metas[:n_train]]
        ts = evaluate_checkpoint(out / "checkpoints" / res["checkpoint"], [cell.task], "train", n_train,
                                 mode=mode, method=f"{cell.backbone}:train", progress=progress, seeds=seeds)
        ts["checkpoint"], ts["seeds"] = res["checkpoint"], seeds
        write_json(ts, path)
    return read_cell(root, cell.n_demos, cell.backbone, cell.task)


def training_groups(cells: list[Cell], lead: dict[Cell, Cell]) -> list[list[tuple[Cell, Cell | None]]]:
    """``cells`` as groups that share one fine-tuning, each ``[(cell, leader), ...]`` in run order: a cell
    that trains (or whose leader finished before, outside ``cells``) first, then the cells that copy
    its checkpoints (``lead``, from :func:`shared_trainings`). One group is one pool task."""
    groups = []
    for c in cells:
        if lead.get(c) not in cells:
            groups.append([(c, lead.get(c))] + [(g, c) for g in cells if lead.get(g) == c])
    return groups


def run_group(group: list[tuple[Cell, Cell | None]], kwargs: dict) -> list[dict]:
    """``run_cell(cell, leader=leader, **kwargs)`` for every ``(cell, leader)`` of a group, in order."""
    return [run_cell(c, **kwargs, leader=leader) for c, leader in group]


def read_cell(root: str | os.PathLike, n_demos: int, backbone: str, task: str) -> dict | None:
    """A finished cell's row (None when its ``results.json`` is missing):
    ``{n_demos, backbone, task, score, score_interval, success_rate, n_episodes, checkpoint,
    val_score, final_loss, train_scenes_score, trained_in, episode_scores}`` (``trained_in``: the task whose
    cell's fine-tuning this one reused, else None)."""
    out = cell_dir(root, n_demos, backbone, task)
    res_path = out / "results.json"
    if not res_path.is_file():
        return None
    res = read_json(res_path, "cell results")
    if task not in res:
        raise ValueError(f"{res_path}: no entry for task {task!r}")
    t = res[task]
    val = read_json(out / "val.json", "val results", missing={})
    ckpt = res.get("checkpoint")
    metrics = read_metrics(out)
    ts = read_json(out / "train_scenes.json", "training-scene results", missing={})
    demos = _cell_demos(out)
    scores = split_episode_scores(out, task)
    if len(scores) != t["n_episodes"]:
        raise ValueError(f"{out}/episodes.jsonl: {len(scores)} test episodes for {task}, results.json says "
                         f"{t['n_episodes']}")
    return {
        "n_demos": n_demos, "backbone": backbone, "task": task,
        "score": t["score"], "score_interval": t.get("score_interval") or list(bootstrap_interval(scores)),
        "success_rate": t["success_rate"], "n_episodes": t["n_episodes"], "checkpoint": ckpt,
        "val_score": val.get(ckpt, {}).get("average", {}).get("score"),
        "n_val": val.get(ckpt, {}).get(task, {}).get("n_episodes"),
        "final_loss": metrics[-1]["loss"] if metrics else None,
        "train_scenes_score": ts.get(task, {}).get("score") if ts.get("checkpoint") == ckpt and "seeds" in ts else None,
        "trained_in": demos.get("trained_in"),
        "episode_scores": scores,
    }


def aggregate(rows: list[dict], tasks: list[str]) -> dict:
    """Study results from cell rows (``read_cell``): ``{"cells": [...], "average": {n: {backbone:
    {score, score_interval, n_tasks}}}, "lift": {n: {backbone: {task or "average": {delta,
    delta_interval}}}}}``. An average (and a lift on it) exists only where every task has a cell."""
    by = {(r["n_demos"], r["backbone"], r["task"]): r for r in rows}
    ns = sorted({r["n_demos"] for r in rows})
    backbones = list(dict.fromkeys(r["backbone"] for r in rows))
    average: dict = {}
    lifts: dict = {}
    for n in ns:
        for b in backbones:
            cells = [by.get((n, b, t)) for t in tasks]
            if all(cells):
                average.setdefault(str(n), {})[b] = {
                    "score": float(np.mean([c["score"] for c in cells])),
                    "score_interval": list(average_interval([c["episode_scores"] for c in cells])),
                    "n_tasks": len(tasks),
                }
            if b == BASELINE:
                continue
            for name, pair_tasks in [(t, [t]) for t in tasks] + [("average", tasks)]:
                mine = [by.get((n, b, t)) for t in pair_tasks]
                base = [by.get((n, BASELINE, t)) for t in pair_tasks]
                if not (all(mine) and all(base)):
                    continue
                lifts.setdefault(str(n), {}).setdefault(b, {})[name] = lift(
                    [c["episode_scores"] for c in mine], [c["episode_scores"] for c in base])
    cells = [{k: v for k, v in r.items() if k != "episode_scores"} for r in rows]
    return {"tasks": tasks, "cells": cells, "average": average, "lift": lifts}


def merge(sources: dict[str, dict]) -> dict:
    """One study from the results of several (``label -> results.json`` contents, earlier first): the
    union of their cells, a later source's cell replacing an earlier one's, each cell tagged with its
    ``source``. Results keep no episode scores, so averages and lifts are not recomputed: one is kept
    where every cell it was computed from is still that source's (an average mixing two sources has no
    interval and is left out). Raises ValueError when the sources' task lists differ."""
    if not sources:
        raise ValueError("merge: no sources")
    tasks = next(iter(sources.values()))["tasks"]
    for label, res in sources.items():
        if res["tasks"] != tasks:
            raise ValueError(f"merge: {label} has tasks {res['tasks']}, the first source {tasks}")
    cells: dict = {}
    for label, res in sources.items():
        for c in res["cells"]:
            cells[(c["n_demos"], c["backbone"], c["task"])] = {**c, "source": label}

    def all_from(label: str, keys: list) -> bool:
        return all(k in cells and cells[k]["source"] == label for k in keys)

    average: dict = {}
    lifts: dict = {}
    for label, res in sources.items():
        for n, per in res["average"].items():
            for b, a in per.items():
                if all_from(label, [(int(n), b, t) for t in tasks]):
                    average.setdefault(n, {})[b] = a
        for n, per in res["lift"].items():
            for b, by_name in per.items():
                for name, d in by_name.items():
                    keys = [(int(n), x, t) for x in (b, BASELINE) for t in (tasks if name == "average" else [name])]
                    if all_from(label, keys):
                        lifts.setdefault(n, {}).setdefault(b, {})[name] = d
    backbones = list(dict.fromkeys(k[1] for k in cells))
    order = sorted(cells, key=lambda k: (k[0], backbones.index(k[1]), tasks.index(k[2])))
    return {"tasks": tasks, "cells": [cells[k] for k in order], "average": average, "lift": lifts,
            "sources": list(sources)}


@dataclass
class Target:
    name: str
    met: bool | None  # None: the cells it needs are missing
    measured: str = ""


def check_targets(res: dict, pretrained: str = "pretrained", anchor_task: str = "put-block-in-bowl") -> list[dict]:
    """The study's targets, each met / not met / not measured, with the measured figures."""
    cells = {(c["n_demos"], c["backbone"], c["task"]): c for c in res["cells"]}
    out: list[Target] = []
    avg = res["average"]
    a10 = avg.get("10", {})
    if pretrained in a10 and BASELINE in a10:
        p, s = a10[pretrained], a10[BASELINE]
        gap = p["score"] - s["score"]
        separate = p["score_interval"][0] > s["score_interval"][1]
        out.append(Target("10 demos: pretrained ≥ scratch + 15 on the average, intervals apart",
                          gap >= 15 and separate, f"{p['score']:.1f} vs {s['score']:.1f} (gap {gap:+.1f}; "
                          f"intervals {'apart' if separate else 'overlap'})"))
    else:
        out.append(Target("10 demos: pretrained ≥ scratch + 15 on the average, intervals apart", None))
    for n, goal in ((10, 60.0), (100, 90.0)):
        c = cells.get((n, pretrained, anchor_task))
        out.append(Target(f"{anchor_task}, {n} demos: pretrained ≥ {goal:.0f}", None if c is None else c["score"] >= goal,
                          "" if c is None else f"{c['score']:.1f}"))
    ones = [(cells.get((1, pretrained, t)), cells.get((1, BASELINE, t))) for t in res["tasks"]]
    if all(p and s for p, s in ones):
        out.append(Target("1 demo: pretrained above scratch on every task", all(p["score"] > s["score"] for p, s in ones),
                          ", ".join(f"{p['task']} {p['score']:.1f} vs {s['score']:.1f}" for p, s in ones)))
    else:
        out.append(Target("1 demo: pretrained above scratch on every task", None))
    return [asdict(t) for t in out]


def markdown(res: dict) -> str:
    """Score tables (one per demo count: backbones × tasks + average, with 95 % intervals), the lift over
    scratch, a memorisation table (train-scene score, final loss, val score, checkpoint) and the targets."""
    tasks = res["tasks"]
    cells = {(c["n_demos"], c["backbone"], c["task"]): c for c in res["cells"]}
    ns = sorted({c["n_demos"] for c in res["cells"]})
    backbones = list(dict.fromkeys(c["backbone"] for c in res["cells"]))
    lines = []
    for n in ns:
        lines += [f"### {n} demonstration{'s' if n != 1 else ''} per task (test score, 95 % interval)", "",
                  "| backbone | " + " | ".join(tasks) + " | average |", "|---" * (len(tasks) + 2) + "|"]
        for b in backbones:
            row = [(format_score(c["score"], c["score_interval"]) + f" (n={c['n_episodes']})") if (c := cells.get((n, b, t)))
                   else "—" for t in tasks]
            a = res["average"].get(str(n), {}).get(b)
            row.append(format_score(a["score"], a["score_interval"]) if a else "—")
            lines.append(f"| {b} | " + " | ".join(row) + " |")
        for b, per in res["lift"].get(str(n), {}).items():
            row = [format_score(per[t]["delta"], per[t]["delta_interval"]) if t in per else "—" for t in tasks + ["average"]]
            lines.append(f"| lift {b} − {BASELINE} | " + " | ".join(row) + " |")
        lines.append("")
    merged = any("source" in c for c in res["cells"])  # merged results name the source of every cell
    lines += ["### Memorisation and checkpoint choice", "",
              "| demos | backbone | task | test | training scenes | final loss | val (n) | checkpoint |"
              + (" source |" if merged else ""), "|---" * (9 if merged else 8) + "|"]
    for c in res["cells"]:
        ts = "—" if c["train_scenes_score"] is None else f"{c['train_scenes_score']:.1f}"
        fl = "—" if c["final_loss"] is None else f"{c['final_loss']:.2f}"
        val = "—" if c["val_score"] is None else f"{c['val_score']:.1f} ({c['n_val']})"
        lines.append(f"| {c['n_demos']} | {c['backbone']} | {c['task']} | {c['score']:.1f} | {ts} | {fl} | {val} | "
                     f"{c['checkpoint']} |" + (f" {c.get('source', '—')} |" if merged else ""))
    lines += ["", "### Targets", "", "| target | met | measured |", "|---|---|---|"]
    for t in res.get("targets", []):
        met = "not measured" if t["met"] is None else ("yes" if t["met"] else "no")
        lines.append(f"| {t['name']} | {met} | {t['measured']} |")
    return "\n".join(lines) + "\n"


def plot(res: dict, path: str | os.PathLike) -> None:
    """Score against demonstrations (log axis), one panel per task plus the average, one line per
    backbone, 95 % intervals as error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = res["tasks"]
    panels = tasks + ["average"]
    backbones = list(dict.fromkeys(c["backbone"] for c in res["cells"]))
    ns = sorted({c["n_demos"] for c in res["cells"]})
    fig, axes = plt.subplots(1, len(panels), figsize=(3.2 * len(panels), 3.2), sharey=True, squeeze=False)
    for ax, name in zip(axes[0], panels):
        for j, b in enumerate(backbones):
            if name == "average":
                pts = sorted((int(n), v[b]) for n, v in res["average"].items() if b in v)
            else:
                pts = sorted((c["n_demos"], c) for c in res["cells"] if c["backbone"] == b and c["task"] == name)
            if not pts:
                continue
            x = np.array([p[0] for p in pts], dtype=float) * (1.0 + 0.06 * (j - (len(backbones) - 1) / 2))
            y = np.array([p[1]["score"] for p in pts])
            lo = y - np.array([p[1]["score_interval"][0] for p in pts])
            hi = np.array([p[1]["score_interval"][1] for p in pts]) - y
            ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, label=b)
        ax.set_xscale("log")
        ax.set_xlim(min(ns) / 1.6, max(ns) * 1.6)
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.minorticks_off()
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("demonstrations")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("test score (95 % interval)")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)


def write_outputs(res: dict, out: str | os.PathLike) -> None:
    """``results.json``, ``table.md`` and (when a cell has finished) ``data_efficiency.png`` under ``out``."""
    write_results(out, res, markdown(res))
    if res["cells"]:
        plot(res, Path(out) / "data_efficiency.png")


__all__ += ["write_outputs", "BASELINE"]

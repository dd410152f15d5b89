"""The lift of pretraining over scratch as a replicated, paired study (``recipes/lift_study.py``).

Cells are ``Replicate``\\ s (backbone × task × run at one demonstration budget) whose records are
committed; everything here reads only those records:

- ``cells(cfg)``: the study's cells in run order (run, then task, then backbone: the first runs are
  complete, paired, before later ones start);
- ``status(cells, records)``: cells done and left, with the measured wall time and the estimate for
  the rest;
- ``summarise(cells, records, ...)``: per backbone the mean and IQM over tasks with 95 % intervals,
  per backbone against the baseline the paired difference and P(improvement)
  (``lavaman_rl.evaluate.study_stats``), the targets; ``markdown`` and ``plot`` render it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lavaman_rl.atomic import save_figure
from lavaman_rl.evaluate import study_stats
from lavaman_rl.evaluate.tables import format_score
from lavaman_rl.studies.replicates import Replicate, paired_runs, read_record, scores, study_status

__all__ = ["cells", "records_of", "status", "status_lines", "summarise", "summarise_records", "markdown", "plot", "TARGETS"]

# issue targets at 10 demonstrations: lift >= 15 points, its interval above +5, P(improvement) >= 0.75, >= 3 runs
TARGETS = {"min_lift": 15.0, "min_lift_lower": 5.0, "min_p_improvement": 0.75, "min_runs": 3}


def cells(backbones: dict, tasks: list[str], demo_task: dict, runs: int, n_demos: int, steps: int,
          save_every: int) -> list[Replicate]:
    """The study's cells, run-major: every (task, backbone) of run 0, then of run 1, ..."""
    return [Replicate(name, init, task, demo_task.get(task, task), r, n_demos, steps, save_every)
            for r in range(runs) for task in tasks for name, init in backbones.items()]


def records_of(cells_: list[Replicate], records: str | os.PathLike, train: dict | None = None,
               model: dict | None = None) -> dict[str, dict[tuple[str, int], dict]]:
    """``{backbone: {(task, run): record}}`` of the cells that have one (``read_record``: with ``train`` /
    ``model``, a record of other settings is an error)."""
    out: dict[str, dict] = {}
    for c in cells_:
        if (rec := read_record(records, c, train, model)) is not None:
            out.setdefault(c.backbone, {})[c.task, c.run] = rec
    return out


def status(cells_: list[Replicate], records: str | os.PathLike, train: dict | None = None,
           model: dict | None = None) -> dict:
    """``replicates.study_status``: a left cell's estimate is the mean wall time of the done cells of its
    task (train + val + test; a cell whose training another one shares costs its val + test only), else
    of all done cells."""
    return study_status(cells_, {c: read_record(records, c, train, model) for c in cells_}, lambda c: c.task)


def status_lines(st: dict, workers: int, prefix: str = "") -> list[str]:
    """``status`` (of this study or of ``reproduce``) as printable lines: one per cell, then the totals."""
    lines = []
    for r in st["rows"]:
        if r["done"]:
            lines.append(f"done  {prefix}{r['cell']:<58} {r['wall_s'] / 60:6.1f} min  {r['machine']}")
        else:
            est = f"~{r['estimate_s'] / 60:.0f} min" if r["estimate_s"] else "no estimate yet"
            lines.append(f"left  {prefix}{r['cell']:<58} {est}")
    left = f"{st['estimate_s_left'] / 3600:.1f} h" if st["estimate_s_left"] is not None else "unknown"
    lines.append(f"{st['done']} done ({st['wall_s_done'] / 3600:.1f} h of wall time), {st['left']} left "
                 f"(estimate {left} of cell wall time; {workers} run at once)")
    return lines


def summarise(cells_: list[Replicate], records: str | os.PathLike, tasks: list[str], baseline: str = "scratch",
              reps: int = study_stats.REPS, train: dict | None = None, model: dict | None = None,
              compare: list | tuple = ()) -> dict:
    """Statistics of the finished runs: a backbone counts the runs it has for every task; a comparison
    with ``baseline`` (and each ``(a, b)`` of ``compare``) counts the runs both have (paired)."""
    recs = records_of(cells_, records, train, model)
    return summarise_records(recs, list(dict.fromkeys(c.backbone for c in cells_)), tasks, baseline, reps, compare)


def summarise_records(recs: dict[str, dict[tuple[str, int], dict]], backbones: list[str], tasks: list[str],
                      baseline: str = "scratch", reps: int = study_stats.REPS, compare: list | tuple = ()) -> dict:
    """``summarise`` of records already read: ``{backbone: {(task, run): record}}``, each record with
    ``test.episodes``, ``demos.seeds``, ``val.scores``, ``checkpoint`` and ``machine``. ``compare``:
    more ``(a, b)`` pairs whose paired difference ``a − b`` is reported under ``"differences"``
    (``"a-b"``) when both have runs."""
    out: dict = {"tasks": list(tasks), "baseline": baseline, "backbones": {}, "lift": {}}
    for b in backbones:
        mine = recs.get(b, {})
        runs = sorted(r for r in {r for (_, r) in mine} if all((t, r) in mine for t in tasks))
        if not runs:
            continue
        x = scores(mine, tasks, runs)
        out["backbones"][b] = {**study_stats.aggregate(x, reps), "runs": runs,
                               "per_run": x.mean(axis=2).tolist(),
                               "val_scores": [[mine[t, r]["val"]["scores"][mine[t, r]["checkpoint"]] for t in tasks]
                                              for r in runs],
                               "machines": sorted({f"{mine[t, r]['machine']['cpu']} ({mine[t, r]['machine']['precision']})"
                                                   for t in tasks for r in runs})}
    for b in backbones:
        if b == baseline or b not in out["backbones"] or baseline not in out["backbones"]:
            continue
        runs = paired_runs(recs[b], recs[baseline], tasks)
        if runs:
            diff = study_stats.paired_difference(scores(recs[b], tasks, runs), scores(recs[baseline], tasks, runs), reps)
            out["lift"][b] = {**diff, "runs": runs}
    for a, b in compare:
        if a in out["backbones"] and b in out["backbones"] and (runs := paired_runs(recs[a], recs[b], tasks)):
            diff = study_stats.paired_difference(scores(recs[a], tasks, runs), scores(recs[b], tasks, runs), reps)
            out.setdefault("differences", {})[f"{a}-{b}"] = {**diff, "of": a, "over": b, "runs": runs}
    out["targets"] = {b: {"lift": d["delta"] >= TARGETS["min_lift"],
                          "interval_above": d["delta_interval"][0] > TARGETS["min_lift_lower"],
                          "p_improvement": d["p_improvement"] >= TARGETS["min_p_improvement"],
                          "runs": len(d["runs"]) >= TARGETS["min_runs"]} for b, d in out["lift"].items()}
    return out


def markdown(res: dict, labels: dict[str, str] | None = None) -> str:
    """Per backbone: per-task mean [95 % interval], the average and the IQM; then each backbone's paired
    lift over the baseline and P(improvement)."""
    labels = labels or {}
    tasks = res["tasks"]
    lines = ["| backbone | runs | " + " | ".join(tasks) + " | mean | IQM |", "|---|---:|" + "---:|" * (len(tasks) + 2)]
    for b, a in res["backbones"].items():
        cells_ = [format_score(t["mean"], t["interval"]) for t in a["per_task"]]
        lines.append(f"| {labels.get(b, b)} | {len(a['runs'])} | " + " | ".join(cells_) +
                     f" | **{format_score(a['mean'], a['mean_interval'])}** | {format_score(a['iqm'], a['iqm_interval'])} |")
    pairs = [(b, res["baseline"], d) for b, d in res["lift"].items()]
    pairs += [(d["of"], d["over"], d) for d in res.get("differences", {}).values()]
    for a, b, d in pairs:
        cells_ = [_signed(t["delta"], t["interval"]) for t in d["per_task"]]
        p = d["p_improvement"]
        pi = d.get("p_improvement_interval")
        p_txt = f"P(improvement) {p:.2f}" + (f" [{pi[0]:.2f}, {pi[1]:.2f}]" if pi else "")
        lines.append(f"| {labels.get(a, a)} − {labels.get(b, b)} (paired) | {len(d['runs'])} | "
                     + " | ".join(cells_) + f" | **{_signed(d['delta'], d['delta_interval'])}** | {p_txt} |")
    return "\n".join(lines) + "\n"


def _signed(x: float, ci) -> str:
    return f"{x:+.1f} [{ci[0]:+.1f}, {ci[1]:+.1f}]"


def plot(res: dict, path: str | os.PathLike, labels: dict[str, str] | None = None) -> None:
    """PNG: per task, every run's test score (dots) and the backbone's mean with its interval (bar)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = labels or {}
    tasks = res["tasks"] + ["mean"]
    names = list(res["backbones"])
    fig, ax = plt.subplots(figsize=(2.0 * len(tasks) + 2, 4.2))
    width = 0.8 / max(len(names), 1)
    for i, b in enumerate(names):
        a = res["backbones"][b]
        xs = np.arange(len(tasks)) + i * width
        means = [t["mean"] for t in a["per_task"]] + [a["mean"]]
        cis = [t["interval"] for t in a["per_task"]] + [a["mean_interval"]]
        err = [[m - c[0] for m, c in zip(means, cis)], [c[1] - m for m, c in zip(means, cis)]]
        ax.bar(xs, means, width, yerr=err, capsize=2, alpha=0.6, label=f"{labels.get(b, b)} ({len(a['runs'])} runs)")
        per_run = np.asarray(a["per_run"])  # [R, T]
        for r in range(per_run.shape[0]):
            ax.plot(xs[:-1], per_run[r], "k.", ms=4)
            ax.plot(xs[-1], per_run[r].mean(), "k.", ms=4)
    ax.set_xticks(np.arange(len(tasks)) + 0.4 - width / 2)
    ax.set_xticklabels(tasks, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("test score (mean total reward × 100)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    ax.set_title("bars: mean with 95 % stratified run-episode bootstrap interval; dots: one run each", fontsize=8)
    fig.tight_layout()
    save_figure(fig, Path(path), dpi=110)

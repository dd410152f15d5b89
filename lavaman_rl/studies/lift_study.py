"""The lift of pretraining over scratch as a replicated, paired study (``recipes/lift_study.py``).

Cells are ``Replicate``\\ s (backbone × task × run at one demonstration budget) whose records are
committed; everything here reads only those records:

- ``cells(cfg)``: the study's cells in run order (run, then task, then backbone: the first runs are
  complete, paired, before later ones start);
- ``status(cells, records)``: cells done and left, with the measured wall time and the estimate for
  the rest;
- ``summarise(cells, records, ...)``: the summary shape of ``lavaman_rl.evaluate.results`` (per
  backbone the mean and IQM over tasks with 95 % intervals, each backbone's paired difference over
  the baseline with P(improvement)) and the targets; ``markdown`` and ``plot`` render it.
"""

from __future__ import annotations

import os

from lavaman_rl.evaluate import results, study_stats
from lavaman_rl.studies.replicates import Replicate, paired_runs, read_record, study_status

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
    """``summarise`` of records already read, ``{backbone: {(task, run): record}}`` (each with
    ``test.episodes``, ``demos.seeds``, ``val.scores``, ``checkpoint``, ``machine``): the summary of
    :func:`lavaman_rl.evaluate.results.summarise` (rows = backbones, runs = demonstration sets, total
    reward × 100), each row with its val scores at the chosen checkpoints and machines, the paired
    difference of each backbone over ``baseline`` and of each ``(a, b)`` of ``compare``, and the
    targets of each backbone's difference over the baseline. Runs compared must share test seeds and
    demonstrations (``replicates.paired_runs`` refuses them otherwise)."""
    entries = [(b, r, t, [100.0 * e["total_reward"] for e in rec["test"]["episodes"]])
               for b in backbones for (t, r), rec in recs.get(b, {}).items()]
    pairs = [(b, baseline) for b in backbones if b != baseline] + [tuple(p) for p in compare]
    for a, b in pairs:  # the seeds and demonstrations of the runs two rows share must agree
        if a in recs and b in recs:
            paired_runs(recs[a], recs[b], tasks)
    out = results.summarise(results.collect(entries, tasks), tasks, baseline, [tuple(p) for p in compare], reps)
    for b, row in out["rows"].items():
        mine = recs[b]
        row["val_scores"] = [[mine[t, r]["val"]["scores"][mine[t, r]["checkpoint"]] for t in tasks] for r in row["runs"]]
        row["machines"] = sorted({f"{mine[t, r]['machine']['cpu']} ({mine[t, r]['machine']['precision']})"
                                  for t in tasks for r in row["runs"]})
    out["targets"] = {d["of"]: {"lift": d["delta"] >= TARGETS["min_lift"],
                                "interval_above": d["interval"][0] > TARGETS["min_lift_lower"],
                                "p_improvement": d["p_improvement"] >= TARGETS["min_p_improvement"],
                                "runs": len(d["runs"]) >= TARGETS["min_runs"]}
                      for d in out["differences"].values() if d["over"] == baseline}
    return out


def markdown(res: dict, labels: dict[str, str] | None = None) -> str:
    """Per backbone: per-task mean [95 % interval] and the average; then each paired difference (each
    backbone over the baseline, then ``compare``) with P(improvement)."""
    return results.markdown(res, results.percent, labels=labels, average="mean")


def plot(res: dict, path: str | os.PathLike, labels: dict[str, str] | None = None) -> None:
    """PNG: per task, every run's test score (dots) and the backbone's mean with its interval (bar)."""
    results.plot_bars(res, path, "test score (mean total reward × 100)", labels=labels)

"""One results shape for the record-based studies: per-episode scores → summary → table and plot.

A study reads its committed records into **scores** (:func:`collect`): ``{row: {run: [task_0 episodes, task_1 episodes,
...]}}``, each task's episodes a 1-D array of per-episode scores on a 0–100 scale (success × 100,
total reward × 100, hit × 100). A *row* is what the table compares (a backbone, a method); a *run* is
one replicate (a seed, a demonstration set, a view × seed), named by a string or an int; episode e of
a task is the same scene in every run and row, so two rows are compared paired.

:func:`summarise` turns scores into the summary every study writes to ``results.json``::

    {"tasks": [...], "baseline": <row or None>,
     "rows": {row: {"runs": [...], "n_runs", "n_episodes": [per task], "mean", "interval", "iqm",
                    "iqm_interval", "per_task": {task: {"mean", "interval"}}, "per_run": [[per task]]}},
     "differences": {"<a>-<b>": {"of": a, "over": b, "runs": [...], "delta", "interval",
                                 "p_improvement", "p_improvement_interval",
                                 "per_task": {task: {"delta", "interval"}}}}}

The statistics are :mod:`lavaman_rl.evaluate.study_stats` (rliable, stratified run-episode
bootstrap). A row counts the runs it has for every task; a difference the runs both rows have. When
every task has the same number of episodes the row's mean is the mean over tasks (tasks as strata);
when they differ (e.g. grounding expressions per clutter level) it is the mean over all episodes.
:func:`markdown` and :func:`plot_bars` render any summary, the number format and column titles given
by the study.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Hashable, Iterable, Sequence
from pathlib import Path

import numpy as np

from lavaman_rl.evaluate import study_stats

__all__ = ["collect", "summarise", "markdown", "plot_bars", "percent", "fraction"]

Scores = dict[str, dict[Hashable, Sequence[Sequence[float]]]]


def collect(entries: Iterable[tuple[str, Hashable, str, Sequence[float]]], tasks: Sequence[str]) -> Scores:
    """Scores from ``(row, run, task, episode scores)`` entries (one per finished cell record), keeping
    the runs that have every task of ``tasks``; rows keep the order they first appear in."""
    found: dict[str, dict[Hashable, dict[str, Sequence[float]]]] = {}
    for row, run, task, episodes in entries:
        found.setdefault(row, {}).setdefault(run, {})[task] = episodes
    return {row: {run: [per[t] for t in tasks] for run, per in runs.items() if all(t in per for t in tasks)}
            for row, runs in found.items()}


def _stack(runs: dict, ids: list, n_tasks: int, row: str) -> list[np.ndarray]:
    """Per task, the episodes of the runs ``ids`` of ``row`` as ``[R, 1, E_t]``."""
    out = []
    for t in range(n_tasks):
        per = [np.asarray(runs[r][t], dtype=np.float64) for r in ids]
        if len({p.shape for p in per}) != 1 or per[0].ndim != 1 or per[0].size == 0:
            raise ValueError(f"row {row!r}: task {t} has episode arrays of shapes {sorted({p.shape for p in per})} "
                             f"across runs (expected one non-empty 1-D length)")
        out.append(np.stack(per)[:, None, :])
    return out


def _rectangular(per_task: list[np.ndarray]) -> bool:
    return len({x.shape[2] for x in per_task}) == 1


def _whole(per_task: list[np.ndarray]) -> np.ndarray:
    """``[R, T, E]`` when every task has E episodes (tasks are the bootstrap's strata), else every
    episode pooled, ``[R, 1, ΣE_t]``."""
    return np.concatenate(per_task, axis=1 if _rectangular(per_task) else 2)


def _task_intervals(res: dict, per_task: list[np.ndarray], reps: int) -> list[list[float]]:
    """Each task's interval: the whole's own per-task intervals, or (pooled) each task's taken alone."""
    if _rectangular(per_task):
        return [p["interval"] for p in res["per_task"]]
    return [study_stats.interval(x, lambda d: float(d.mean()), reps) for x in per_task]


def summarise(scores: Scores, tasks: Sequence[str], baseline: str | None = None,
              pairs: Sequence[tuple[str, str]] = (), reps: int = study_stats.REPS) -> dict:
    """The summary of ``scores`` (module docstring): every row with at least one run, the paired
    difference of each row against ``baseline`` and of each ``(a, b)`` of ``pairs``, where both ran."""
    tasks = list(tasks)
    out: dict = {"tasks": tasks, "baseline": baseline, "rows": {}, "differences": {}}
    stacked: dict[str, list[np.ndarray]] = {}  # row -> per task [R, 1, E_t], runs in the row's order
    for row, runs in scores.items():
        for r, per in runs.items():
            if len(per) != len(tasks):
                raise ValueError(f"row {row!r}: run {r!r} has {len(per)} tasks, expected {len(tasks)} ({tasks})")
        ids = sorted(runs)
        if not ids:
            continue
        per_task = _stack(runs, ids, len(tasks), row)
        stacked[row] = per_task
        agg = study_stats.aggregate(_whole(per_task), reps)
        intervals = _task_intervals(agg, per_task, reps)
        out["rows"][row] = {
            "runs": ids, "n_runs": len(ids), "n_episodes": [int(x.shape[2]) for x in per_task],
            "mean": agg["mean"], "interval": agg["mean_interval"], "iqm": agg["iqm"], "iqm_interval": agg["iqm_interval"],
            "per_task": {t: {"mean": float(x.mean()), "interval": ci} for t, x, ci in zip(tasks, per_task, intervals)},
            "per_run": np.stack([x[:, 0].mean(axis=1) for x in per_task], axis=1).tolist()}
    wanted = [(r, baseline) for r in out["rows"] if baseline is not None and r != baseline] + [tuple(p) for p in pairs]
    for a, b in dict.fromkeys(wanted):
        if a not in out["rows"] or b not in out["rows"]:
            continue
        shared = [r for r in out["rows"][a]["runs"] if r in out["rows"][b]["runs"]]
        if not shared:
            continue
        pick = lambda row: [x[[out["rows"][row]["runs"].index(r) for r in shared]] for x in stacked[row]]  # noqa: E731
        xa, xb = pick(a), pick(b)
        for t, u, v in zip(tasks, xa, xb):
            if u.shape != v.shape:
                raise ValueError(f"rows {a!r} and {b!r} hold {u.shape[2]} and {v.shape[2]} episodes of {t!r}: not paired")
        d = study_stats.paired_difference(_whole(xa), _whole(xb), reps)
        intervals = _task_intervals(d, [u - v for u, v in zip(xa, xb)], reps)
        out["differences"][f"{a}-{b}"] = {
            "of": a, "over": b, "runs": shared, "delta": d["delta"], "interval": d["delta_interval"],
            "p_improvement": d["p_improvement"], "p_improvement_interval": d["p_improvement_interval"],
            "per_task": {t: {"delta": float((u - v).mean()), "interval": ci} for t, u, v, ci in zip(tasks, xa, xb, intervals)}}
    return out


def percent(value: float, interval=None, sign: bool = False) -> str:
    """``48.3 [35.3, 61.3]`` (a 0–100 score); ``sign``: ``+8.8 [+3.0, +14.8]`` (a difference)."""
    f = "+.1f" if sign else ".1f"
    return f"{value:{f}}" + (f" [{interval[0]:{f}}, {interval[1]:{f}}]" if interval is not None else "")


def fraction(value: float, interval=None, sign: bool = False) -> str:
    """A 0–100 score printed 0–1, as the paper prints rewards and accuracies: ``0.48 [0.35, 0.61]``."""
    f = "+.2f" if sign else ".2f"
    return f"{value / 100:{f}}" + (f" [{interval[0] / 100:{f}}, {interval[1] / 100:{f}}]" if interval is not None else "")


def markdown(summary: dict, fmt: Callable = percent, columns: dict[str, str] | None = None,
             labels: dict[str, str] | None = None, runs: str = "runs", average: str = "Average",
             extra: Sequence[str] = ()) -> str:
    """A row per summary row (per task ``fmt(mean, interval)`` and the average in bold), then a row per
    difference with P(improvement); ``columns`` titles the tasks, ``labels`` the rows; ``extra`` lines
    (e.g. the paper's rows, recorded) are appended as given."""
    columns, labels = columns or {}, labels or {}
    tasks = summary["tasks"]
    lines = [f"| row | {runs} | " + " | ".join(columns.get(t, t) for t in tasks) + f" | {average} |",
             "|---|---:|" + "---:|" * (len(tasks) + 1)]
    for row, r in summary["rows"].items():
        lines.append(f"| {labels.get(row, row)} | {r['n_runs']} | "
                     + " | ".join(fmt(r["per_task"][t]["mean"], r["per_task"][t]["interval"]) for t in tasks)
                     + f" | **{fmt(r['mean'], r['interval'])}** |")
    for d in summary["differences"].values():
        pi = d.get("p_improvement_interval")
        p = f"P(improvement) {d['p_improvement']:.2f}" + (f" [{pi[0]:.2f}, {pi[1]:.2f}]" if pi else "")
        lines.append(f"| {labels.get(d['of'], d['of'])} − {labels.get(d['over'], d['over'])} (paired) | {len(d['runs'])} | "
                     + " | ".join(fmt(d["per_task"][t]["delta"], d["per_task"][t]["interval"], True) for t in tasks)
                     + f" | **{fmt(d['delta'], d['interval'], True)}**, {p} |")
    return "\n".join([*lines, *extra]) + "\n"


def plot_bars(summary: dict, path: str | os.PathLike, ylabel: str, columns: dict[str, str] | None = None,
              labels: dict[str, str] | None = None, title: str = "", scale: float = 1.0,
              average: str = "average") -> None:
    """PNG: per task and on average (the group named ``average``), a bar per row (its mean with the
    95 % interval) and a dot per run; values times ``scale``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lavaman_rl.atomic import save_figure

    columns, labels = columns or {}, labels or {}
    tasks = summary["tasks"]
    groups = [columns.get(t, t) for t in tasks] + [average]
    rows = summary["rows"]
    fig, ax = plt.subplots(figsize=(1.7 * len(groups) + 2, 3.6))
    width = 0.8 / max(1, len(rows))
    for j, (row, r) in enumerate(rows.items()):
        xs = np.arange(len(groups)) + (j - (len(rows) - 1) / 2) * width
        ys = np.array([r["per_task"][t]["mean"] for t in tasks] + [r["mean"]]) * scale
        ci = np.array([r["per_task"][t]["interval"] for t in tasks] + [r["interval"]]) * scale
        ax.bar(xs, ys, width, yerr=[ys - ci[:, 0], ci[:, 1] - ys], capsize=2, alpha=0.7,
               label=f"{labels.get(row, row)} ({r['n_runs']} {'run' if r['n_runs'] == 1 else 'runs'})")
        per_run = np.asarray(r["per_run"]) * scale  # [R, T]
        for run in per_run:
            ax.plot(xs[:-1], run, "k.", ms=3)
            ax.plot(xs[-1], run.mean(), "k.", ms=3)
    ax.set_xticks(np.arange(len(groups)), groups, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, 105 * scale)
    ax.legend(fontsize=7)
    ax.set_title(title or "bars: mean with 95 % stratified run-episode interval (rliable); dots: one run each", fontsize=8)
    fig.tight_layout()
    save_figure(fig, Path(path), dpi=100)

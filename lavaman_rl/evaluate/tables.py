"""Benchmark results: the ``results.json`` schema, markdown tables in the layout of paper Tables 1/2, a PNG.

Per method, a results dict is ``{task: {"score", "success_rate", "n_episodes", ...}, ..., "average":
{"score", "success_rate", "n_tasks"}}`` with score = mean total episode reward × 100 (CLIPort partial
credit) and success_rate in [0, 1]. Several methods are ``{method: results}``.
"""

from __future__ import annotations

import json
import os

from lavaman_rl.atomic import atomic_write_text, save_figure

__all__ = [
    "RAVENS_TASKS",
    "write_results",
    "OOPP_TASKS",
    "summarise",
    "bootstrap_interval",
    "mean_of_means_draws",
    "quantile_interval",
    "average_interval",
    "difference_interval",
    "lift",
    "format_score",
    "task_names",
    "validate_results",
    "markdown_tables",
    "write_json",
    "plot_results",
]

# paper Table 1 column order (Ravens, CLIPort task names; Google objects → the object library stand-ins)
RAVENS_TASKS = {
    "packing-seen-objects-seq": "Packing seen obj-seq",
    "packing-seen-objects-group": "Packing seen obj-grp",
    "packing-unseen-objects-seq": "Packing unseen obj-seq",
    "packing-unseen-objects-group": "Packing unseen obj-grp",
    "put-block-in-bowl": "Put block in bowl",
    "stack-block-pyramid-seq": "Stack block pyramid",
    "towers-of-hanoi-seq": "Towers of hanoi",
    "packing-boxes-pairs": "Packing boxes pairs",
    "assembling-kits-seq": "Assembling kits",
    "separating-piles": "Separating piles",
}
# paper Table 2 column order (OOPP)
OOPP_TASKS = {
    "packing-objects-seq": "Packing obj-seq",
    "packing-objects-intra-seq": "Packing obj-intra-seq",
    "packing-objects-inter-seq": "Packing obj-inter-seq",
    "packing-objects-group": "Packing obj-grp",
    "packing-objects-intra-group": "Packing obj-intra-grp",
    "packing-objects-inter-group": "Packing obj-inter-grp",
}
_TASK_FIELDS = {"score": float, "success_rate": float, "n_episodes": int}
META_KEYS = ("checkpoint",)  # non-task entries a results dict may carry


def task_names(res: dict) -> list[str]:
    """The task entries of a per-method results dict (not ``average`` or metadata)."""
    return [k for k, v in res.items() if k != "average" and k not in META_KEYS and isinstance(v, dict)]


def summarise(task_rewards: dict[str, list[float]], task_success: dict[str, list[bool]]) -> dict:
    """Per-task episode totals → a results dict (tasks + ``"average"`` over tasks)."""
    out: dict = {}
    for task, rewards in task_rewards.items():
        succ = task_success[task]
        if not rewards or len(rewards) != len(succ):
            raise ValueError(f"task {task!r}: expected equal, non-empty reward and success lists")
        out[task] = {
            "score": 100.0 * sum(rewards) / len(rewards),
            "success_rate": sum(bool(s) for s in succ) / len(succ),
            "n_episodes": len(rewards),
        }
    tasks = [t for t in out]
    out["average"] = {
        "score": sum(out[t]["score"] for t in tasks) / max(len(tasks), 1),
        "success_rate": sum(out[t]["success_rate"] for t in tasks) / max(len(tasks), 1),
        "n_tasks": len(tasks),
    }
    return out


def bootstrap_interval(values, level: float = 0.95, resamples: int = 10000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (one number per episode, e.g. its total
    reward × 100): the episodes are resampled with replacement ``resamples`` times and the
    ``(1 - level) / 2`` and ``(1 + level) / 2`` quantiles of the resampled means returned."""
    import numpy as np

    x = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or len(x) == 0:
        raise ValueError(f"values: expected a non-empty list of numbers, got shape {x.shape}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level: expected a value in (0, 1), got {level}")
    idx = np.random.default_rng(seed).integers(0, len(x), size=(resamples, len(x)))
    means = x[idx].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def mean_of_means_draws(groups, resamples: int = 10000, seed: int = 0):
    """Bootstrap draws ``[resamples]`` of the mean over groups (e.g. tasks) of each group's mean
    (e.g. its episode scores), the members resampled with replacement within each group."""
    import numpy as np

    if not groups or any(len(g) == 0 for g in groups):
        raise ValueError("groups: expected one or more non-empty lists of numbers")
    rng = np.random.default_rng(seed)
    draws = np.zeros(resamples)
    for g in groups:
        x = np.asarray(g, dtype=np.float64)
        draws += x[rng.integers(0, len(x), size=(resamples, len(x)))].mean(axis=1)
    return draws / len(groups)


def quantile_interval(draws, level: float = 0.95) -> tuple[float, float]:
    """The central ``level`` interval of bootstrap ``draws``."""
    import numpy as np

    lo, hi = np.quantile(np.asarray(draws), [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def average_interval(groups, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """95 % bootstrap interval of an average over tasks, the episodes of each task (``groups``: one list
    of episode scores per task) resampled within their task."""
    return quantile_interval(mean_of_means_draws(groups, seed=seed), level)


def difference_interval(groups_a, groups_b, level: float = 0.95) -> tuple[float, float]:
    """Interval of ``mean_of_means(a) - mean_of_means(b)`` for *paired* episodes: ``groups_a[t][e]``
    and ``groups_b[t][e]`` are the same test scene of task t, so the per-episode differences are
    resampled together (within each task)."""
    if len(groups_a) != len(groups_b) or any(len(a) != len(b) for a, b in zip(groups_a, groups_b)):
        raise ValueError("paired episodes: expected the same tasks and the same number of episodes per task, got "
                         f"{[len(g) for g in groups_a]} vs {[len(g) for g in groups_b]}")
    return average_interval([[x - y for x, y in zip(a, b)] for a, b in zip(groups_a, groups_b)], level)


def lift(groups_a, groups_b) -> dict:
    """``{delta, delta_interval}``: the average over tasks of ``groups_a`` (one list of episode scores
    per task) minus that of ``groups_b`` on the same test scenes, with the 95 % interval of the paired
    difference (``difference_interval``)."""
    mean = lambda gs: sum(sum(g) / len(g) for g in gs) / len(gs)  # noqa: E731
    return {"delta": mean(groups_a) - mean(groups_b), "delta_interval": list(difference_interval(groups_a, groups_b))}


def validate_results(res: dict) -> None:
    """Raise ``ValueError`` naming the field when ``res`` does not follow the per-method schema."""
    if not isinstance(res, dict) or "average" not in res:
        raise ValueError("results: expected a dict with an 'average' entry")
    for task, row in res.items():
        if task in META_KEYS:
            continue
        fields = {"score": float, "success_rate": float, "n_tasks": int} if task == "average" else _TASK_FIELDS
        if not isinstance(row, dict):
            raise ValueError(f"results[{task!r}]: expected a dict, got {type(row).__name__}")
        for name, typ in fields.items():
            if name not in row or not isinstance(row[name], (int, float)):
                raise ValueError(f"results[{task!r}][{name!r}]: expected a number")
        if not 0.0 <= row["success_rate"] <= 1.0:
            raise ValueError(f"results[{task!r}]['success_rate']: expected a value in [0, 1]")
        if task != "average" and row["n_episodes"] < 1:
            raise ValueError(f"results[{task!r}]['n_episodes']: expected >= 1")


def format_score(score: float, interval=None) -> str:
    """``48.3`` or, with an interval, ``48.3 [35.3, 61.3]``."""
    return f"{score:.1f}" + (f" [{interval[0]:.1f}, {interval[1]:.1f}]" if interval else "")


def _score_cell(row: dict) -> str:
    return format_score(row["score"], row.get("score_interval"))


def _table(by_method: dict[str, dict], columns: dict[str, str], title: str) -> str:
    present = [t for t in columns if any(t in r for r in by_method.values())]
    if not present:
        return ""
    head = "| Method | " + " | ".join(columns[t] for t in present) + " | Average |"
    sep = "|---|" + "---:|" * (len(present) + 1)
    lines = [f"**{title}** (score = mean total reward × 100 [95 % bootstrap interval over episodes]; "
             "n = test episodes per task)", "", head, sep]
    for method, res in by_method.items():
        cells, scores = [], []
        for t in present:
            if t in res:
                cells.append(_score_cell(res[t]))
                scores.append(res[t]["score"])
            else:
                cells.append("–")
        avg = f"{sum(scores) / len(scores):.1f}" if scores else "–"
        if scores and len(scores) == len(task_names(res)) and "score_interval" in res.get("average", {}):
            avg = _score_cell(res["average"])
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {avg} |")
    n = sorted({r[t]["n_episodes"] for r in by_method.values() for t in present if t in r})
    lines += ["", f"n = {', '.join(map(str, n))}"]
    return "\n".join(lines)


def markdown_tables(by_method: dict[str, dict]) -> str:
    """Markdown for ``{method: results}``: Table 1 (Ravens tasks), Table 2 (OOPP), then any other tasks."""
    for res in by_method.values():
        validate_results(res)
    known = set(RAVENS_TASKS) | set(OOPP_TASKS)
    other = {t: t for r in by_method.values() for t in task_names(r) if t not in known}
    parts = [
        _table(by_method, RAVENS_TASKS, "Ravens tasks (layout of paper Table 1)"),
        _table(by_method, OOPP_TASKS, "OOPP tasks (layout of paper Table 2)"),
        _table(by_method, dict(sorted(other.items())), "Other tasks"),
    ]
    return "\n\n".join(p for p in parts if p) + "\n"


def write_json(obj, path: str | os.PathLike) -> None:
    """Write JSON atomically (temporary file + rename)."""
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True))


def write_results(out: str | os.PathLike, results: dict, table: str) -> None:
    """A run's ``results.json`` (``results``) and ``table.md`` (``table``) under ``out``, each atomically."""
    write_json(results, os.path.join(out, "results.json"))
    atomic_write_text(os.path.join(out, "table.md"), table)


def plot_results(
    by_method: dict[str, dict],
    path: str | os.PathLike,
    curves: dict[str, list[tuple[int, float]]] | None = None,
) -> None:
    """PNG: grouped bars of per-task scores per method (95 % intervals as error bars where the results
    carry ``score_interval``), and (optional) training-loss curves per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = [t for t in {**RAVENS_TASKS, **OOPP_TASKS} if any(t in r for r in by_method.values())]
    tasks += sorted({t for r in by_method.values() for t in task_names(r) if t not in tasks})
    ncols = 2 if curves else 1
    fig, axes = plt.subplots(1, ncols, figsize=(6 * ncols + 2, 4.5), squeeze=False)
    ax = axes[0, 0]
    width = 0.8 / max(len(by_method), 1)
    for i, (method, res) in enumerate(by_method.items()):
        xs = [j + i * width for j in range(len(tasks) + 1)]
        rows = [res.get(t, {"score": 0.0}) for t in tasks] + [res["average"]]
        ys = [r["score"] for r in rows]
        err = None
        if all("score_interval" in r for r in rows):
            err = [[y - r["score_interval"][0] for y, r in zip(ys, rows)],
                   [r["score_interval"][1] - y for y, r in zip(ys, rows)]]
        bars = ax.bar(xs, ys, width, label=method, yerr=err, capsize=2)
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
    ax.set_xticks([j + 0.4 - width / 2 for j in range(len(tasks) + 1)])
    ax.set_xticklabels(tasks + ["average"], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("score (mean total reward × 100)")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    if curves:
        ax = axes[0, 1]
        for method, pts in curves.items():
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], label=method)
        ax.set_xlabel("fine-tuning step")
        ax.set_ylabel("loss (pick + place cross-entropy)")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)

"""One scalar log for every trainer: ``<run>/metrics.jsonl`` plus, optionally, a TorchRL logger.

``MetricsLog(path, resume_step=s)`` appends one JSON object per ``log(row)`` (flushed and fsynced, so a
killed run keeps every line it wrote); on resume the lines after the checkpoint's step ``s`` are dropped
first, so a resumed run's log equals an uninterrupted one's. ``logger`` (any
``torchrl.record.loggers.Logger``: CSV, TensorBoard, W&B, MLflow; :func:`make_logger` builds one by
name) receives every numeric field of each row as ``log_scalar(name, value, step=row["step"])``.
``read_metrics`` reads the JSON lines back. The Rerun recordings are written beside it
(:mod:`lavaman_rl.viz.rerun_log`).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from lavaman_rl.atomic import atomic_write_text

__all__ = ["MetricsLog", "read_metrics", "truncate_metrics", "make_logger", "METRICS"]

METRICS = "metrics.jsonl"


def read_metrics(path: str | os.PathLike) -> list[dict]:
    """The rows of a metrics file, or of ``<run dir>/metrics.jsonl`` (empty when absent)."""
    p = Path(path)
    p = p / METRICS if p.is_dir() else p
    if not p.is_file():
        return []
    rows = []
    for i, line in enumerate(p.read_text().splitlines()):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as err:
                raise ValueError(f"{p}: line {i + 1} is not JSON ({err.msg})") from err
    return rows


def truncate_metrics(path: str | os.PathLike, max_step: int) -> None:
    """Drops the rows after ``max_step`` (an interrupted run logged past its last checkpoint)."""
    path = Path(path)
    if not path.is_file():
        return
    lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    keep = [ln for ln, row in zip(lines, read_metrics(path)) if row.get("step", 0) <= max_step]
    atomic_write_text(path, "".join(ln + "\n" for ln in keep))


def make_logger(kind: str | None, out_dir: str | os.PathLike, name: str = "lavaman"):
    """A TorchRL logger writing under ``out_dir`` (``kind``: csv, tensorboard, wandb, mlflow), or None
    for ``None`` / ``""`` / ``"none"``."""
    if kind in (None, "", "none"):
        return None
    from torchrl.record.loggers import get_logger

    kinds = ("csv", "tensorboard", "wandb", "mlflow")
    if kind not in kinds:
        raise ValueError(f"logger: expected one of {kinds} or none, got {kind!r}")
    return get_logger(kind, logger_name=str(out_dir), experiment_name=name)


class MetricsLog:
    """Append-only JSON-lines log of one run, mirrored to an optional TorchRL ``logger``.

    Args:
        path: the JSON-lines file (its directory is created).
        resume_step: a run resumed from this step keeps only the rows up to it; None: a fresh run
            (an existing file is replaced).
        logger: a ``torchrl.record.loggers.Logger`` receiving every numeric field.
        append: keep every existing row (several runs sharing one file, each row naming its run).
    """

    def __init__(self, path: str | os.PathLike, resume_step: int | None = None, logger=None, append: bool = False):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if resume_step is not None:
            truncate_metrics(self.path, resume_step)
        elif not append:
            self.path.unlink(missing_ok=True)
        self.logger = logger
        self._f = open(self.path, "a")

    def log(self, row: dict) -> None:
        """One row ``{"step": int, name: value, ...}``."""
        if "step" not in row:
            raise KeyError(f"metrics row without a 'step': {sorted(row)}")
        self._f.write(json.dumps(row) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        if self.logger is not None:
            for k, v in row.items():
                if k != "step" and isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                    self.logger.log_scalar(k, float(v), step=int(row["step"]))

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> "MetricsLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

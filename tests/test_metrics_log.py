"""The one scalar log of the trainers (lavaman_rl.core.metrics_log): rows survive as JSON lines, a
resumed run drops what it logged after its checkpoint, and a TorchRL logger gets the same scalars."""

import pytest

from lavaman_rl.core.metrics_log import MetricsLog, make_logger, read_metrics


def test_resume_drops_rows_after_the_checkpoint_and_fresh_runs_start_over(tmp_path):
    path = tmp_path / "metrics.jsonl"
    with MetricsLog(path) as log:
        for step in (1, 2, 3, 4):
            log.log({"step": step, "loss": 1.0 / step})
    with MetricsLog(path, resume_step=2) as log:  # killed after its step-2 checkpoint, resumed
        log.log({"step": 3, "loss": 0.5})
    assert [(r["step"], r["loss"]) for r in read_metrics(tmp_path)] == [(1, 1.0), (2, 0.5), (3, 0.5)]
    with MetricsLog(path, append=True) as log:
        log.log({"step": 1, "run": "other"})
    assert len(read_metrics(path)) == 4
    MetricsLog(path).close()  # a fresh run replaces the file
    assert read_metrics(path) == []


def test_rows_need_a_step_and_corrupt_lines_are_named(tmp_path):
    with MetricsLog(tmp_path / "m.jsonl") as log, pytest.raises(KeyError, match="step"):
        log.log({"loss": 1.0})
    (tmp_path / "bad.jsonl").write_text('{"step": 1}\n{"step": 2, "loss"\n')
    with pytest.raises(ValueError, match="bad.jsonl: line 2"):
        read_metrics(tmp_path / "bad.jsonl")


def test_a_torchrl_csv_logger_receives_the_numeric_fields(tmp_path):
    logger = make_logger("csv", tmp_path / "tb", "run")
    with MetricsLog(tmp_path / "metrics.jsonl", logger=logger) as log:
        log.log({"step": 10, "loss": 0.25, "run": "text is not a scalar", "done": True})
        log.log({"step": 20, "loss": 0.125})
    files = list((tmp_path / "tb").rglob("*.csv"))
    assert [f.stem for f in files] == ["loss"]
    rows = [ln.split(",") for ln in files[0].read_text().splitlines()]
    assert [(int(s), float(v)) for s, v in rows] == [(10, 0.25), (20, 0.125)]
    with pytest.raises(ValueError, match="logger: expected one of"):
        make_logger("visdom", tmp_path, "x")
    assert make_logger("none", tmp_path) is None

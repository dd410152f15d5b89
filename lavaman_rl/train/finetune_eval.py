"""One tabletop method end to end: fine-tune on demonstrations, choose a checkpoint on val seeds,
evaluate it once on test seeds (CLIPort's protocol; ``recipes/finetune_tabletop.py``, the main job and
the data-efficiency study run it).

Trains with :mod:`lavaman_rl.train.affordance` and evaluates with :mod:`lavaman_rl.evaluate.tabletop`
(``evaluate`` is the layer below ``train``).
"""

from __future__ import annotations

import os
from pathlib import Path

from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.evaluate.tabletop import evaluate_policy, load_results, select_checkpoint
from lavaman_rl.modules.heads.affordance import load_affordance
from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
from lavaman_rl.core.checkpoint import list_checkpoints
from lavaman_rl.data.affordance_samples import AffordanceDemos
from lavaman_rl.train.affordance import build_model, finetune
from lavaman_rl.viz.rerun_tabletop import TabletopRecorder

__all__ = ["finetune_and_evaluate"]


def finetune_and_evaluate(
    method: str,
    tasks: list[str],
    stores: list,
    out_dir: str | os.PathLike,
    train_cfg,
    init: str | None = None,
    preset: str = "tiny",
    text_encoder: str = "minilm",
    image_size: tuple[int, int] = (320, 160),
    model_overrides: dict | None = None,
    n_val: int = 5,
    n_test: int = 100,
    select_on_val: bool = True,
    mode: str | None = None,
    rrd_path: str | os.PathLike | None = None,
    max_episodes: int | None = None,
    progress: bool = True,
    logger=None,
) -> dict:
    """One method end to end: fine-tune (resuming) in ``out_dir``, choose the checkpoint on ``n_val`` val
    seeds per task (or take the last), evaluate it on ``n_test`` test seeds per task. Trains on the first
    ``max_episodes`` episodes of each store (all when None).

    Writes ``out_dir/val.json`` ({checkpoint: results}), ``out_dir/results.json`` (test results, plus
    ``"checkpoint"``), ``out_dir/episodes.jsonl`` and, with ``rrd_path``, a Rerun recording of the test
    episodes; an existing ``results.json`` for the same tasks, episode count and checkpoint is reused
    (its recording too). ``logger``: a ``torchrl.record.loggers.Logger`` for the fine-tuning scalars.
    Returns the test results."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = build_model(init, preset, text_encoder, tuple(image_size), freeze_backbone=train_cfg.freeze_backbone,
                        model_overrides=model_overrides, **train_cfg.head_options())
    data = AffordanceDemos(stores, max_episodes=max_episodes)
    finetune(model, data, train_cfg, out, progress=progress, desc=f"finetune {method}", logger=logger)
    ckpts = list_checkpoints(out / "checkpoints")
    if select_on_val and len(ckpts) > 1 and n_val > 0:
        val_path = out / "val.json"
        val = load_results(val_path) if val_path.is_file() else {}
        if set(val) != {c.name for c in ckpts} or any(
            val[c.name].get(t, {}).get("n_episodes") != n_val for c in ckpts for t in tasks
        ):
            _, val = select_checkpoint(ckpts, tasks, n_val, method=method, progress=progress, mode=mode)
            write_json(val, val_path)
        best = max(ckpts, key=lambda c: (val[c.name]["average"]["score"], int(c.name[5:])))
    else:
        best = ckpts[-1]
    res_path = out / "results.json"
    if res_path.is_file():
        old = load_results(res_path)
        if old.get("checkpoint") == best.name and all(old.get(t, {}).get("n_episodes") == n_test for t in tasks):
            return old
    episodes = out / "episodes.jsonl"
    if episodes.exists():
        episodes.unlink()
    policy = AffordancePolicy(load_affordance(best))
    recorder = None
    if rrd_path is not None:
        recorder = TabletopRecorder(rrd_path, app_id="lavaman_tabletop_eval")
    try:
        res = evaluate_policy(policy, tasks, "test", n_test, mode=mode, recorder=recorder, method=method,
                              progress=progress, episodes_path=episodes)
    finally:
        if recorder is not None:
            recorder.close()
    res["checkpoint"] = best.name
    write_json(res, res_path)
    return res

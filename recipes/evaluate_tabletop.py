"""Evaluate fine-tuned tabletop models side by side (paper Tables 1 and 2 layout).

    python recipes/evaluate_tabletop.py methods='{lavaman: runs/ft_pre, scratch: runs/ft_scratch}' \
        tasks='[put-block-in-bowl,packing-boxes-pairs]' n_test=100 out=runs/eval

Writes ``out/results.json`` ({method: {task: {score, success_rate, n_episodes}, average}}),
``out/table.md``, ``out/results.png`` and ``out/eval.rrd`` (``rerun out/eval.rrd``).
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig


from lavaman_rl.evaluate.tables import markdown_tables, plot_results, write_results
from lavaman_rl.evaluate.tabletop import evaluate_checkpoint, select_checkpoint
from lavaman_rl.core.checkpoint import list_checkpoints
from lavaman_rl.modules.heads.affordance import is_affordance_checkpoint
from lavaman_rl.threads import set_threads


def resolve(path: str, tasks: list[str], n_val: int, method: str, mode: str) -> Path:
    """A checkpoint dir as is; a fine-tuning run dir → its checkpoint with the best val score."""
    p = Path(path)
    if is_affordance_checkpoint(p):
        return p
    ckpts = list_checkpoints(p / "checkpoints")
    if not ckpts:
        raise FileNotFoundError(f"methods.{method}={path!r}: neither a checkpoint (save_affordance) nor a run dir with checkpoints/")
    if len(ckpts) == 1 or n_val <= 0:
        return ckpts[-1]
    best, _ = select_checkpoint(ckpts, tasks, n_val, method=method, mode=mode)
    return best


def run(cfg: DictConfig) -> dict:
    set_threads(int(cfg.threads))
    if not cfg.methods:
        raise ValueError("methods: give at least one {name: run_or_checkpoint_dir}")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = list(cfg.tasks)
    recorder = None
    if cfg.rerun:
        from lavaman_rl.viz.rerun_tabletop import TabletopRecorder

        recorder = TabletopRecorder(out / "eval.rrd", app_id="lavaman_evaluate_tabletop")
    results = {}
    try:
        for name, path in cfg.methods.items():
            ckpt = resolve(path, tasks, int(cfg.n_val), name, cfg.mode)
            res = evaluate_checkpoint(ckpt, tasks, cfg.split, int(cfg.n_test), mode=cfg.mode, recorder=recorder,
                                      method=name)
            res["checkpoint"] = str(ckpt)
            results[name] = res
    finally:
        if recorder is not None:
            recorder.close()
    table = markdown_tables(results)
    write_results(out, results, table)
    plot_results(results, out / "results.png")
    print(table)
    if recorder is not None:
        print(f"rollouts: rerun {out / 'eval.rrd'}")
    return results


@hydra.main(version_base=None, config_path="config", config_name="evaluate_tabletop")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()

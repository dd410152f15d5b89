"""Score against demonstrations, per backbone: the lift of pretraining, with 95 % intervals.

    python recipes/data_efficiency.py                          # 10, 1 and 100 demos; pretrained vs scratch
    python recipes/data_efficiency.py 'only=[10/*/*]' workers=2
    python recipes/data_efficiency.py '+backbones.no_language=runs/abl_nolang/model'
    python recipes/data_efficiency.py aggregate_only=true      # outputs from the finished cells
    python recipes/data_efficiency.py aggregate_only=true out=runs/grid 'sources=[runs/a,runs/b]'  # one table of several

Every (demo count, backbone, task) cell fine-tunes on the first n demos of the task with the same
steps, seed and checkpoints, chooses its checkpoint on ``eval.n_val`` val seeds and reads
``eval.n_test`` test seeds once (``lavaman_rl.studies.data_efficiency``). Cells run ``workers`` at a
time and resume; ``out/results.json``, ``out/table.md`` and ``out/data_efficiency.png`` are rewritten
after every finished cell. Cells that would train the same network (same demonstrations, e.g. the
unseen-class task and its seen-class twin) share one fine-tuning run (``shared_trainings``).
"""

from __future__ import annotations

import fnmatch
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from lavaman_rl.atomic import read_json
from lavaman_rl.data.executors import Executor, run_tasks
from lavaman_rl.studies.data_efficiency import (Cell, aggregate, check_targets, merge, read_cell, run_group,
                                               shared_trainings, training_groups, write_outputs)
from lavaman_rl.train.configs import register_configs

register_configs()  # the trainers' config schemas (lavaman_rl.train.configs)


def cells_of(cfg: DictConfig, restrict: bool = True) -> list[Cell]:
    """The study's cells in run order (budgets, then backbones, then tasks), filtered by ``only``
    when ``restrict``."""
    cells = [Cell(int(b.n_demos), name, task, init, int(b.steps), int(b.save_every))
             for b in cfg.budgets for name, init in cfg.backbones.items() for task in cfg.tasks]
    if cfg.only and restrict:
        cells = [c for c in cells if any(fnmatch.fnmatch(f"{c.n_demos}/{c.backbone}/{c.task}", p) for p in cfg.only)]
    return cells


def outputs(cfg: DictConfig, out: Path) -> dict:
    """results.json / table.md / data_efficiency.png from every finished cell of the full grid, merged
    after the results of ``cfg.sources`` when given (``merge``: a cell here replaces theirs)."""
    rows = [r for b in cfg.budgets for name in cfg.backbones for t in cfg.tasks
            if (r := read_cell(out, int(b.n_demos), name, t)) is not None]
    res = aggregate(rows, list(cfg.tasks))
    if cfg.sources:  # earlier studies' results, then this one's own cells
        res = merge({**{str(s): read_json(Path(s) / "results.json", "study results") for s in cfg.sources},
                     **({str(out): res} if rows else {})})
    res["targets"] = check_targets(res)
    res["config"] = OmegaConf.to_container(cfg)
    write_outputs(res, out)
    return res


def run(cfg: DictConfig) -> dict:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    cells = [] if cfg.aggregate_only else cells_of(cfg)
    demos_root = Path(cfg.demos_root) if cfg.demos_root else out / "demos"
    if cells:
        from lavaman_rl.data.collect import collect_oracle_demos

        for task in dict.fromkeys(c.task for c in cells):
            collect_oracle_demos(task, "train", max(c.n_demos for c in cells if c.task == task), demos_root / task,
                                 mode=cfg.mode)
    kw = dict(root=str(out), demos_root=str(demos_root), train=OmegaConf.to_container(cfg.train),
              model=OmegaConf.to_container(cfg.model), n_val=int(cfg.eval.n_val), n_test=int(cfg.eval.n_test),
              n_train_scenes=int(cfg.eval.n_train_scenes), mode=cfg.mode, threads=int(cfg.threads))
    lead = shared_trainings(cells, cells_of(cfg, restrict=False), out, demos_root) if cells else {}
    groups = training_groups(cells, lead)

    def landed(i: int, rows: list[dict]) -> None:
        for (c, _), row in zip(groups[i], rows):
            print(f"{c}: test {row['score']:.1f} {row['score_interval']}", flush=True)
        outputs(cfg, out)

    run_tasks(run_group, [(g, {**kw, "progress": int(cfg.workers) <= 1}) for g in groups],
              Executor(workers=max(int(cfg.workers), 1)), desc="cell groups", on_result=landed)
    res = outputs(cfg, out)
    print((out / "table.md").read_text())
    print(f"results: {out / 'results.json'}  plot: {out / 'data_efficiency.png'}")
    return res


@hydra.main(version_base=None, config_path="config", config_name="data_efficiency")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()

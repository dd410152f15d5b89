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
import multiprocessing as mp
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from lavaman_rl.atomic import read_json
from lavaman_rl.studies.data_efficiency import (Cell, aggregate, check_targets, merge, read_cell, run_cell,
                                               shared_trainings, write_outputs)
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
    bar = tqdm(total=len(cells), desc="cells", dynamic_ncols=True)
    if int(cfg.workers) <= 1:
        for c in cells:  # a leader runs before its followers (it is the first of them in run order)
            run_cell(c, **kw, progress=True, leader=lead.get(c))
            bar.update()
            outputs(cfg, out)
    else:
        # a follower waits for its leader when the leader runs now, then goes first: it only evaluates
        queue = [c for c in cells if lead.get(c) not in cells]
        with ProcessPoolExecutor(int(cfg.workers), mp_context=mp.get_context("spawn")) as pool:
            pending: dict = {}
            while queue or pending:
                while queue and len(pending) < int(cfg.workers):
                    c = queue.pop(0)
                    pending[pool.submit(run_cell, c, **kw, leader=lead.get(c))] = c
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for f in done:
                    c = pending.pop(f)
                    row = f.result()
                    bar.update()
                    bar.write(f"{c}: test {row['score']:.1f} {row['score_interval']}")
                    outputs(cfg, out)
                    queue[:0] = [g for g in cells if lead.get(g) == c]
    bar.close()
    res = outputs(cfg, out)
    print((out / "table.md").read_text())
    print(f"results: {out / 'results.json'}  plot: {out / 'data_efficiency.png'}")
    return res


@hydra.main(version_base=None, config_path="config", config_name="data_efficiency")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()

"""The lift of pretraining over scratch as a reviewer would accept it: ≥ 3 runs per cell, each on its
own demonstration set and seed shared across backbones (paired), checkpoints chosen on val seeds, test
seeds read once, stratified run-episode bootstrap intervals, IQM and P(improvement) with rliable.

    python recipes/lift_study.py                       # every cell without a committed record
    python recipes/lift_study.py action=status         # done / left, measured and estimated wall time
    python recipes/lift_study.py action=aggregate      # tables and plot from the committed records only

A cell's record (``lavaman_rl.studies.replicates``) is written the moment it finishes; commit it.
The study resumes from the records on any clone, and ``aggregate`` is byte-identical on a rerun.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.modules.zoo import check_backbone_source
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies import lift_study
from lavaman_rl.studies.replicates import read_record, run_replicates, select_cells, study_settings
from lavaman_rl.train.configs import register_configs

register_configs()


def study_cells(cfg: DictConfig, restrict: bool = True):
    cells = lift_study.cells(OmegaConf.to_container(cfg.backbones), list(cfg.tasks),
                             OmegaConf.to_container(cfg.demo_task), int(cfg.runs), int(cfg.n_demos),
                             int(cfg.steps), int(cfg.save_every))
    return select_cells(cells, cfg.only) if restrict else cells


def aggregate(cfg: DictConfig) -> dict:
    records = Path(cfg.records)
    cells = study_cells(cfg, restrict=False)
    res = lift_study.summarise(cells, records, list(cfg.tasks), cfg.baseline, **study_settings(cfg),
                               compare=[tuple(p) for p in cfg.compare])
    res["status"] = {k: v for k, v in lift_study.status(cells, records, **study_settings(cfg)).items() if k != "rows"}
    res["config"] = {k: OmegaConf.to_container(cfg[k]) if OmegaConf.is_config(cfg[k]) else cfg[k]
                     for k in ("tasks", "backbones", "baseline", "compare", "runs", "n_demos", "steps", "save_every", "eval",
                               "train")}
    write_json(res, records / "results.json")
    atomic_write_text(records / "table.md", lift_study.markdown(res))
    if res["rows"]:
        lift_study.plot(res, records / "lift_study.png")
    return res


def print_status(cfg: DictConfig) -> None:
    st = lift_study.status(study_cells(cfg, restrict=False), Path(cfg.records), **study_settings(cfg))
    print("\n".join(lift_study.status_lines(st, int(cfg.workers), "")))


def run(cfg: DictConfig) -> None:
    records, work = Path(cfg.records), Path(cfg.work)
    demos_root = Path(cfg.demos_root) if cfg.demos_root else work / "demos"
    for name, init in cfg.backbones.items():  # every backbone checked before any cell trains
        if init is not None:
            check_backbone_source(init, f"backbones.{name}")
    todo = [c for c in study_cells(cfg) if read_record(records, c, **study_settings(cfg)) is None]

    def landed(cells: list, recs: list[dict]) -> None:
        for c, rec in zip(cells, recs):
            print(f"{c.name}: test {rec['test']['score']:.1f} (checkpoint {rec['checkpoint']})", flush=True)
        aggregate(cfg)

    run_replicates(todo, records, work, demos_root, **study_settings(cfg), n_val=int(cfg.eval.n_val),
                   n_test=int(cfg.eval.n_test), mode=cfg.mode, threads=int(cfg.threads), workers=int(cfg.workers),
                   on_result=landed)


@hydra.main(version_base=None, config_path="config", config_name="lift_study")
def main(cfg: DictConfig) -> None:
    if cfg.action not in ("run", "status", "aggregate"):
        raise ValueError(f"action: expected run, status or aggregate, got {cfg.action!r}")
    if cfg.action == "run":
        run(cfg)
    if cfg.action == "status":
        print_status(cfg)
        return
    res = aggregate(cfg)
    print(lift_study.markdown(res))
    print(json.dumps(res["targets"], indent=1))


if __name__ == "__main__":
    main()

"""The paper's tables in its protocol, each cell's record committed as it lands and the tables rebuilt
from the records alone. Tables 1 and 2 (tabletop): one multi-task model per cell, ≥ 3 runs at 10
demonstrations per task, checkpoints chosen on val seeds, test seeds read once. Table 3a (grounding,
``table=3a``): one box head per backbone and seed on frozen features, every evaluation expression
scored once (``lavaman_rl.studies.grounding_table``). Table 3b (Franka Kitchen, ``table=3b``): one BC
policy per backbone × view × seed × task on frozen features, chosen on val rollouts and tested once
(``lavaman_rl.studies.kitchen_table``). Fig. 6 (``table=fig6``): each pretraining variant of
``recipes/ablations.py`` at the shipped weights' scale, scored on the pretext task and by the lift
study's fine-tuning cells (``lavaman_rl.studies.fig6_table``).

    python recipes/reproduce.py table=1                    # every cell of table 1 without a record
    python recipes/reproduce.py table=1 action=status      # done / left, measured and estimated wall time
    python recipes/reproduce.py table=1 action=aggregate   # results.json, table.md and a plot from the records

A cell's record (``lavaman_rl.studies.reproduce``) is written the moment it finishes; commit it. Any
later clone on any machine continues from the records; ``aggregate`` is byte-identical on a rerun.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.modules.zoo import check_backbone_source
from lavaman_rl.data.executors import Executor, run_tasks
from lavaman_rl.evaluate import results
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies import ablations, fig6_table, grounding_table, kitchen_table, lift_study, reproduce
from lavaman_rl.studies.replicates import select_cells, study_settings, study_status
from lavaman_rl.train.configs import compose_config, register_configs

register_configs()

CONFIG_DIR = Path(__file__).resolve().parent / "config"


def check_backbones(cfg: DictConfig) -> None:
    """Every backbone of the config checked before any cell trains (a clear error naming a bad one)."""
    for name, init in cfg.backbones.items():
        if init is not None:
            check_backbone_source(init, f"backbones.{name}")


def table_cells(cfg: DictConfig, restrict: bool = True) -> list[reproduce.TableCell]:
    cells = reproduce.cells(str(cfg.table), OmegaConf.to_container(cfg.backbones), OmegaConf.to_container(cfg.budgets))
    return select_cells(cells, cfg.only) if restrict else cells


def aggregate(cfg: DictConfig) -> dict:
    out = Path(cfg.records) / f"table{cfg.table}"
    cells = table_cells(cfg, restrict=False)
    res = reproduce.summarise(cells, cfg.records, cfg.baseline, **study_settings(cfg))
    st = reproduce.status(cells, cfg.records, **study_settings(cfg))
    res["status"] = {k: v for k, v in st.items() if k != "rows"}
    res["config"] = {k: OmegaConf.to_container(cfg[k]) if OmegaConf.is_config(cfg[k]) else cfg[k]
                     for k in ("table", "backbones", "baseline", "budgets", "eval", "train", "model", "mode")}
    write_json(res, out / "results.json")
    atomic_write_text(out / "table.md", reproduce.markdown(res))
    for n, b in res["budgets"].items():
        if b["rows"]:
            lift_study.plot(b, out / f"table{cfg.table}_{n}demos.png")
    return res


def print_status(cfg: DictConfig) -> None:
    st = reproduce.status(table_cells(cfg, restrict=False), cfg.records, **study_settings(cfg))
    print("\n".join(lift_study.status_lines(st, int(cfg.workers), f"table {cfg.table} ")))


def run(cfg: DictConfig) -> None:
    work = Path(cfg.work)
    demos_root = Path(cfg.demos_root) if cfg.demos_root else work / "demos"
    check_backbones(cfg)
    todo = [c for c in table_cells(cfg) if reproduce.read_record(cfg.records, c, **study_settings(cfg)) is None]
    if todo:
        from lavaman_rl.data.collect import collect_oracle_demos

        need = max(c.first_episode + c.n_demos for c in todo)
        for task in reproduce.target(cfg.table).train_tasks:
            collect_oracle_demos(task, "train", need, demos_root / task, mode=cfg.mode)
    kwargs = dict(records=str(cfg.records), work=str(work), demos_root=str(demos_root), **study_settings(cfg),
                  n_val=int(cfg.eval.n_val), n_test=int(cfg.eval.n_test), mode=cfg.mode, threads=int(cfg.threads))

    def landed(i: int, rec: dict) -> None:
        c = todo[i]
        avg = sum(t["score"] for t in rec["test"].values()) / len(rec["test"])
        print(f"table {cfg.table} {c.name}: test average {avg / 100:.2f} (checkpoint {rec['checkpoint']})", flush=True)
        aggregate(cfg)

    run_tasks(reproduce.run_cell_with, [(c, kwargs) for c in todo], Executor(workers=max(int(cfg.workers), 1)),
              desc=f"table {cfg.table} cells", on_result=landed)


# -- table 3a: grounding (lavaman_rl.studies.grounding_table) ------------------------------------------
def grounding_cells(cfg: DictConfig, restrict: bool = True) -> list:
    g = cfg.grounding
    cells = grounding_table.cells(OmegaConf.to_container(cfg.backbones), int(g.seeds), g.text_only)
    return select_cells(cells, cfg.only) if restrict else cells


def grounding_settings(cfg: DictConfig) -> dict:
    return {"train": OmegaConf.to_container(cfg.grounding.train), "data": OmegaConf.to_container(cfg.grounding.data)}


def grounding(cfg: DictConfig) -> None:
    out = Path(cfg.records) / "table3a"
    cells = grounding_cells(cfg, restrict=False)
    if cfg.action == "run":
        check_backbones(cfg)
        settings = grounding_settings(cfg)
        todo = [c for c in grounding_cells(cfg) if grounding_table.read_record(cfg.records, c, **settings) is None]
        kwargs = dict(records=str(cfg.records), work=str(Path(cfg.work) / "grounding"), **settings,
                      workers=int(cfg.workers), threads=int(cfg.threads))
        for c in todo:  # one at a time: the scenes are rendered by the first, with `workers` processes
            rec = grounding_table.run_cell(c, **kwargs)
            print(f"table 3a {c.name}: Total {rec['accuracy']['Total']['acc']:.3f} ({rec['wall_s'] / 60:.1f} min)", flush=True)
    if cfg.action == "status":
        settings = grounding_settings(cfg)
        recs = {c: grounding_table.read_record(cfg.records, c, **settings) for c in cells}
        print("\n".join(lift_study.status_lines(study_status(cells, recs, lambda c: c.backbone), 1, "table 3a ")))
        return
    res = grounding_table.summarise(cells, cfg.records, cfg.baseline, **grounding_settings(cfg))
    res["config"] = {"backbones": OmegaConf.to_container(cfg.backbones), "baseline": cfg.baseline,
                     "grounding": OmegaConf.to_container(cfg.grounding)}
    write_json(res, out / "results.json")
    atomic_write_text(out / "table.md", grounding_table.markdown(res) + "\n")
    if res["rows"]:
        results.plot_bars(res, out / "table3a.png", "accuracy at IoU ≥ 0.25", scale=0.01, average="Total",
                          title="Table 3a (simulated OCID-style scenes): 95 % seed-expression intervals; dots: one seed each")
    print(grounding_table.markdown(res))


# -- table 3b: Franka Kitchen (lavaman_rl.studies.kitchen_table) -----------------------------------------
def kitchen_cells(cfg: DictConfig, restrict: bool = True) -> list:
    k = cfg.kitchen
    cells = kitchen_table.cells(OmegaConf.to_container(cfg.backbones), list(k.tasks), list(k.views), int(k.seeds))
    return select_cells(cells, cfg.only) if restrict else cells


def kitchen_settings(cfg: DictConfig) -> dict:
    k = cfg.kitchen
    return {"bc": OmegaConf.to_container(k.bc),
            "protocol": {"per_task": int(k.demos.per_task), "n_val": int(k.n_val), "n_test": int(k.n_test),
                         "pool": k.pool, "scratch_like": k.scratch_like}}


def kitchen(cfg: DictConfig) -> None:
    out = Path(cfg.records) / "table3b"
    cells = kitchen_cells(cfg, restrict=False)
    if cfg.action == "run":
        from lavaman_rl.data.kitchen_demos import generate_kitchen_demos

        check_backbones(cfg)
        settings = kitchen_settings(cfg)
        todo = [c for c in kitchen_cells(cfg) if kitchen_table.read_record(cfg.records, c, **settings) is None]
        demos_root = Path(cfg.work) / "kitchen_demos"
        if todo:  # both views of every task's demonstrations, shared by every cell
            d = cfg.kitchen.demos
            generate_kitchen_demos(demos_root, tasks=sorted({c.task for c in todo}), per_task=int(d.per_task),
                                   seed=int(d.seed), noise=float(d.noise), executor=Executor(workers=max(int(cfg.workers), 1)))
        kwargs = dict(records=str(cfg.records), demos_root=str(demos_root), **settings, threads=int(cfg.threads))

        def landed(i: int, rec: dict) -> None:
            print(f"table 3b {todo[i].name}: test {rec['score']:.1f} % (step {rec['checkpoint']}, "
                  f"{sum(rec['wall_s'].values()) / 60:.1f} min)", flush=True)

        run_tasks(kitchen_table.run_cell_with, [(c, kwargs) for c in todo], Executor(workers=max(int(cfg.workers), 1)),
                  desc="table 3b cells", on_result=landed)
    if cfg.action == "status":
        settings = kitchen_settings(cfg)
        recs = {c: kitchen_table.read_record(cfg.records, c, **settings) for c in cells}
        print("\n".join(lift_study.status_lines(study_status(cells, recs, lambda c: c.task), int(cfg.workers), "table 3b ")))
        return
    res = kitchen_table.summarise(cells, cfg.records, cfg.baseline, **kitchen_settings(cfg))
    res["config"] = {"backbones": OmegaConf.to_container(cfg.backbones), "baseline": cfg.baseline,
                     "kitchen": OmegaConf.to_container(cfg.kitchen)}
    write_json(res, out / "results.json")
    atomic_write_text(out / "table.md", kitchen_table.markdown(res) + "\n")
    if res["rows"]:
        from lavaman_rl.evaluate.kitchen import TABLE_COLUMNS

        results.plot_bars(res, out / "table3b.png", "test success (%)", TABLE_COLUMNS,
                          title="Table 3b (Franka Kitchen): 95 % run-episode intervals; dots: one view × seed each")
    print(kitchen_table.markdown(res))


# -- fig. 6: pretraining ablations (lavaman_rl.studies.fig6_table) ----------------------------------------
def fig6(cfg: DictConfig) -> None:
    """The base pretraining config (``fig6.pretrain_overrides`` of ``pretrain_goal_image.yaml``) and the
    lift study's protocol (``fig6.finetune_config``), composed, make the target; then run, status or
    aggregate (``lavaman_rl.studies.fig6_table.Fig6Target``)."""
    f = cfg.fig6
    target = fig6_table.Fig6Target(
        base=compose_config(CONFIG_DIR, "pretrain_goal_image", list(f.pretrain_overrides)),
        lift=compose_config(CONFIG_DIR, str(f.finetune_config), list(f.finetune_overrides)),
        base_init=str(f.base), end_at=int(f.end_at), mask_ratios=list(f.mask_ratios),
        pretext=OmegaConf.to_container(f.pretext), records=str(cfg.records), work=str(cfg.work),
        demos_root=cfg.demos_root, workers=int(cfg.workers), threads=int(cfg.threads),
        config={"fig6": OmegaConf.to_container(cfg.fig6)})
    if cfg.action == "run":
        check_backbone_source(target.base_init, "fig6.base")
        target.run(cfg.only)
    if cfg.action == "status":
        print("\n".join(lift_study.status_lines(target.status(), int(cfg.workers), "fig 6 ")))
        return
    res = target.aggregate()
    print(ablations.markdown(res))


@hydra.main(version_base=None, config_path="config", config_name="reproduce")
def main(cfg: DictConfig) -> None:
    if cfg.action not in ("run", "status", "aggregate"):
        raise ValueError(f"action: expected run, status or aggregate, got {cfg.action!r}")
    other = {"3a": grounding, "3b": kitchen, "fig6": fig6}
    if str(cfg.table) in other:
        other[str(cfg.table)](cfg)
        return
    reproduce.target(cfg.table)
    if cfg.action == "run":
        run(cfg)
    if cfg.action == "status":
        print_status(cfg)
        return
    res = aggregate(cfg)
    print(reproduce.markdown(res))
    print(json.dumps(res["status"]))


if __name__ == "__main__":
    main()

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
from lavaman_rl.evaluate.pretext_metrics import PretextSpec
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.studies import ablations, fig6_table, grounding_table, kitchen_table, lift_study, reproduce
from lavaman_rl.studies.replicates import run_replicates, select_cells, study_settings, study_status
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
        if b["backbones"]:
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
    print(kitchen_table.markdown(res))


# -- fig. 6: pretraining ablations (lavaman_rl.studies.fig6_table) ----------------------------------------
class Fig6:
    """The Fig. 6 target of a config: the base pretraining config (``fig6.pretrain_overrides`` of
    ``recipes/config/pretrain_goal_image.yaml``), its variants, the lift study's protocol
    (``fig6.finetune_config``, composed) and both kinds of cell with their records."""

    def __init__(self, cfg: DictConfig):
        f = cfg.fig6
        self.cfg, self.records, self.base_init = cfg, str(cfg.records), str(f.base)
        self.base = compose_config(CONFIG_DIR, "pretrain_goal_image", list(f.pretrain_overrides))
        self.variants = ablations.fig6_variants(list(f.mask_ratios), float(self.base.pretrain.mask_ratio))
        self.lift = compose_config(CONFIG_DIR, str(f.finetune_config), list(f.finetune_overrides))
        self.settings = study_settings(self.lift)
        gen = OmegaConf.to_container(self.base.data.generate, resolve=True)
        self.generate = {k: gen[k] for k in ("train", "heldout", "heldout_inter", "seed", "heldout_seed") if k in gen}
        self.pretext = dict(OmegaConf.to_container(f.pretext))
        self.pcells = fig6_table.pretrain_cells(self.variants, self.base_init)
        lc = self.lift
        self.fcells = fig6_table.finetune_cells(self.variants, self.records, self.base_init, list(lc.tasks),
                                                OmegaConf.to_container(lc.demo_task), int(lc.runs), int(lc.n_demos),
                                                int(lc.steps), int(lc.save_every))

    def pretrain_config(self, v: ablations.Variant, sources: dict | None):
        vcfg = ablations.variant_config(self.base, v, sources, Path(self.cfg.work) / "fig6" / "variants" / v.name)
        return OmegaConf.to_object(vcfg.pretrain)

    def pretrain_records(self) -> dict:
        """``{cell: record or None}``, each record checked against the settings the config asks for now
        (a no-OOPP variant's source weights from the pair counts its record holds)."""
        out = {}
        for c in self.pcells:
            rec = fig6_table.read_pretrain_record(self.records, c)
            if rec is not None:
                v = next(x for x in self.variants if x.name == c.variant)
                want = fig6_table.pretrain_settings(self.pretrain_config(v, rec["data"]["train"]), int(self.cfg.fig6.end_at),
                                                    PretextSpec(**self.pretext), self.generate)
                rec = fig6_table.read_pretrain_record(self.records, c, want)
            out[c] = rec
        return out

    def finetune_records(self) -> dict:
        return {c: fig6_table.read_finetune_record(self.records, self.lift.records, c, **self.settings) for c in self.fcells}


def fig6_pretrain(t: Fig6, todo: list) -> None:
    """The pretraining cells without a record: the pair sets generated (or resumed) once, then one cell
    per process, ``workers`` at a time."""
    from lavaman_rl.data.pairs import PairDataset
    from lavaman_rl.data.sim_pairs import generate_pair_sets

    cfg, data = t.cfg, t.base.data
    if data.pairs is not None:  # the user's own pair sets (data.pairs / data.heldout of the base)
        if data.heldout is None:
            raise ValueError("fig6: with data.pairs in fig6.pretrain_overrides, give data.heldout too (the pretext scores' pairs)")
        roots = {"train": str(data.pairs), "heldout": str(data.heldout)}
    else:
        gen = {**OmegaConf.to_container(data.generate, resolve=True), "workers": max(int(cfg.workers), 1)}
        roots = {k: str(v) for k, v in generate_pair_sets(gen, Path(cfg.work) / "fig6" / "data").items()}
    sources = PairDataset(roots["train"]).summary()
    jobs = []
    for c in todo:
        v = next(x for x in t.variants if x.name == c.variant)
        jobs.append((c, dict(records=t.records, work=str(Path(cfg.work) / "fig6"), pcfg=t.pretrain_config(v, sources),
                             pair_roots=roots, end_at=int(cfg.fig6.end_at), pretext=t.pretext, generate=t.generate,
                             threads=int(cfg.threads), switches=ablations.switches(v, sources))))

    def landed(i: int, rec: dict) -> None:
        g = rec["pretext"]["heldout"]["changed_gain_vs_copy_start"]
        print(f"fig 6 {todo[i].name}: changed-patch gain vs copy-start {100 * g:.1f} % "
              f"({sum(rec['wall_s'].values()) / 60:.1f} min)", flush=True)

    run_tasks(fig6_table.run_pretrain_cell_with, jobs, Executor(workers=max(int(cfg.workers), 1)),
              desc="fig 6 pretraining", on_result=landed)


def fig6(cfg: DictConfig) -> None:
    out = Path(cfg.records) / "fig6"
    t = Fig6(cfg)
    if cfg.action == "run":
        check_backbone_source(t.base_init, "fig6.base")
        precs = t.pretrain_records()
        todo = [c for c in select_cells(t.pcells, cfg.only) if precs[c] is None]
        if todo:
            fig6_pretrain(t, todo)
        ready = {c.variant for c, r in t.pretrain_records().items() if r is not None}
        recs = t.finetune_records()
        left = [c for c in select_cells(t.fcells, cfg.only) if recs[c] is None]
        waiting = [c for c in left if fig6_table.variant_of(c) not in ready]
        if waiting:
            print(f"fig 6: {len(waiting)} fine-tuning cells wait for their variant's pretraining cell", flush=True)
        todo_f = [c for c in left if c not in waiting]
        if any(c.backbone == fig6_table.BASE_ROW for c in todo_f):
            raise ValueError(f"fig 6: the base's fine-tuning cells are the lift study's records ({t.lift.records}); "
                             f"run recipes/lift_study.py for {[c.name for c in todo_f if c.backbone == fig6_table.BASE_ROW]}")
        demos_root = Path(cfg.demos_root) if cfg.demos_root else Path(cfg.work) / "demos"

        def landed(cells: list, recs_: list[dict]) -> None:
            for c, rec in zip(cells, recs_):
                print(f"fig 6 {c.name}: test {rec['test']['score']:.1f} (checkpoint {rec['checkpoint']})", flush=True)

        if todo_f:
            run_replicates(todo_f, out / "finetune", Path(cfg.work) / "fig6" / "finetune", demos_root, **t.settings,
                           n_val=int(t.lift.eval.n_val), n_test=int(t.lift.eval.n_test), mode=t.lift.mode,
                           threads=int(cfg.threads), workers=int(cfg.workers), on_result=landed)
    precs, frecs = t.pretrain_records(), t.finetune_records()
    if cfg.action == "status":
        st = fig6_table.status(t.pcells, t.fcells, precs, frecs)
        print("\n".join(lift_study.status_lines(st, int(cfg.workers), "fig 6 ")))
        return
    res = fig6_table.summarise(t.variants, list(t.lift.tasks), {c.variant: r for c, r in precs.items()}, frecs)
    st = fig6_table.status(t.pcells, t.fcells, precs, frecs)
    res["status"] = {k: v for k, v in st.items() if k != "rows"}
    res["config"] = {"fig6": OmegaConf.to_container(cfg.fig6), "finetune": {k: OmegaConf.to_container(t.lift[k])
                     if OmegaConf.is_config(t.lift[k]) else t.lift[k] for k in ("tasks", "runs", "n_demos", "steps",
                                                                                "save_every", "eval", "train", "records")}}
    write_json(res, out / "results.json")
    atomic_write_text(out / "table.md", ablations.markdown(res))
    if any(r["finished"] for r in res["variants"]):
        ablations.plot(res, out / "fig6.png")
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

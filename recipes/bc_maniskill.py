"""ManiSkill3 behaviour cloning on frozen LaVA-Man features, as a study of committed per-cell records:
PickCube, StackCube and PushCube from motion-planned demonstrations.

    python recipes/bc_maniskill.py                              # the embedded default (10 demos, 1 seed)
    python recipes/bc_maniskill.py action=status                # cells done / left, wall time and the estimate
    python recipes/bc_maniskill.py action=aggregate             # results.json, table.md, plots from the records
    python recipes/bc_maniskill.py control_mode=pd_ee_delta_pos action_coding=absolute obs_horizon=2 pred_horizon=16 \\
        act_horizon=8 "budgets=[30,100,300]" seeds=3 "methods=[pretrained,random,state_only]" \\
        records=docs/results/maniskill_bc work=$HOME/runs/maniskill   # the grasping study (docs/maniskill.md)

1. Demonstrations: ManiSkill's motion-planning solution of each task (``ManiSkillEnv.demo``: planned under
   ``pd_joint_pos``, replayed into ``control_mode`` when it is another controller) on scenes
   ``demos.seed0, ...`` until the largest budget is stored (``lavaman_rl.data.collect.collect_maniskill_demos``;
   ``<demos root>/<task>[@<control_mode>]/``, scenes already tried are never planned again).
2. Cells (``lavaman_rl.studies.maniskill_bc``): every method × budget × BC seed × task trains its MLP on
   the first ``n`` demonstrations, is chosen on ``eval.n_val`` val scenes and tested once on
   ``eval.n_test`` test scenes; each writes its record under ``records`` the moment it finishes.
3. ``aggregate``: per budget and method the success rates with rliable's run-episode intervals over the
   BC seeds, the paired differences between methods, ``table.md``, ``success.png`` (the largest budget)
   and ``curve.png`` (success against demonstrations), from the records alone.

Actions. The planner drives ``pd_joint_pos``; with it ``action_coding=joint_delta`` (default) makes the MLP
regress each arm target minus the joint's current position, standardised
(:class:`~lavaman_rl.modules.heads.mlp_policy.ActionCodec`); with an end-effector controller the actions
are normalised deltas already (``action_coding=absolute``). The state input is ``("observation", "state")``
(qpos, qvel and the task's non-privileged extras) less ``state_exclude``.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.data.collect import collect_maniskill_demos
from lavaman_rl.data.executors import Executor, run_tasks
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.modules.zoo import check_backbone_source
from lavaman_rl.studies import lift_study, maniskill_bc
from lavaman_rl.studies.replicates import select_cells, study_status
from lavaman_rl.train.configs import register_configs

register_configs()  # the trainers' config schemas (lavaman_rl.train.configs)

TITLES = {"PickCube-v1": "PickCube", "StackCube-v1": "StackCube", "PushCube-v1": "PushCube",
          "PullCube-v1": "PullCube", "PlaceSphere-v1": "PlaceSphere", "StackPyramid-v1": "StackPyramid",
          "PegInsertionSide-v1": "PegInsertionSide"}
PAIRS = [("pretrained", "random"), ("pretrained", "state_only"), ("random", "state_only")]


def study_cells(cfg: DictConfig, restrict: bool = True) -> list:
    cells = maniskill_bc.cells(list(cfg.methods), str(cfg.backbone_ckpt), list(cfg.tasks), list(cfg.budgets), int(cfg.seeds))
    return select_cells(cells, cfg.only) if restrict else cells


def settings(cfg: DictConfig) -> dict:
    """What every record is measured with (``maniskill_bc.run_cell``'s ``settings``)."""
    s = {k: OmegaConf.to_container(cfg[k]) if OmegaConf.is_config(cfg[k]) else cfg[k]
         for k in ("control_mode", "action_coding", "state_exclude", "obs_horizon", "pred_horizon", "act_horizon", "image_size",
                   "backbone_image_size", "pool", "random_init_seed", "bc")}
    e = cfg.eval
    return json.loads(json.dumps({**s, "n_val": int(e.n_val), "n_test": int(e.n_test),
                                  "max_steps": OmegaConf.to_container(e.max_steps) if OmegaConf.is_config(e.max_steps)
                                  else e.max_steps}))


def records_of(cfg: DictConfig, cells: list) -> dict:
    s = settings(cfg)
    return {c: maniskill_bc.read_record(cfg.records, c, s) for c in cells}


def collect(cfg: DictConfig, todo: list) -> None:
    """The demonstrations the cells left need: per task, the largest budget among them."""
    root = Path(cfg.demos.root) if cfg.demos.root else Path(cfg.work) / "demos"
    for task in dict.fromkeys(c.task for c in todo):
        n = max(c.n_demos for c in todo if c.task == task)
        rep = collect_maniskill_demos(task, maniskill_bc.demo_dir(root, task, cfg.control_mode), n, cfg.image_size,
                                      cfg.demos.seed0, cfg.demos.max_tries, executor=Executor(workers=max(int(cfg.workers), 1)),
                                      control_mode=cfg.control_mode)
        print(f"{task}: {rep['saved']} demos from {rep['tried']} scenes tried; failures {rep['failures']}", flush=True)
        if rep["saved"] < n:
            raise RuntimeError(f"{task}: only {rep['saved']} of {n} demos after {rep['tried']} scenes (raise demos.max_tries)")


def run(cfg: DictConfig) -> None:
    """Budget by budget, smallest first: the demonstrations its cells need, then its cells (``workers`` at a
    time), so the small budgets' results land before the large budgets' demonstrations are planned."""
    if cfg.backbone_ckpt is not None and any(m != "state_only" for m in cfg.methods):
        check_backbone_source(cfg.backbone_ckpt, "backbone_ckpt")  # before any demo is planned or policy trained
    maniskill_bc.check_settings(settings(cfg))
    recs = records_of(cfg, study_cells(cfg))
    root = Path(cfg.demos.root) if cfg.demos.root else Path(cfg.work) / "demos"
    kwargs = dict(records=str(cfg.records), demos_root=str(root), settings=settings(cfg), threads=int(cfg.threads),
                  rrd=str(Path(cfg.work) / "rollouts") if cfg.record else None)
    for n in sorted({c.n_demos for c in recs}):
        todo = [c for c, r in recs.items() if r is None and c.n_demos == n]
        if not todo:
            continue
        collect(cfg, todo)

        def landed(i: int, rec: dict, todo=todo) -> None:
            print(f"{todo[i].name}: test {rec['test']['success']:.1f} % (step {rec['checkpoint']}, "
                  f"{sum(rec['wall_s'].values()) / 60:.1f} min)", flush=True)
            aggregate(cfg)

        run_tasks(maniskill_bc.run_cell_with, [(c, kwargs) for c in todo], Executor(workers=max(int(cfg.workers), 1)),
                  desc=f"maniskill cells, {n} demos", on_result=landed)


def aggregate(cfg: DictConfig) -> dict:
    cells = study_cells(cfg, restrict=False)
    recs = records_of(cfg, cells)
    pairs = [p for p in PAIRS if p[0] in cfg.methods and p[1] in cfg.methods]
    res = maniskill_bc.summarise(recs, list(cfg.tasks), pairs)
    st = study_status(cells, recs, lambda c: (c.task, c.n_demos))
    res["status"] = {k: v for k, v in st.items() if k != "rows"}
    res["settings"] = settings(cfg)
    out = Path(cfg.records)
    write_json(res, out / "results.json")
    atomic_write_text(out / "table.md", maniskill_bc.results_table(res, TITLES))
    if res["budgets"]:
        maniskill_bc.plot_success(res, out / "success.png", TITLES)
        maniskill_bc.plot_curve(res, out / "curve.png", TITLES)
    return res


@hydra.main(config_path="config", config_name="bc_maniskill", version_base=None)
def main(cfg: DictConfig) -> None:
    if cfg.action not in ("run", "status", "aggregate"):
        raise ValueError(f"action: expected run, status or aggregate, got {cfg.action!r}")
    if cfg.action == "run":
        run(cfg)
    if cfg.action == "status":
        cells = study_cells(cfg, restrict=False)
        st = study_status(cells, records_of(cfg, cells), lambda c: (c.task, c.n_demos))
        print("\n".join(lift_study.status_lines(st, int(cfg.workers), "")))
        return
    res = aggregate(cfg)
    print(maniskill_bc.results_table(res, TITLES))


if __name__ == "__main__":
    main()

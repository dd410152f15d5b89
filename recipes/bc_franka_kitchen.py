"""Franka Kitchen behaviour cloning on frozen LaVA-Man features (paper Table 3b, appendix "Franka Kitchen").

    python recipes/bc_franka_kitchen.py                       # embedded default, ~15 min on 2 CPU cores
    python recipes/bc_franka_kitchen.py backbone_ckpt=DIR     # backbone from a save_lavaman directory

Steps (each reused when ``out`` already holds it):

1. demonstrations: scripted-expert demos per task (``envs/kitchen_expert.py``) in a DemoStore, or R3M's
   pickles imported from ``demos.r3m_root``;
2. backbone: ``backbone_ckpt``, else a quick ``tiny`` goal-image pretraining (``lavaman_rl.train.pretrain``)
   on kitchen (start, goal, instruction) pairs: start = first frame and evenly spaced frames of each
   demo, goal = its last frame; the baseline is the same architecture randomly initialised;
3. per backbone × task × view × seed: frozen features of the demo frames (``LavaManTransform``), the
   BatchNorm → 256 → 256 → 9 MLP on embedding ⊕ 9-D proprio, MSE / Adam 1e-3 / batch 32, evaluation
   rollouts every ``bc.eval_every`` steps;
4. ``results.json`` (per-run curves + the table), ``success.png``, ``rollouts.rrd``, ``metrics.jsonl``,
   and the Table 3(b) layout printed.

``rollouts.rrd`` (Rerun viewer 0.23.x) holds the first ``eval.record`` episodes of every run's final
evaluation trained in this invocation, at ``<backbone>/<task>/seed<s>/ep<k>`` (``k`` counts over the
policy cameras: ``views[v] × record + i``): both cameras, the 9 action components, success and the
instruction, on the timelines ``step`` (within the episode) and ``trial`` (episode count); its layout
(:func:`~lavaman_rl.viz.blueprints.kitchen_blueprint`, sent when the runs end) has a tab per task with a
column per backbone and the task's success plot.
"""

from __future__ import annotations

import dataclasses
import json
import re
import time
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf

from lavaman_rl.data.bc_samples import bc_dataset
from lavaman_rl.data.kitchen_demos import (
    demo_image_key, generate_kitchen_demos, import_r3m_demos, task_demos,
)
from lavaman_rl.data.executors import Executor
from lavaman_rl.data.pairs import PairWriter
from lavaman_rl.evaluate.kitchen import (
    TABLE_COLUMNS, KitchenEvaluator, backbone_lift, kitchen_table, plot_success, summarise_runs,
)
from lavaman_rl.evaluate.tables import write_json
from lavaman_rl.modules import load_lavaman, random_like
from lavaman_rl.modules.zoo import check_backbone_source
from lavaman_rl.modules.heads.mlp_policy import make_mlp_policy
from lavaman_rl.train.bc import train_bc
from lavaman_rl.train.configs import register_configs
from lavaman_rl.train.pretrain import pretrain
from lavaman_rl.transforms import LavaManTransform
from lavaman_rl.viz.blueprints import KitchenEpisode, kitchen_blueprint
from lavaman_rl.viz.rerun_log import RerunLog
from lavaman_rl.threads import set_threads


def get_demos(cfg: DictConfig, out: Path):
    root = Path(cfg.demos.root) if cfg.demos.root else out / "demos"
    if cfg.demos.r3m_root:
        return import_r3m_demos(cfg.demos.r3m_root, root, tasks=list(cfg.tasks), num_demos=cfg.demos.per_task)
    views = ("left_cap", "right_cap")  # both views are stored: the recorder and pretraining use them
    return generate_kitchen_demos(root, tasks=list(cfg.tasks), per_task=cfg.demos.per_task, views=views,
                                  seed=cfg.demos.seed, noise=cfg.demos.noise, executor=Executor.from_cfg(cfg.demos),
                                  seeds_per_task=int(cfg.demos.get("seeds_per_task", 5)))


def write_pairs(store, cfg: DictConfig, root: Path) -> None:
    """Kitchen pretraining pairs: (frame t, last frame, instruction) for evenly spaced t of every demo."""
    if (root / "done").exists():
        return
    with PairWriter(root) as w:
        for task in cfg.tasks:
            for steps, meta in task_demos(store, task, cfg.demos.per_task):
                T = steps.batch_size[0]
                ts = sorted({round(i * (T - 1) / (2 * cfg.starts_per_demo)) for i in range(cfg.starts_per_demo)})
                for view in meta["views"]:
                    imgs = steps.get(demo_image_key(view))
                    for t in ts:
                        w.add(imgs[t], imgs[T - 1], meta["instruction"], source="kitchen")
    (root / "done").write_text("ok\n")


def get_backbone(cfg: DictConfig, store, out: Path):
    if cfg.backbone_ckpt:
        return load_lavaman(cfg.backbone_ckpt), f"LaVA-Man ({Path(cfg.backbone_ckpt).name})"
    p = cfg.pretrain
    model_dir = out / "pretrain" / "model"
    if not (model_dir / "config.json").is_file():
        write_pairs(store, cfg, out / "pairs")
        pretrain(OmegaConf.to_object(p), out / "pairs", out / "pretrain")
    return load_lavaman(model_dir), f"LaVA-Man {p.preset} (kitchen pretraining, {p.steps} steps)"


def run_one(cfg, name, model, task, view, seed, store, feats, evaluators, log, trial, runs_dir: Path):
    """One BC run (reused when its JSON exists) → ``(run, next trial, recorded episodes)``."""
    slug = re.sub(r"[^A-Za-z0-9]+", "_", name).strip("_")
    path = runs_dir / f"{slug}__{task}__{view}__s{seed}.json"
    key = (name, task, view)
    if path.is_file():
        return json.loads(path.read_text()), trial, []
    demos = task_demos(store, task, cfg.demos.per_task)
    if key not in feats:
        tr = LavaManTransform(model, pool=cfg.pool)
        feats[key] = bc_dataset(demos, tr, demo_image_key(view))
        evaluators[key] = KitchenEvaluator(model, task, view, pool=cfg.pool)
    ev = evaluators[key]
    torch.manual_seed(seed)
    policy = make_mlp_policy(feats[key].get(("lavaman", "embedding")).shape[-1])
    bc = dataclasses.replace(OmegaConf.to_object(cfg.bc), seed=seed)
    state = {"trial": trial, "recorded": []}

    def evaluate(pol, step):
        final = step == bc.steps
        res = ev.evaluate(pol, cfg.eval.episodes, seed=1000 * seed + step, log=log if final else None,
                          log_prefix=f"{slug}/{task}/seed{seed}", trial=state["trial"],
                          record=cfg.eval.record if final else 0,
                          first_episode=list(cfg.views).index(view) * cfg.eval.record,
                          log_name=f"{name}, seed {seed}, {view} policy")
        state["trial"] = res.pop("trial")
        state["recorded"] += [KitchenEpisode(task, name, p, n) for p, n in res.pop("recorded")]
        return res

    rows = train_bc(policy, feats[key], bc, evaluate=evaluate, metrics_path=Path(cfg.out) / "metrics.jsonl",
                    desc=f"{slug}:{task}:{view}:{seed}")
    run = {"backbone": name, "task": task, "view": view, "seed": seed, "demos": len(demos),
           "evals": [{"step": r["step"], "success": r["success"], "loss": r["loss"], "outcomes": r["outcomes"]}
                      for r in rows]}
    write_json(run, path)
    return run, state["trial"], state["recorded"]


register_configs()  # pretrain/base, bc/base: the schemas of the `pretrain` and `bc` nodes


@hydra.main(config_path="config", config_name="bc_franka_kitchen", version_base=None)
def main(cfg: DictConfig) -> None:
    t0 = time.time()
    set_threads(int(cfg.threads))
    if cfg.backbone_ckpt:  # checked before any demo is generated or policy trained
        check_backbone_source(cfg.backbone_ckpt, "backbone_ckpt")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    store = get_demos(cfg, out)
    t_demos = time.time() - t0
    model, name = get_backbone(cfg, store, out)
    backbones = {}
    if "pretrained" in cfg.methods:
        backbones[name] = model.eval()
    if cfg.random_baseline and "random" in cfg.methods:
        backbones["random init"] = random_like(model, 12345)
    t_backbone = time.time() - t0 - t_demos
    runs_dir = out / "runs"
    runs_dir.mkdir(exist_ok=True)
    log = RerunLog(out / cfg.rrd, app_id="lavaman_bc_franka_kitchen")
    trial, runs, recorded = 0, [], []
    try:
        for bname, m in backbones.items():
            feats, evaluators = {}, {}
            for task in cfg.tasks:
                for view in cfg.views:
                    for seed in cfg.seeds:
                        run, trial, episodes = run_one(cfg, bname, m, task, view, int(seed), store, feats, evaluators,
                                                       log, trial, runs_dir)
                        runs.append(run)
                        recorded += episodes
                        print(f"[{bname}] {task} {view} seed {seed}: success per eval "
                              f"{[round(e['success'], 1) for e in run['evals']]}", flush=True)
            for ev in evaluators.values():
                ev.close()
    finally:
        log.send(kitchen_blueprint(recorded, titles=TABLE_COLUMNS))
        log.close()
    summary = summarise_runs(runs)
    table = kitchen_table(summary)
    wall = time.time() - t0
    results = {
        "config": OmegaConf.to_container(cfg, resolve=True), "summary": summary, "table": table, "runs": runs,
        "wall_time_s": {"total": wall, "demos": t_demos, "backbone": t_backbone},
    }
    pretrained = [b for b in summary if b != "random init"]
    if "random init" in summary and len(pretrained) == 1 and all("final_interval" in summary[b] for b in summary):
        results["lift"] = {"backbone": pretrained[0], "over": "random init",
                           **backbone_lift(runs, pretrained[0], "random init")}
    write_json(results, out / "results.json")
    plot_success(runs, out / "success.png")
    print("\nFranka Kitchen success (%), layout of paper Table 3(b); max = best evaluation (R3M's report), "
          f"final = last evaluation; mean over views {list(cfg.views)} x seeds {list(cfg.seeds)}, "
          f"{cfg.eval.episodes} rollouts per evaluation\n")
    print(table)
    if "lift" in results:
        lf = results["lift"]
        print(f"lift {lf['backbone']} − random init (final evaluation, average): {lf['delta']:+.1f} "
              f"[{lf['delta_interval'][0]:.1f}, {lf['delta_interval'][1]:.1f}]")
    print(f"wall time {wall / 60:.1f} min; wrote {out / 'results.json'}, {out / 'success.png'}, {out / cfg.rrd}")


if __name__ == "__main__":
    main()

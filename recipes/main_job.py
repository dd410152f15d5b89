"""The end-to-end main job (``make demo``): pretraining helps fine-tuning, on the embedded default.

    python recipes/main_job.py                       # everything under runs/main_job
    python recipes/main_job.py out=/tmp/mj eval.n_test=100 finetune.steps=2000 n_demos=100

Stages (each reuses its outputs when present, so an interrupted run resumes):

1. ``n_demos`` oracle demonstrations per demo task (train seeds) → ``out/demos/<task>`` (DemoStore);
2. goal-image pairs (first / last frame of every completed sub-goal + instruction) of oracle episodes
   from the pretraining seed range (``pretrain_seed`` on, never a fine-tuning scene) → ``out/pairs``;
3. a short pretraining of the CPU backbone shape on those pairs (``lavaman_rl.train.pretrain``) →
   ``out/pretrain/model`` (the ``lavaman`` row; ``no_language``: the same with empty instructions);
4. per method: affordance fine-tuning of one model on the demonstrations of every task (an
   unseen-class task trains on its seen-class twin's, ``demo_task``), the checkpoint chosen on val
   seeds, test episodes → ``out/finetune/<method>/``. ``shipped`` starts from the shipped
   ``tiny-tabletop`` weights (24k pairs, model card), ``lavaman`` from stage 3, ``scratch``
   from a random init of the same network;
5. ``out/results.json`` ({method: {task: {score, score_interval, success_rate, n_episodes}, average:
   {score, score_interval, ...}}, plus ``lift``: every method minus scratch with its interval),
   ``out/table.md`` (paper Tables 1/2 layout), ``out/results.png`` (scores with intervals + fine-tuning
   loss curves), ``out/rollouts_<method>.rrd`` and ``out/summary.json`` (stage timings).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from lavaman_rl.data.collect import collect_oracle_demos
from lavaman_rl.data.executors import Executor
from lavaman_rl.evaluate.tables import average_interval, lift, markdown_tables, plot_results, write_json, write_results
from lavaman_rl.evaluate.tabletop import split_episode_scores
from lavaman_rl.train.finetune_eval import finetune_and_evaluate
from lavaman_rl.core.metrics_log import read_metrics
from lavaman_rl.train.pretrain import pretrain
from lavaman_rl.train.configs import register_configs
from lavaman_rl.data.sim_pairs import generate_sim_pairs
from lavaman_rl.threads import set_threads

register_configs()  # the trainers' config schemas (lavaman_rl.train.configs)

LABELS = {
    "shipped": "LaVA-Man (shipped tiny-tabletop)",
    "lavaman": "LaVA-Man (pretrained here)",
    "scratch": "No pre-training",
    "no_language": "Pretrained here w/o language",
}


def demo_tasks(cfg: DictConfig) -> list[str]:
    """The tasks whose demonstrations fine-tuning reads (each evaluated task's ``demo_task``)."""
    dt = OmegaConf.to_container(cfg.get("demo_task") or {})
    return list(dict.fromkeys(dt.get(t, t) for t in cfg.tasks))


def stage_demos(cfg: DictConfig, out: Path) -> dict:
    return {t: collect_oracle_demos(t, "train", int(cfg.n_demos), out / "demos" / t, mode=cfg.mode)
            for t in demo_tasks(cfg)}


def stage_pairs(cfg: DictConfig, root: Path) -> Path:
    """Sub-goal pairs of ``pretrain_episodes`` oracle episodes per task from ``pretrain_seed`` on (resumes)."""
    generate_sim_pairs(root, root.parent / "pretrain_demos", OmegaConf.to_container(cfg.pretrain_episodes),
                       seed=int(cfg.pretrain_seed), executor=Executor(workers=1, progress=True))
    return root


def stage_pretrain(cfg: DictConfig, pairs: Path, run: Path, language: bool = True) -> Path:
    model = run / "model"
    summary = run / "summary.json"
    if (model / "config.json").is_file() and summary.is_file() and json.loads(summary.read_text()).get("finished"):
        return model
    pc = OmegaConf.to_object(cfg.pretrain)
    pc.model_overrides = {**OmegaConf.to_container(cfg.model.overrides), **pc.model_overrides}
    pc.language = language
    pretrain(pc, pairs, run)
    return model


def lift_over(mine: dict[str, list[float]], base: dict[str, list[float]]) -> dict:
    """Per task and on the average: ``tables.lift`` of ``mine`` over ``base`` ({task: episode scores})."""
    return {**{t: lift([mine[t]], [base[t]]) for t in mine}, "average": lift(list(mine.values()), list(base.values()))}


def run(cfg: DictConfig) -> dict:
    t_start = time.time()
    set_threads(int(cfg.threads))
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    methods = list(cfg.methods)
    unknown = sorted(set(methods) - set(LABELS))
    if unknown:
        raise ValueError(f"methods: unknown {unknown}; expected some of {sorted(LABELS)}")
    times: dict[str, float] = {}

    t = time.time()
    stores = stage_demos(cfg, out)
    times["demos"] = time.time() - t

    inits: dict[str, str | None] = {"scratch": None, "shipped": cfg.shipped_weights}
    t = time.time()
    if "lavaman" in methods or "no_language" in methods:
        pairs = stage_pairs(cfg, out / "pairs")
    if "lavaman" in methods:
        inits["lavaman"] = str(stage_pretrain(cfg, pairs, out / "pretrain"))
    if "no_language" in methods:
        inits["no_language"] = str(stage_pretrain(cfg, pairs, out / "pretrain_nolang", language=False))
    times["pretrain"] = time.time() - t

    tasks = list(cfg.tasks)
    ft = OmegaConf.to_object(cfg.finetune)
    results, curves, scores = {}, {}, {}
    for m in methods:
        t = time.time()
        res = finetune_and_evaluate(
            m, tasks, list(stores.values()), out / "finetune" / m, ft, init=inits[m],
            preset=cfg.model.preset, image_size=tuple(cfg.model.image_size),
            model_overrides=OmegaConf.to_container(cfg.model.overrides),
            n_val=int(cfg.eval.n_val), n_test=int(cfg.eval.n_test), select_on_val=bool(cfg.eval.select_on_val),
            mode=cfg.mode, rrd_path=out / f"rollouts_{m}.rrd", max_episodes=int(cfg.n_demos),
        )
        times[f"finetune+eval {m}"] = time.time() - t
        scores[m] = {t: split_episode_scores(out / "finetune" / m, t) for t in tasks}
        res["average"]["score_interval"] = list(average_interval(list(scores[m].values())))
        results[LABELS[m]] = res
        curves[LABELS[m]] = [(r["step"], r["loss"]) for r in read_metrics(out / "finetune" / m)]

    lift = {LABELS[m]: lift_over(scores[m], scores["scratch"]) for m in methods if m != "scratch" and "scratch" in methods}
    table = markdown_tables(results)
    write_results(out, {**results, "lift": lift}, table)
    plot_results(results, out / "results.png", curves=curves)
    times["total"] = time.time() - t_start
    write_json({"seconds": times, "methods": methods, "tasks": tasks, "n_demos": int(cfg.n_demos),
                "n_test": int(cfg.eval.n_test), "config": OmegaConf.to_container(cfg)}, out / "summary.json")
    print("\n" + table)
    for name, per in lift.items():
        a = per["average"]
        print(f"lift of {name} over scratch, average: {a['delta']:+.1f} [{a['delta_interval'][0]:+.1f}, "
              f"{a['delta_interval'][1]:+.1f}]")
    print(f"wall time this run: {times['total'] / 60:.1f} min ({', '.join(f'{k} {v:.0f}s' for k, v in times.items())})")
    print(f"results: {out / 'results.json'}  plot: {out / 'results.png'}")
    for m in methods:
        print(f"rollouts ({LABELS[m]}): rerun {out / f'rollouts_{m}.rrd'}")
    return results


@hydra.main(version_base=None, config_path="config", config_name="main_job")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()

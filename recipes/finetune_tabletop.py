"""Fine-tune the affordance head (+ backbone) on tabletop demonstrations and evaluate it.

    python recipes/finetune_tabletop.py out=runs/ft tasks='[put-block-in-bowl]' n_demos=100 train.steps=1000
    python recipes/finetune_tabletop.py init=runs/pretrain/model method=lavaman
    python recipes/finetune_tabletop.py init=null method=scratch          # paper's "No pre-training" row
    python recipes/finetune_tabletop.py train.place_head=transport method=transport   # CLIPort's place head

The scratch backbone's shape is ``model`` (``config/backbone/tiny_cpu.yaml``, the CPU pretraining
preset's shape, so scratch and pretrained runs build the same network).

Writes ``out/checkpoints/step_*`` (safetensors), ``out/metrics.jsonl``, ``out/val.json``,
``out/results.json`` ({task: {score, success_rate, n_episodes}}, average), ``out/table.md`` and
``out/eval.rrd`` (open with ``rerun out/eval.rrd``). Re-running resumes every stage.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf


from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.core.metrics_log import make_logger
from lavaman_rl.data.collect import collect_oracle_demos
from lavaman_rl.evaluate.tables import markdown_tables
from lavaman_rl.train.finetune_eval import finetune_and_evaluate
from lavaman_rl.train.configs import register_configs
from lavaman_rl.threads import set_threads

register_configs()  # the trainers' config schemas (lavaman_rl.train.configs)


def demo_stores(tasks: list[str], root: Path, n: int, mode: str) -> list:
    """One DemoStore per task under ``root/<task>``, topped up to ``n`` episodes with the oracle."""
    return [collect_oracle_demos(t, "train", n, root / t, mode=mode) for t in tasks]


def run(cfg: DictConfig) -> dict:
    set_threads(int(cfg.threads))
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    tasks = list(cfg.tasks)
    root = Path(cfg.demos_root) if cfg.demos_root else out / "demos"
    stores = demo_stores(tasks, root, int(cfg.n_demos), cfg.mode)
    res = finetune_and_evaluate(
        cfg.method, tasks, stores, out, OmegaConf.to_object(cfg.train),
        init=cfg.init, preset=cfg.model.preset, text_encoder=cfg.model.text_encoder,
        image_size=tuple(cfg.model.image_size),
        model_overrides=OmegaConf.to_container(cfg.model.overrides) if cfg.model.overrides else None,
        n_val=int(cfg.eval.n_val), n_test=int(cfg.eval.n_test), select_on_val=bool(cfg.eval.select_on_val),
        mode=cfg.mode, rrd_path=out / "eval.rrd" if cfg.eval.rerun else None,
        logger=make_logger(cfg.get("logger"), out, cfg.method),
    )
    table = markdown_tables({cfg.method: res})
    atomic_write_text(out / "table.md", table)
    print(table)
    if cfg.eval.rerun:
        print(f"rollouts: rerun {out / 'eval.rrd'}")
    return res


@hydra.main(version_base=None, config_path="config", config_name="finetune_tabletop")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()

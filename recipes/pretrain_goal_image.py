"""Goal-image pretraining recipe (paper Sec. 3.1; Setup "Pre-training datasets").

    python recipes/pretrain_goal_image.py                                   # embedded CPU default
    python recipes/pretrain_goal_image.py out=runs/pt data.pairs=PAIRS pretrain_preset=b16
    torchrun --nproc_per_node=2 recipes/pretrain_goal_image.py out=runs/ddp  # DDP (gloo on CPU)
    python recipes/pretrain_goal_image.py pretrain.fusion=false              # paper Fig. 6 ablations
    python recipes/pretrain_goal_image.py generate_only=true data.generate.executor=ray data.generate.ray.address=auto

With ``data.pairs=null`` (default) the recipe first rolls out oracle demonstrations of the tabletop /
OOPP tasks in ``data.generate`` (train split for training, val split for held-out scenes) and keeps
one pair per completed sub-goal, then trains, evaluates the pretext task and writes the run
directory (see ``lavaman_rl/train/pretrain.py``). Re-running with the same ``out`` resumes.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from lavaman_rl.core.metrics_log import make_logger
from lavaman_rl.train.configs import register_configs
from lavaman_rl.train.pretrain import PretrainConfig, init_distributed, pretrain
from lavaman_rl.data.sim_pairs import generate_pair_sets

register_configs()  # pretrain/base: the schema of the `pretrain` node


def pretrain_config(cfg: DictConfig) -> PretrainConfig:
    """The recipe's ``pretrain`` node (schema ``pretrain/base``) as a :class:`PretrainConfig`."""
    return OmegaConf.to_object(cfg.pretrain)


def simulator_pairs(cfg: DictConfig, out: Path) -> dict[str, Path]:
    """Generate (or resume generating) the embedded pair sets under ``out/data``
    (``lavaman_rl.data.sim_pairs.generate_pair_sets`` of ``data.generate``). Returns ``{set name: pair root}``."""
    roots = generate_pair_sets(cfg.data.generate, out / "data")
    print(f"simulator pairs per source: {json.loads((out / 'data' / 'generation.json').read_text())['pairs_per_source']}")
    return roots


@hydra.main(config_path="config", config_name="pretrain_goal_image", version_base=None)
def main(cfg: DictConfig) -> dict:
    out = Path(cfg.out)
    d = init_distributed()
    pairs, heldout = cfg.data.pairs, cfg.data.heldout
    if d.main:
        out.mkdir(parents=True, exist_ok=True)
    extra_heldout = {}
    if pairs is None:
        if d.main:
            simulator_pairs(cfg, out)
        if d.world > 1:
            import torch.distributed as dist

            dist.barrier()
        pairs, heldout = out / "data" / "pairs_train", out / "data" / "pairs_heldout"
        if cfg.data.generate.get("heldout_inter"):
            extra_heldout["heldout_inter"] = out / "data" / "pairs_heldout_inter"
    if cfg.get("generate_only", False):
        return {"pairs": str(pairs), "heldout": str(heldout)}
    pcfg = pretrain_config(cfg)
    if d.main:
        (out / "recipe.yaml").write_text(OmegaConf.to_yaml(cfg))
    logger = make_logger(cfg.get("logger"), out, "pretrain") if d.main else None
    summary = pretrain(pcfg, pairs, out, heldout_root=heldout, extra_heldout=extra_heldout, logger=logger)
    if d.main:
        pt = summary.get("pretext")
        print(f"run dir: {out}")
        print(f"train loss: {summary.get('first_loss', float('nan')):.4f} (step 1) -> {summary['last_loss']:.4f} (step {summary['step']})")
        if pt:
            print(f"held-out masked-patch MSE ({pt['n_pairs']} pairs): model {pt['model_mse']:.4f}, "
                  f"copy-start {pt['copy_start_mse']:.4f}, shuffled instruction {pt['shuffled_instruction_mse']:.4f}")
    if d.owns_group:
        import torch.distributed as dist

        dist.destroy_process_group()
    return summary


if __name__ == "__main__":
    main()

"""The ablations of paper Fig. 6: each pretraining switch off in turn, scored on the pretext task and by
tabletop fine-tuning.

    python recipes/ablations.py                                   # every variant in turn, then the outputs
    python recipes/ablations.py variant=no_fusion                 # one variant only (a sweep's job)
    python recipes/ablations.py -m variant=base,no_fusion,no_oopp,symmetric_mask,mask_0.5,mask_0.75,mask_0.9
    python recipes/ablations.py -m hydra/launcher=slurm hydra.launcher.partition=gpu variant=base,no_fusion
    python recipes/ablations.py aggregate_only=true               # results.json, table.md, ablations.png
    python recipes/ablations.py dry_run=true                      # the plan only (out/plan.json)

Every variant is the pretraining recipe's config (``pretrain.config`` composed with
``pretrain.overrides``) with one switch changed (``lavaman_rl.studies.ablations.fig6_variants``),
its ``pretrain`` node a ``PretrainConfig``, trained by
``lavaman_rl.train.pretrain.pretrain`` on the shared pair set in ``out/data`` (generated once by
``lavaman_rl.data.sim_pairs.generate_pair_sets`` when ``data.pairs`` is null). Then its model is scored on the held-out
pairs and fine-tuned per ``finetune.tasks`` (``lavaman_rl.studies.data_efficiency.run_cell``).
Variants share ``out``: the jobs of a sweep take turns building the shared data (a file lock), each
writes only ``out/variants/<name>`` and its fine-tuning cells, and ``aggregate_only=true`` collects them.
A rerun skips finished variants and resumes unfinished ones.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from lavaman_rl.atomic import atomic_write_text
from lavaman_rl.evaluate.pretext_metrics import PretextSpec
from lavaman_rl.studies.ablations import (BASE, FinetuneSpec, Study, Variant, aggregate, config_diff,
                                           exclusive, fig6_variants, read_variant, run_variant, select_variants,
                                           switches, variant_config, write_outputs)
from lavaman_rl.data.sim_pairs import generate_pair_sets
from lavaman_rl.train.configs import compose_config, register_configs

register_configs()  # the trainers' config schemas (lavaman_rl.train.configs)

RECIPES = Path(__file__).resolve().parent


def study_variants(cfg: DictConfig, base: DictConfig) -> list:
    """The study's variants (``variants``; every Fig. 6 one when null)."""
    every = fig6_variants(list(cfg.mask_ratios), float(base.pretrain.mask_ratio))
    return select_variants(every, list(cfg.variants) if cfg.variants is not None else None)


def shared_data(cfg: DictConfig, base: DictConfig, out: Path) -> dict:
    """Build (under a lock, once per study) the training / held-out pairs and the fine-tuning demos.
    Returns ``{"pairs", "heldout", "extra_heldout"}`` as the pretraining recipe would use them."""
    with exclusive(out / ".data.lock"):
        extra = {}
        if base.data.pairs is None:
            g = base.data.generate
            spec = OmegaConf.to_container(g, resolve=True)
            done = out / "data" / "ablations_data.json"
            if not (done.is_file() and json.loads(done.read_text()) == spec):
                generate_pair_sets(base.data.generate, out / "data")
                atomic_write_text(done, json.dumps(spec, indent=1))
            pairs, heldout = out / "data" / "pairs_train", out / "data" / "pairs_heldout"
            if g.get("heldout_inter"):
                extra["heldout_inter"] = str(out / "data" / "pairs_heldout_inter")
        else:
            pairs, heldout = Path(base.data.pairs), (Path(base.data.heldout) if base.data.heldout else None)
        f = cfg.finetune
        if f.tasks:
            from lavaman_rl.data.collect import collect_oracle_demos

            demos = Path(f.demos_root) if f.demos_root else out / "demos"
            for task in f.tasks:
                collect_oracle_demos(task, "train", int(f.n_demos), demos / task, mode=f.mode)
    return {"pairs": pairs, "heldout": heldout, "extra_heldout": extra}


def backbone_shape(base: DictConfig) -> dict:
    """The pretrained network's shape (``run_cell``'s ``model``) from the pretraining config's ``pretrain`` node."""
    p = OmegaConf.to_container(base.pretrain, resolve=True)
    return {"preset": p["preset"], "image_size": list(p["image_size"]), "text_encoder": p["text_encoder"],
            "overrides": p["model_overrides"]}


def make_study(cfg: DictConfig, base: DictConfig, out: Path, data: dict) -> Study:
    f = cfg.finetune
    ft = FinetuneSpec(tasks=list(f.tasks), n_demos=int(f.n_demos), steps=int(f.steps), save_every=int(f.save_every),
                      n_val=int(f.n_val), n_test=int(f.n_test), n_train_scenes=int(f.n_train_scenes), mode=f.mode,
                      train=OmegaConf.to_container(f.train, resolve=True),
                      model=backbone_shape(base))
    return Study(out, data["pairs"], data["heldout"], data["extra_heldout"],
                 demos_root=Path(f.demos_root) if f.demos_root else None,
                 pretext=PretextSpec(**OmegaConf.to_container(cfg.pretext, resolve=True)), finetune=ft,
                 threads=int(cfg.threads) if cfg.threads else torch.get_num_threads())


def plan(cfg: DictConfig, base: DictConfig, variants: list, out: Path) -> dict:
    """``out/plan.json``: every variant's switches and its config difference from the base."""
    same = out / "variants" / "<name>" / "pretrain"  # one out for both sides: the difference is the switch alone
    base_cfg = variant_config(base, Variant(BASE, "base", ("strategy",)), None, same)
    rows = []
    for v in variants:
        if v.drop_sources:
            sw = {**v.set, "pretrain.source_weights": f"0 for {list(v.drop_sources)}, the pair count for every other source"}
            diff = {"pretrain.source_weights": [None, sw["pretrain.source_weights"]]}
        else:
            sw = v.set
            diff = {k: list(d) for k, d in config_diff(base_cfg, variant_config(base, v, None, same)).items()}
        rows.append({"name": v.name, "label": v.label, "axes": list(v.axes), "switches": sw, "differs_from_base": diff,
                     "out": str(out / "variants" / v.name)})
    res = {"variants": rows, "pretrain_overrides": list(cfg.pretrain.overrides),
           "finetune": OmegaConf.to_container(cfg.finetune, resolve=True)}
    atomic_write_text(out / "plan.json", json.dumps(res, indent=1, default=str))
    return res


def outputs(cfg: DictConfig, variants: list, out: Path) -> dict:
    res = aggregate({v.name: read_variant(out, v.name) for v in variants}, variants, list(cfg.finetune.tasks))
    res["config"] = OmegaConf.to_container(cfg, resolve=True)
    write_outputs(res, out)
    return res


def run(cfg: DictConfig) -> dict:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    base = compose_config(RECIPES / "config", cfg.pretrain.config, list(cfg.pretrain.overrides))
    variants = study_variants(cfg, base)
    todo = select_variants(variants, [cfg.variant]) if cfg.variant is not None else variants
    if cfg.dry_run:
        res = plan(cfg, base, todo, out)
        print(json.dumps(res["variants"], indent=1, default=str))
        return res
    if not cfg.aggregate_only:
        data = shared_data(cfg, base, out)
        if cfg.data_only:
            return {k: str(v) for k, v in data.items()}
        from lavaman_rl.data.pairs import PairDataset

        study = make_study(cfg, base, out, data)
        sources = PairDataset(study.pairs).summary()
        bar = tqdm(todo, desc="variants", dynamic_ncols=True)
        for v in bar:
            bar.set_postfix_str(v.name)
            vcfg = variant_config(base, v, sources, study.variant_dir(v.name) / "pretrain")
            atomic_write_text(study.variant_dir(v.name) / "recipe.yaml", OmegaConf.to_yaml(vcfg))
            res = run_variant(v, OmegaConf.to_object(vcfg.pretrain), study, resolved=switches(v, sources))
            if res is None:
                bar.write(f"{v.name}: pretraining stopped early (pretrain.stop_after); rerun to continue")
                continue
            ft = res["finetune"]
            bar.write(f"{v.name}: pretext {res['pretext']['changed_gain_vs_copy_start']:+.3f} changed-patch gain vs "
                      f"copy-start" + (f", fine-tuning {ft['average']['score']:.1f} {ft['average']['score_interval']}"
                                       if ft else ""))
            if cfg.variant is None:
                outputs(cfg, variants, out)
        bar.close()
        if cfg.variant is not None:
            return read_variant(out, cfg.variant) or {}
    res = outputs(cfg, variants, out)
    print((out / "table.md").read_text())
    print(f"results: {out / 'results.json'}  plot: {out / 'ablations.png'}")
    return res


@hydra.main(version_base=None, config_path="config", config_name="ablations")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()

"""Paper Fig. 6 ablations: each variant changes exactly its switch of the pretraining recipe, the
aggregation ranks and plots a better variant as better, Hydra sweeps give each job its own outputs,
the Slurm launcher config composes and submits one array with its knobs, and (slow) the recipe end
to end on a tiny pair set."""

import importlib.util
import json
import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from conftest import write_square_pairs
from lavaman_rl.data.pairs import MixtureSampler, PairDataset
from lavaman_rl.studies.ablations import (AXES, BASE, OOPP_SOURCE, FinetuneSpec, Study, Variant,
                                           aggregate, config_diff, fig6_variants, markdown, plot_series,
                                           run_variant, select_variants, switches, variant_config, write_outputs)

ROOT = Path(__file__).resolve().parents[1]
RECIPES = ROOT / "recipes"
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1", "OMP_NUM_THREADS": "1"}


def _module(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _compose(name: str, overrides=(), hydra_config: bool = False):
    with initialize_config_dir(config_dir=str(RECIPES / "config"), version_base=None):
        return compose(name, overrides=list(overrides), return_hydra_config=hydra_config)


# ---------------------------------------------------------------------------------------------
# the variants
# ---------------------------------------------------------------------------------------------
def test_fig6_variants_each_change_exactly_their_switch_of_the_pretraining_recipe(tmp_path):
    base = _compose("pretrain_goal_image")
    recipe = _module("pretrain_goal_image_recipe", RECIPES / "pretrain_goal_image.py")
    variants = fig6_variants([0.5, 0.75, 0.9, 0.95], float(base.pretrain.mask_ratio))
    assert [v.name for v in variants] == [BASE, "no_fusion", "no_oopp", "symmetric_mask",
                                           "mask_0.5", "mask_0.75", "mask_0.9"]
    assert {v.name for v in variants if "strategy" in v.axes} == {BASE, "no_fusion", "no_oopp", "symmetric_mask"}
    assert {v.name for v in variants if "mask_ratio" in v.axes} == {BASE, "mask_0.5", "mask_0.75", "mask_0.9"}

    sources = {"tabletop": 120, OOPP_SOURCE: 30}
    out = tmp_path / "same"  # the same `out` on both sides: only the switch may differ
    base_cfg = variant_config(base, variants[0], sources, out)
    assert config_diff(base, base_cfg) == {"out": (base.out, str(out))}
    want = {
        "no_fusion": {"pretrain.fusion": (True, False)},
        "no_oopp": {"pretrain.source_weights.tabletop": (None, 120), "pretrain.source_weights.oopp": (None, 0)},
        "symmetric_mask": {"pretrain.asymmetric_mask": (True, False)},
        "mask_0.5": {"pretrain.mask_ratio": (0.95, 0.5)},
        "mask_0.75": {"pretrain.mask_ratio": (0.95, 0.75)},
        "mask_0.9": {"pretrain.mask_ratio": (0.95, 0.9)},
    }
    base_p = recipe.pretrain_config(base_cfg)
    for v in variants[1:]:
        vcfg = variant_config(base, v, sources, out)
        assert config_diff(base_cfg, vcfg) == want[v.name], v.name
        # the switch reaches the pretraining itself, through the recipe's own mapping
        p = recipe.pretrain_config(vcfg)
        changed = {f for f in vars(p) if getattr(p, f) != getattr(base_p, f)}
        assert changed == {"no_fusion": {"fusion"}, "no_oopp": {"source_weights"}, "symmetric_mask": {"asymmetric_mask"}}.get(
            v.name, {"mask_ratio"}), v.name


def test_no_oopp_variant_never_draws_an_oopp_pair(tmp_path):
    write_square_pairs(tmp_path / "pairs", 12, 0, size=(16, 16))
    ds = PairDataset(tmp_path / "pairs")
    (no_oopp,) = select_variants(fig6_variants(), ["no_oopp"])
    weights = switches(no_oopp, ds.summary())["pretrain.source_weights"]
    labels = ds.source_labels()
    drawn = [labels[i] for i in MixtureSampler(ds, weights, num_samples=400, seed=3)]
    assert set(drawn) == {"tabletop"}
    assert len(set(labels)) == 2  # the base draws both (no source weights: every pair)


def test_bad_variant_inputs_are_named():
    variants = fig6_variants()
    (no_oopp,) = select_variants(variants, ["no_oopp"])
    with pytest.raises(ValueError, match="oopp.*only \\['tabletop'\\]"):
        switches(no_oopp, {"tabletop": 10})
    with pytest.raises(ValueError, match="leaves no training pairs"):
        switches(no_oopp, {OOPP_SOURCE: 10})
    with pytest.raises(ValueError, match="unknown \\['no_fuson'\\]"):
        select_variants(variants, ["base", "no_fuson"])
    with pytest.raises(ValueError, match="mask_ratios.*\\[1.5\\]"):
        fig6_variants([0.5, 1.5])
    with pytest.raises(KeyError, match="pretrain.fuson"):
        variant_config(_compose("pretrain_goal_image"), Variant("typo", "typo", ("strategy",), {"pretrain.fuson": False}),
                       None, "/tmp/x")


def test_a_variant_dir_trained_with_other_settings_is_refused(tmp_path):
    from dataclasses import asdict

    recipe = _module("pretrain_goal_image_recipe", RECIPES / "pretrain_goal_image.py")
    base = _compose("pretrain_goal_image", ["data.pairs=/nowhere"])
    p = recipe.pretrain_config(base)
    study = Study(tmp_path, tmp_path / "pairs", None, finetune=FinetuneSpec(tasks=[]))
    run_dir = study.variant_dir(BASE) / "pretrain"
    run_dir.mkdir(parents=True)
    recorded = {**asdict(p), "mask_ratio": 0.5, "log_every": 999}  # bookkeeping fields may differ
    (run_dir / "run.json").write_text(json.dumps({"config": recorded}, default=str))
    with pytest.raises(ValueError, match="mask_ratio.*0.5.*0.95"):
        run_variant(fig6_variants()[0], p, study)


# ---------------------------------------------------------------------------------------------
# aggregation, table, plot
# ---------------------------------------------------------------------------------------------
def _episodes(p: float, n: int = 60, seed: int = 0) -> list[float]:
    rng = random.Random(seed)
    return [100.0 if rng.random() < p else 0.0 for _ in range(n)]


def _result(v: Variant, p_success: float, gain: float, mask_ratio: float, tasks, seed: int) -> dict:
    """A variant result in the shape ``run_variant`` writes."""
    cells = {}
    for i, t in enumerate(tasks):
        eps = _episodes(p_success, seed=seed * 10 + i)
        cells[t] = {"score": float(np.mean(eps)), "score_interval": [float(np.mean(eps)) - 5, float(np.mean(eps)) + 5],
                    "success_rate": p_success, "n_episodes": len(eps), "checkpoint": "step_000600", "val_score": 50.0,
                    "n_val": 20, "final_loss": 1.0, "train_scenes_score": None, "episode_scores": eps}
    avg = float(np.mean([c["score"] for c in cells.values()]))
    pretext = {"n_pairs": 40, "mask_ratio": 0.95, "changed_model_mse": 0.1 * (1 - gain), "changed_copy_start_mse": 0.1,
               "changed_gain_vs_copy_start": gain, "changed_gain_vs_copy_start_ci95": [gain - 0.05, gain + 0.05],
               "changed_gain_vs_shuffled": gain / 2, "changed_gain_vs_shuffled_ci95": [gain / 2 - 0.05, gain / 2 + 0.05],
               "loc_model": 0.3 + gain / 2, "loc_chance": 0.04}
    return {"name": v.name, "label": v.label, "axes": list(v.axes), "mask_ratio": mask_ratio, "switches": v.set,
            "pretrain": {"step": 10, "total_steps": 10, "first_loss": 1.0, "last_loss": 0.5, "amp": "fp32",
                         "pretext_own_masks": None},
            "pretext": pretext, "seconds": {"pretrain": 1.0},
            "finetune": {"n_demos": 10, "tasks": cells,
                         "average": {"score": avg, "score_interval": [avg - 5, avg + 5], "n_tasks": len(tasks)}}}


TASKS = ["put-block-in-bowl", "packing-objects-seq"]
# (success probability, pretext gain): symmetric masking better than the base, the others worse; on the
# mask axis the score rises with the ratio
SYNTHETIC = {BASE: (0.5, 0.40), "no_fusion": (0.15, 0.10), "no_oopp": (0.3, 0.30), "symmetric_mask": (0.85, 0.55),
             "mask_0.5": (0.1, 0.05), "mask_0.75": (0.2, 0.15), "mask_0.9": (0.35, 0.25)}


def _synthetic(finetune: bool = True):
    variants = fig6_variants()
    results = {}
    for k, v in enumerate(variants):
        p, gain = SYNTHETIC[v.name]
        r = _result(v, p, gain, v.set.get("pretrain.mask_ratio", 0.95), TASKS, seed=k)
        if not finetune:
            r["finetune"] = None
        results[v.name] = r
    return variants, results


def test_aggregation_ranks_table_and_plot_put_the_better_variant_first(tmp_path):
    variants, results = _synthetic()
    results["no_oopp"] = None  # not finished yet
    res = aggregate(results, variants, TASKS)
    assert res["panels"]["strategy"] == ["no_fusion", "no_oopp", "symmetric_mask", BASE]  # paper row order
    assert res["panels"]["mask_ratio"] == ["mask_0.5", "mask_0.75", "mask_0.9", BASE]
    assert res["ranking"]["strategy"] == ["symmetric_mask", BASE, "no_fusion"]
    assert res["ranking"]["mask_ratio"] == [BASE, "mask_0.9", "mask_0.75", "mask_0.5"]
    assert res["ranked_by"]["strategy"] == "fine-tuning average score" and res["missing"] == ["no_oopp"]
    rows = {r["name"]: r for r in res["variants"]}
    assert rows["symmetric_mask"]["lift"]["delta_interval"][0] > 0  # 35 points on 120 episodes: separated
    assert rows["no_fusion"]["lift"]["delta_interval"][1] < 0
    assert rows["no_fusion"]["pretext_delta"] == pytest.approx(0.10 - 0.40)
    assert "episode_scores" not in json.dumps(res)  # the per-episode lists stay in the variant results

    series = plot_series(res)
    for metric in ("finetune", "pretext"):
        strat = {p["name"]: p["y"] for p in series[metric]["strategy"]}
        assert strat["symmetric_mask"] > strat[BASE] > strat["no_fusion"] and "no_oopp" not in strat
        mask = [(p["x"], p["y"]) for p in series[metric]["mask_ratio"]]
        assert [x for x, _ in mask] == [0.5, 0.75, 0.9, 0.95]
        assert [y for _, y in mask] == sorted(y for _, y in mask)  # rises with the ratio, as constructed
        assert all(p["lo"] <= p["y"] <= p["hi"] for p in series[metric]["strategy"])

    table = markdown(res)
    strat_table = table.split(AXES["mask_ratio"])[0]
    order = [strat_table.index(label) for label in ("w/o fusion module", "w/o OOPP data", "w/o asym. mask", "(base)")]
    assert order == sorted(order)
    assert "| w/o OOPP data | not run" in table and "symmetric_mask > base > no_fusion" in table

    write_outputs(res, tmp_path)
    from PIL import Image

    img = np.asarray(Image.open(tmp_path / "ablations.png").convert("L"))
    assert img.std() > 10  # something is drawn
    assert json.loads((tmp_path / "results.json").read_text())["ranking"] == res["ranking"]


def test_without_fine_tuning_the_pretext_gain_ranks(tmp_path):
    variants, results = _synthetic(finetune=False)
    res = aggregate(results, variants, [])
    assert res["ranked_by"]["strategy"].startswith("pretext")
    assert res["ranking"]["strategy"] == ["symmetric_mask", BASE, "no_oopp", "no_fusion"]
    assert plot_series(res)["finetune"] == {}
    write_outputs(res, tmp_path)
    assert (tmp_path / "ablations.png").is_file() and "lift over base" not in (tmp_path / "table.md").read_text()


# ---------------------------------------------------------------------------------------------
# Hydra sweeps: local multirun and the Slurm launcher
# ---------------------------------------------------------------------------------------------
RECIPE_CONFIGS = sorted(p.stem for p in (RECIPES / "config").glob("*.yaml"))


@pytest.mark.parametrize("name", RECIPE_CONFIGS)
def test_slurm_launcher_config_composes_for_every_recipe(name):
    from hydra.utils import instantiate
    from hydra_plugins.hydra_submitit_launcher.submitit_launcher import SlurmLauncher

    cfg = _compose(name, ["hydra/launcher=slurm", "hydra.launcher.partition=gpu", "hydra.launcher.timeout_min=30"],
                   hydra_config=True)
    la = cfg.hydra.launcher
    assert (la.partition, la.timeout_min, la.gpus_per_node, la.nodes, la.tasks_per_node) == ("gpu", 30, 1, 1, 1)
    assert cfg.hydra.job.chdir in (False, None)  # no recipe changes directory: relative `out` paths stay put
    launcher = instantiate(la)  # builds without a Slurm installation
    assert isinstance(launcher, SlurmLauncher) and launcher.params["cpus_per_task"] == 8


def test_slurm_sweep_submits_one_array_with_the_knobs(tmp_path, monkeypatch):
    """The recipe's multirun through the real launcher up to ``sbatch``: the sweep's jobs are pickled
    and submitted as one array whose script carries the knobs."""
    import submitit.slurm.slurm as slurm

    class Submitted(Exception):
        pass

    scripts = []

    def fake_submit(self, command):
        scripts.append(self._make_submission_file_text(command, "uid"))
        raise Submitted

    monkeypatch.setattr(slurm.SlurmExecutor, "affinity", classmethod(lambda cls: 2))  # as if srun were installed
    monkeypatch.setattr(slurm.SlurmExecutor, "_submit_command", fake_submit)
    monkeypatch.setenv("HYDRA_FULL_ERROR", "1")
    out = tmp_path / "abl"
    monkeypatch.setattr(sys, "argv", ["ablations.py", "-m", "hydra/launcher=slurm", "hydra.launcher.partition=gpu",
                                      "hydra.launcher.mem_gb=16", "variant=base,no_fusion", "dry_run=true", f"out={out}"])
    try:
        with pytest.raises(Submitted):
            _module("__main__", RECIPES / "ablations.py")  # runs main(), as `python recipes/ablations.py` does
    finally:
        GlobalHydra.instance().clear()
    (script,) = scripts
    for line in ("#SBATCH --partition=gpu", "#SBATCH --gpus-per-node=1", "#SBATCH --cpus-per-task=8",
                 "#SBATCH --mem=16GB", "#SBATCH --time=240", "#SBATCH --nodes=1", "#SBATCH --ntasks-per-node=1",
                 "#SBATCH --array=0-1%2",  # 2 jobs: array_parallelism (16) capped at the array size
                 "export HF_HUB_OFFLINE=1 TRANSFORMERS_OFFLINE=1"):
        assert line in script, line
    assert len(list((out / "sweep" / ".submitit").rglob("*.pkl"))) == 2  # one pickled job per sweep point


def test_local_multirun_gives_each_job_its_own_out(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [sys.executable, str(RECIPES / "ablations.py"), "-m", "variant=base,no_fusion", "dry_run=true",
           f"hydra.sweep.dir={sweep}", "out=${hydra:runtime.output_dir}"]
    subprocess.run(cmd, check=True, capture_output=True, env=ENV, cwd=tmp_path, timeout=600)
    plans = {p.parent.name: json.loads(p.read_text()) for p in sweep.glob("*/plan.json")}
    assert sorted(plans) == ["0", "1"]
    assert [v["name"] for v in plans["0"]["variants"]] == [BASE]
    assert [v["name"] for v in plans["1"]["variants"]] == ["no_fusion"]
    assert plans["1"]["variants"][0]["differs_from_base"] == {"pretrain.fusion": [True, False]}
    assert not (tmp_path / "multirun").exists()  # nothing under the working directory


# ---------------------------------------------------------------------------------------------
# end to end
# ---------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_two_variants_end_to_end_sweep_aggregate_and_resume(tmp_path):
    write_square_pairs(tmp_path / "pairs", 16, 0)
    write_square_pairs(tmp_path / "heldout", 4, 1)
    out = tmp_path / "abl"
    common = [
        f"out={out}", "threads=1", "variants=[base,no_oopp]",
        'pretrain.overrides=["data.pairs={}","data.heldout={}","pretrain.steps=2","pretrain.batch_size=4",'
        '"pretrain.warmup_steps=1","pretrain.eval_every=2","pretrain.viz_every=2","pretrain.save_every=2","pretrain.log_every=1",'
        '"pretrain.eval_batches=1"]'.format(tmp_path / "pairs", tmp_path / "heldout"),
        "pretext.batch_size=4", "pretext.batches=1", "finetune.n_demos=1", "finetune.steps=2", "finetune.save_every=1",
        "finetune.n_val=1", "finetune.n_test=2", "finetune.train.batch_size=2", "finetune.train.warmup_steps=1",
    ]
    run = lambda *a: subprocess.run([sys.executable, str(RECIPES / "ablations.py"), *a, *common], check=True,  # noqa: E731
                                    capture_output=True, text=True, env=ENV, cwd=tmp_path, timeout=1800)
    # one job per variant (a local multirun), then the aggregation step
    run("-m", "variant=base,no_oopp")
    assert not (out / "results.json").exists()  # a single-variant job writes only its own variant
    results = {n: json.loads((out / "variants" / n / "result.json").read_text()) for n in (BASE, "no_oopp")}
    assert results["no_oopp"]["switches"] == {"pretrain.source_weights": {OOPP_SOURCE: 0, "tabletop": 8}}
    recorded = json.loads((out / "variants" / "no_oopp" / "pretrain" / "run.json").read_text())["config"]
    assert recorded["source_weights"] == {OOPP_SOURCE: 0, "tabletop": 8}
    assert json.loads((out / "variants" / BASE / "pretrain" / "run.json").read_text())["config"]["source_weights"] is None
    for r in results.values():
        assert r["pretrain"]["step"] == 2 and r["pretext"]["n_pairs"] == 4 and r["pretext"]["mask_ratio"] == 0.95
        assert r["finetune"]["tasks"]["put-block-in-bowl"]["n_episodes"] == 2
    run("aggregate_only=true")
    res = json.loads((out / "results.json").read_text())
    assert res["missing"] == [] and set(res["ranking"]["strategy"]) == {BASE, "no_oopp"}
    assert (out / "ablations.png").is_file() and "w/o OOPP data" in (out / "table.md").read_text()
    # a rerun of the whole study skips both finished variants and rewrites the outputs
    stamps = {n: (out / "variants" / n / "result.json").stat().st_mtime_ns for n in results}
    done = run()
    assert {n: (out / "variants" / n / "result.json").stat().st_mtime_ns for n in results} == stamps
    assert "pretrain" not in done.stderr and "Ranked by" in done.stdout

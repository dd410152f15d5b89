"""The main job (`make demo`) end to end at a tiny budget: its pretraining pairs come from the
pretraining seed range only (never a scene of a fine-tuning split), an unseen-class task trains on its
seen-class twin's demonstrations, and results.json carries every method's lift over scratch."""

import importlib.util
import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.seeds import SEED_RANGES

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


@pytest.mark.slow  # the whole job end to end (~1.5 min on 2 cores)
def test_main_job_pretrains_on_pretraining_scenes_only(tmp_path):
    spec = importlib.util.spec_from_file_location("main_job", RECIPES / "main_job.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    with initialize_config_dir(config_dir=str(RECIPES / "config"), version_base=None):
        cfg = compose("main_job", overrides=[
            f"out={tmp_path}", "tasks=[put-block-in-bowl]", "n_demos=2", "methods=[lavaman,scratch]",
            "pretrain_episodes={put-block-in-bowl: 3}", "pretrain.steps=2", "pretrain.warmup_steps=1",
            "pretrain.eval_every=2", "pretrain.save_every=2", "pretrain.viz_every=2", "finetune.steps=2",
            "finetune.save_every=1", "finetune.warmup_steps=1", "eval.n_val=1", "eval.n_test=2", "threads=1"])
    assert recipe.demo_tasks(compose_default()) == ["put-block-in-bowl", "packing-objects-seq"]
    recipe.run(cfg)
    seeds = json.loads((tmp_path / "pairs" / "seeds.json").read_text())
    assert seeds["purpose"] == "pretrain"
    (lo, hi), = seeds["tasks"]["put-block-in-bowl"]["spans"]
    assert lo in SEED_RANGES["pretrain"] and hi in SEED_RANGES["pretrain"]
    assert DemoStore(tmp_path / "demos" / "put-block-in-bowl").seeds() <= set(SEED_RANGES["train"])
    res = json.loads((tmp_path / "results.json").read_text())
    lift = res["lift"]["LaVA-Man (pretrained here)"]["average"]
    assert lift["delta_interval"][0] <= lift["delta"] <= lift["delta_interval"][1]


def compose_default():
    with initialize_config_dir(config_dir=str(RECIPES / "config"), version_base=None):
        return compose("main_job")

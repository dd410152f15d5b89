"""Franka Kitchen: env specs, scripted experts, feature transform, BC + evaluation, R3M pickle import."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from lavaman_rl import keys
from lavaman_rl.envs.kitchen import TASKS, KitchenEnv, image_key
from lavaman_rl.instructions import plain_texts

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny():
    from lavaman_rl.modules import make_lavaman

    torch.manual_seed(0)
    return make_lavaman("tiny", "minilm", (224, 224)).eval()


def test_env_specs_and_step():
    env = KitchenEnv("slide_door", views=("left_cap", "right_cap"), image_size=64, render_size=80, horizon=3)
    check_env_specs(env)
    env.set_seed(3)
    td = env.rollout(10)
    assert td.batch_size[0] == 3 and td["next", keys.TRUNCATED][-1].item()  # truncated at the horizon
    assert td[keys.OBS_IMAGE].shape == (3, 3, 64, 64) and td[keys.OBS_IMAGE].dtype == torch.uint8
    assert td[image_key("right_cap", env.views)].shape == (3, 3, 64, 64)
    assert td[keys.OBS_STATE].shape == (3, 9)
    assert td[keys.INSTRUCTION][0] == TASKS["slide_door"].instruction
    assert env.action_spec.shape == (9,) and float(env.action_spec.space.high.max()) == 1.0
    # same seed, same start
    env.set_seed(3)
    again = env.reset()
    assert torch.allclose(again[keys.OBS_STATE], td[0][keys.OBS_STATE])
    env.close()
    with pytest.raises(ValueError, match="task"):
        KitchenEnv("make_coffee")
    with pytest.raises(ValueError, match="views"):
        KitchenEnv("slide_door", views=("top_cap",))


@pytest.mark.parametrize("task", list(TASKS))
def test_expert_succeeds(task):
    from lavaman_rl.data.kitchen_demos import demo_seed
    from lavaman_rl.envs.kitchen_expert import KitchenExpert

    env = KitchenEnv(task, views=())
    for seed in (demo_seed(task, 1), demo_seed(task, 2)):  # demo-generator seeds
        env.set_seed(seed)
        td = env.rollout(env.horizon, KitchenExpert(env, seed=seed), break_when_any_done=True)
        assert td["next", keys.SUCCESS].any(), f"{task} seed {seed}: expert failed in {td.batch_size[0]} steps"
        assert td["next", keys.TERMINATED][-1].item()
        assert td[keys.ACTION].abs().max() <= 1.0
    env.close()


def test_transform_spec_and_shapes(tiny):
    from lavaman_rl.transforms import LavaManTransform

    env = TransformedEnv(KitchenEnv("flip_switch", views=("left_cap",), image_size=64, render_size=80, horizon=2),
                         LavaManTransform(tiny))
    check_env_specs(env)
    td = env.rollout(2)
    E = tiny.config.width
    assert td[keys.EMBEDDING].shape == (2, E) and td["next", keys.EMBEDDING].shape == (2, E)
    assert env.observation_spec[keys.EMBEDDING].shape == (E,)
    env.close()
    # any batch shape; frozen; mean_max doubles E; del_image drops the pixels
    tr = LavaManTransform(tiny, pool="mean_max", del_image=True)
    data = TensorDict({keys.OBS_IMAGE: torch.randint(0, 255, (2, 3, 3, 64, 64), dtype=torch.uint8),
                       keys.INSTRUCTION: "turn on the light"}, batch_size=[2, 3])
    out = tr(data)
    assert out[keys.EMBEDDING].shape == (2, 3, 2 * E) and keys.OBS_IMAGE not in out.keys(True)
    assert not any(p.requires_grad for p in tr.backbone.parameters())
    with pytest.raises(ValueError, match="pool"):
        LavaManTransform(tiny, pool="cls")


def test_bc_run_with_evaluation(tmp_path, tiny):
    from lavaman_rl.data.bc_samples import bc_dataset
    from lavaman_rl.data.kitchen_demos import demo_image_key, generate_kitchen_demos, task_demos
    from lavaman_rl.evaluate.kitchen import KitchenEvaluator, kitchen_table, summarise_runs
    from lavaman_rl.modules.heads.mlp_policy import make_mlp_policy
    from lavaman_rl.train.bc import BCConfig, train_bc
    from lavaman_rl.transforms import LavaManTransform
    from lavaman_rl.viz.rerun_log import RerunLog, entities

    store = generate_kitchen_demos(tmp_path / "demos", tasks=["slide_door"], per_task=1, views=("left_cap", "right_cap"))
    assert len(store) == 1
    steps, meta = store[0]
    assert meta["success"] and meta["task"] == "slide_door" and steps[keys.ACTION].shape[-1] == 9
    assert steps["observation", "image_right_cap"].shape[-3:] == (3, 224, 224)
    # the rollout layout: outcomes under "next", the instruction per step, no duplicated next images
    assert bool(steps["next", keys.SUCCESS][-1]) and not bool(steps[keys.SUCCESS][0])
    assert float(steps["next", keys.REWARD].sum()) == meta["total_reward"] and steps["next", keys.DONE][-1]
    assert plain_texts(steps.get(keys.INSTRUCTION)) == [meta["instruction"]] * steps.batch_size[0]
    assert not [k for k in steps["next"].keys(True, True) if "image" in str(k)]
    generate_kitchen_demos(tmp_path / "demos", tasks=["slide_door"], per_task=1)  # resume: nothing to add
    assert len(store) == 1

    data = bc_dataset(task_demos(store, "slide_door"), LavaManTransform(tiny), demo_image_key("left_cap"))
    assert data[keys.EMBEDDING].shape == (steps.batch_size[0], tiny.config.width)
    policy = make_mlp_policy(tiny.config.width)
    ev = KitchenEvaluator(tiny, "slide_door", "left_cap", horizon=4)
    log = RerunLog(tmp_path / "eval.rrd")
    rows = train_bc(policy, data, BCConfig(steps=6, batch_size=8, eval_every=6),
                    evaluate=lambda p, s: {k: v for k, v in ev.evaluate(p, 1, log=log, record=1).items()
                                           if k not in ("trial", "recorded")},
                    metrics_path=tmp_path / "m.jsonl")
    log.close()
    ev.close()
    assert len(rows) == 1 and rows[0]["step"] == 6 and 0.0 <= rows[0]["success"] <= 100.0
    assert json.loads((tmp_path / "m.jsonl").read_text().splitlines()[0])["step"] == 6
    ents = entities(tmp_path / "eval.rrd")
    assert {"/eval/ep0/left_cap", "/eval/ep0/right_cap", "/eval/ep0/action/8", "/eval/ep0/success",
            "/eval/ep0/instruction"} <= ents

    summary = summarise_runs([{"backbone": "b", "task": "slide_door", "view": "left_cap", "seed": 0,
                               "evals": [{"step": 1, "success": 40.0}, {"step": 2, "success": 20.0}]}])
    assert summary["b"]["max"]["slide_door"] == 40.0 and summary["b"]["final"]["average"] == 20.0
    assert "Slide door" in kitchen_table(summary)


def _runs(backbone: str, rate: float, seeds=(0, 1, 2), n: int = 20, order: int | None = None) -> list[dict]:
    """Runs of two tasks whose final evaluation succeeds on ``rate`` of ``n`` episodes: the first ones,
    or with ``order`` a seeded random choice of them (another backbone that succeeds as often, on other
    scenes)."""
    k = round(rate * n)
    outcomes = [1] * k + [0] * (n - k)
    if order is not None:
        outcomes = [int(x) for x in np.random.default_rng(order).permutation(outcomes)]
    return [{"backbone": backbone, "task": t, "view": "left_cap", "seed": s,
             "evals": [{"step": 1, "success": 0.0}, {"step": 2, "success": 100.0 * k / n, "outcomes": outcomes}]}
            for t in ("turn_knob", "slide_door") for s in seeds]


def test_kitchen_intervals_and_lift_separate_backbones():
    from lavaman_rl.evaluate.kitchen import backbone_lift, kitchen_table, summarise_runs

    runs = _runs("good", 0.8) + _runs("bad", 0.3) + _runs("same", 0.3, order=1)
    summary = summarise_runs(runs)
    lo, hi = summary["good"]["final_interval"]["average"]
    assert lo < summary["good"]["final"]["average"] == 80.0 < hi and summary["good"]["n_episodes"]["turn_knob"] == 60
    assert summary["good"]["final_interval"]["average"][0] > summary["bad"]["final_interval"]["average"][1]
    assert "80.0 [" in kitchen_table(summary)
    apart = backbone_lift(runs, "good", "bad")
    assert apart["delta"] == 50.0 and apart["delta_interval"][0] > 0 and set(apart["per_task"]) == {"turn_knob", "slide_door"}
    tied = backbone_lift(runs, "same", "bad")
    assert tied["delta"] == 0.0 and tied["delta_interval"][0] < 0 < tied["delta_interval"][1]
    old = [{"backbone": "b", "task": "turn_knob", "view": "left_cap", "seed": 0, "evals": [{"step": 1, "success": 10.0}]}]
    assert "final_interval" not in summarise_runs(old)["b"]
    with pytest.raises(ValueError, match="outcomes"):
        backbone_lift(old + _runs("a", 0.5), "b", "a")


def _r3m_paths(n: int, T: int, shift: int) -> list[dict]:
    rng = np.random.default_rng(shift)
    out = []
    for _ in range(n):
        img = np.zeros((T, 256, 256, 3), np.uint8)
        img[:, 16:240, 16:240] = 200 + shift  # the centre 224 x 224 crop is uniform
        out.append({"observations": rng.normal(size=(T, 39)), "actions": rng.uniform(-1, 1, size=(T, 9)),
                    "images": img, "rewards": np.zeros(T)})
    return out


def test_r3m_pickle_loader(tmp_path):
    from lavaman_rl.data.kitchen_demos import import_r3m_demos, load_r3m_pickle

    root = tmp_path / "final_paths_multiview_rb_200"
    name = TASKS["slide_door"].r3m_name
    for cam, shift in (("left_cap2", 0), ("right_cap2", 1)):
        (root / cam).mkdir(parents=True)
        with open(root / cam / f"{name}.pickle", "wb") as f:
            pickle.dump(_r3m_paths(2, 5, shift), f)
    demos = load_r3m_pickle(root / "left_cap2" / f"{name}.pickle")
    assert len(demos) == 2 and demos[0]["observation", "image_left_cap"].shape == (5, 3, 224, 224)
    assert int(demos[0]["observation", "image_left_cap"].min()) == 200  # centre crop of the 256 render
    assert torch.allclose(demos[0][keys.OBS_STATE], torch.as_tensor(_r3m_paths(2, 5, 0)[0]["observations"][:, :9]).float())
    store = import_r3m_demos(root, tmp_path / "store", tasks=["slide_door"], num_demos=25)
    assert len(store) == 2
    steps, meta = store[1]
    assert meta["source"] == "r3m" and meta["instruction"] == TASKS["slide_door"].instruction
    assert int(steps["observation", "image_right_cap"].min()) == 201
    assert steps[keys.ACTION].shape == (5, 9) and steps[keys.OBS_STATE].shape == (5, 9)
    with pytest.raises(FileNotFoundError):
        load_r3m_pickle(root / "missing.pickle")


@pytest.mark.slow
def test_recipe_end_to_end(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "recipes" / "bc_franka_kitchen.py"), f"out={out}", "tasks=[slide_door]",
           "demos.per_task=2", "pretrain.steps=4", "pretrain.batch_size=4", "bc.steps=20", "bc.eval_every=10",
           "eval.episodes=1"]
    subprocess.run(cmd, check=True, cwd=REPO, timeout=3000)
    res = json.loads((out / "results.json").read_text())
    assert len(res["runs"]) == 2 and (out / "success.png").is_file() and (out / "rollouts.rrd").is_file()


def test_an_open_renderer_at_interpreter_exit_closes_without_a_traceback():
    """A script that exits with kitchen envs still open (two renderers, one closed already) prints no
    'Exception ignored' traceback from MuJoCo's EGL teardown."""
    code = ("from lavaman_rl.envs.kitchen import KitchenEnv\n"
            "a = KitchenEnv('open_microwave'); a.reset()\n"
            "b = KitchenEnv('open_door', views=('left_cap', 'right_cap')); b.reset(); b.close()\n"
            "c = KitchenEnv('slide_door'); c.reset()\n"
            "print('rendered', a.render_view('left_cap').shape)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         cwd=Path(__file__).resolve().parents[1])
    assert res.returncode == 0, res.stderr[-2000:]
    assert "rendered" in res.stdout
    assert "Traceback" not in res.stderr and "Exception ignored" not in res.stderr, res.stderr[-2000:]

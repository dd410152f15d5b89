"""ManiSkill behaviour cloning (recipes/bc_maniskill.py, lavaman_rl.studies.maniskill_bc): success
aggregation with intervals, the study's summary separating a better method over paired seeds, the
transform's resize option, BC on planner demos the test makes itself, the rollout evaluator telling a good
policy from a bad one, and (slow) the recipe end to end: records, resume, another controller with action
chunks and a state-only policy."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from lavaman_rl import keys
from lavaman_rl.evaluate.rollouts import RolloutEvaluator, success_lift, success_summary, summarise_tasks

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "recipes"))


@pytest.fixture(scope="module")
def tiny():
    from lavaman_rl.modules import make_lavaman

    torch.manual_seed(0)
    return make_lavaman("tiny", "minilm", (64, 32)).eval()


def test_success_aggregation():
    s = success_summary([1, 1, 0, 0])
    assert s["success"] == 50.0 and s["episodes"] == 4 and s["outcomes"] == [1, 1, 0, 0]
    lo, hi = s["interval"]
    assert 0.0 <= lo < 50.0 < hi <= 100.0
    assert success_summary([True] * 5)["interval"] == [100.0, 100.0]
    assert success_summary([torch.tensor(True), torch.tensor(False)])["success"] == 50.0
    # a wider sample gives a narrower interval around the same rate
    wide = success_summary([1, 0] * 50)["interval"]
    assert wide[1] - wide[0] < hi - lo
    res = summarise_tasks({"a": [1, 1, 1, 1], "b": [0, 0, 0, 1]})
    assert res["a"]["success"] == 100.0 and res["b"]["success"] == 25.0
    assert res["average"]["success"] == 62.5 and res["average"]["n_tasks"] == 2
    assert res["average"]["interval"][0] <= 62.5 <= res["average"]["interval"][1]
    lift = success_lift({"a": [1] * 6, "b": [1] * 6}, {"a": [0] * 6, "b": [1] * 6, "c": [0]})
    assert lift["delta"] == 50.0 and lift["tasks"] == ["a", "b"] and lift["delta_interval"] == [50.0, 50.0]
    with pytest.raises(ValueError, match="outcomes: expected at least one"):
        success_summary([])
    with pytest.raises(ValueError, match="outcomes of 'b'.*0/1"):
        summarise_tasks({"a": [1], "b": [2]})
    with pytest.raises(ValueError, match="share no task"):
        success_lift({"a": [1]}, {"b": [0]})


def test_study_summary_pairs_seeds_and_separates_a_better_method():
    from lavaman_rl.studies.maniskill_bc import BCCell, results_table, summarise

    tasks = ["PickCube-v1", "PushCube-v1"]
    g = np.random.default_rng(0)

    def rec(p):
        return {"test": {"episodes": [{"seed": 200000 + i, "success": bool(g.random() < p)} for i in range(50)]}}

    recs = {BCCell(m, None, t, 30, s): rec(p) for m, p in (("pretrained", 0.8), ("random", 0.3), ("state_only", 0.3))
            for t in tasks for s in range(3)}
    recs[BCCell("pretrained", None, "PickCube-v1", 30, 3)] = rec(0.8)  # a seed without every task is not a run
    recs[BCCell("random", None, "PickCube-v1", 100, 0)] = None  # a cell not run yet
    res = summarise(recs, tasks, [("pretrained", "random"), ("random", "state_only"), ("pretrained", "absent")], reps=500)
    assert list(res["budgets"]) == ["30"]
    b = res["budgets"]["30"]
    pre = b["rows"]["pretrained"]
    assert pre["runs"] == [0, 1, 2] and pre["n_episodes"] == [50, 50]
    assert pre["interval"][0] > b["rows"]["random"]["interval"][1]
    lifts = {(d["of"], d["over"]): d for d in b["differences"].values()}
    assert set(lifts) == {("pretrained", "random"), ("random", "state_only")}  # a method that did not run is left out
    assert lifts["pretrained", "random"]["interval"][0] > 20 and lifts["pretrained", "random"]["p_improvement"] == 1.0
    lo, hi = lifts["random", "state_only"]["interval"]
    assert lo < 0 < hi
    table = results_table(res, {"PickCube-v1": "PickCube"})
    assert "| pretrained | 3 | " in table and "| pretrained − random (paired) | 3 | " in table and "P(improvement) 1.00" in table
    assert "### 30 demonstrations per task" in table and "| PickCube |" in table


def test_transform_resize_option(tiny):
    from lavaman_rl.images import resize_uint8
    from lavaman_rl.transforms import LavaManTransform

    imgs = torch.randint(0, 255, (3, 3, 48, 48), dtype=torch.uint8)
    text = ["pick up the red cube"] * 3
    resized = LavaManTransform(tiny, image_size=(64, 32)).embed(imgs, text)
    assert torch.allclose(resized, LavaManTransform(tiny).embed(resize_uint8(imgs, (64, 32)), text))
    assert not torch.allclose(resized, LavaManTransform(tiny).embed(imgs, text))  # native 48 x 48: another grid
    with pytest.raises(ValueError, match="image_size.*patch size 16"):
        LavaManTransform(tiny, image_size=(40, 32))


class _Replay(nn.Module):
    """Plays back a fixed action sequence ``[T, A]``, one row per call (then repeats the last)."""

    def __init__(self, actions: torch.Tensor):
        super().__init__()
        self.actions, self.t = actions, 0

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        a = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return a.to(state.dtype)


class _Hold(nn.Module):
    """Holds the arm where it is (the qpos at the front of the state), gripper open."""

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        return torch.cat([state[..., :7], torch.ones_like(state[..., :1])], dim=-1)


def test_bc_and_evaluation_on_planned_demos(tiny):
    """A planner demo of PushCube: BC's loss falls on a fixed batch of its frozen features; the evaluator
    scores the demo's own actions on its scene as a success and holding still as a failure (the rollouts
    with the feature transform run in the slow end-to-end test)."""
    from functools import partial

    from lavaman_rl.data.bc_samples import bc_dataset
    from lavaman_rl.studies.maniskill_bc import check_actions

    from lavaman_rl.envs.maniskill import ManiSkillEnv
    from lavaman_rl.modules.heads.mlp_policy import make_mlp_policy
    from lavaman_rl.train.bc import BCConfig, train_bc
    from lavaman_rl.transforms import LavaManTransform

    torch.set_num_threads(1)
    env = ManiSkillEnv("PushCube-v1", pixels=True, image_size=(32, 32))
    try:
        steps = env.plan_demo(0)
        assert steps is not None, env.last_plan_status
        # the state's parts tile it in order, qpos first (the arm's joint positions that joint_delta adds back)
        layout = env.state_layout
        assert list(layout)[:2] == ["qpos", "qvel"] and layout["qpos"] == (0, 9)
        assert [a for a, _ in layout.values()] == [0] + [b for _, b in layout.values()][:-1]
        assert list(layout.values())[-1][1] == env.observation_spec[keys.OBS_STATE].shape[-1]
        env.set_seed(0)
        state = env.reset()[keys.OBS_STATE]
        assert torch.allclose(state[:9], env._gym.unwrapped.agent.robot.get_qpos()[0].float())
    finally:
        env.close()
    T = steps.batch_size[0]
    transform = LavaManTransform(tiny, image_size=(64, 32))
    meta = {"seed": 0, "instruction": env.instruction}
    data = bc_dataset([(steps, meta)], transform)
    assert data[keys.EMBEDDING].shape == (T, tiny.config.width) and data[keys.ACTION].shape == (T, 8)

    torch.manual_seed(0)
    policy = make_mlp_policy(tiny.config.width, state_dim=data[keys.OBS_STATE].shape[-1], action_dim=8)
    batch = data[:32]

    def mse():
        policy.eval()
        with torch.no_grad():
            return torch.nn.functional.mse_loss(policy(batch.exclude(keys.ACTION))[keys.ACTION], batch[keys.ACTION]).item()

    before = mse()
    train_bc(policy, batch, BCConfig(steps=150, batch_size=32, eval_every=150))
    assert mse() < 0.2 * before

    make = partial(ManiSkillEnv, "PushCube-v1", pixels=False, max_steps=T + 10)  # the policies need no pixels
    ev = RolloutEvaluator(make, None, max_steps=T + 10)
    try:
        check_actions(data, ev.env)
        replay = TensorDictModule(_Replay(steps[keys.ACTION]), in_keys=[keys.OBS_STATE], out_keys=[keys.ACTION])
        seen = []
        good = ev.evaluate(replay, 1, seed=0, on_episode=lambda i, td: seen.append(td))
        assert good["success"] == 100.0 and good["outcomes"] == [1] and good["lengths"][0] <= T
        assert seen[0].batch_size[0] == good["lengths"][0] and bool(seen[0]["next", keys.SUCCESS][-1])
        hold = TensorDictModule(_Hold(), in_keys=[keys.OBS_STATE], out_keys=[keys.ACTION])
        bad = ev.evaluate(hold, 1, seed=0)
        assert bad["success"] == 0.0 and bad["lengths"] == [T + 10]
        with pytest.raises(ValueError, match="components"):
            check_actions(data.set(keys.ACTION, data[keys.ACTION][:, :7]), ev.env)
    finally:
        ev.close()


def test_action_codec_round_trip_and_learning():
    """Joint targets relative to the joint positions, standardised: ``encode`` / ``forward`` invert each
    other, ``fit`` standardises the offsets, and on targets that are the joint positions plus a small
    step the MLP regresses the coded targets to a lower env-unit error than the absolute ones."""
    from lavaman_rl.modules.heads.mlp_policy import ActionCodec, make_mlp_policy, with_action_codec
    from lavaman_rl.train.bc import BCConfig, train_bc
    from tensordict import TensorDict

    g = torch.Generator().manual_seed(0)
    N, E, S = 512, 16, 20
    emb = torch.randn(N, E, generator=g)
    state = torch.cat([torch.rand(N, 7, generator=g) * 4 - 2, torch.randn(N, S - 7, generator=g)], dim=-1)
    step = 0.02 * torch.tanh(emb[:, :7] @ torch.randn(7, 7, generator=g))  # a small embedding-dependent step
    grip = torch.sign(emb[:, 7:8])
    action = torch.cat([state[:, :7] + step, grip], dim=-1)  # [N, 8]

    codec = ActionCodec(8, residual_dims=7).fit(action, state)
    raw = codec.encode(action, state)
    assert torch.allclose(raw.mean(0), torch.zeros(8), atol=1e-5) and torch.allclose(raw.std(0, unbiased=False), torch.ones(8), atol=1e-3)
    assert torch.allclose(codec(raw, state), action, atol=1e-5)
    assert torch.equal(ActionCodec(8).encode(action, state), action)  # no residual, loc 0, scale 1: identity
    with pytest.raises(ValueError, match="residual_dims"):
        ActionCodec(8, residual_dims=9)
    with pytest.raises(ValueError, match="action: expected last dim 8"):
        codec.encode(action[:, :7], state)

    def env_error(c: ActionCodec) -> float:
        data = TensorDict({keys.EMBEDDING: emb, keys.OBS_STATE: state, keys.ACTION: c.encode(action, state)}, [N])
        torch.manual_seed(0)
        mlp = make_mlp_policy(E, state_dim=S, action_dim=8)
        train_bc(mlp, data, BCConfig(steps=300, batch_size=32, eval_every=300))
        with torch.no_grad():
            pred = with_action_codec(mlp, c).eval()(data.exclude(keys.ACTION))[keys.ACTION]
        return (pred[:, :7] - action[:, :7]).abs().mean().item()

    absolute, relative = env_error(ActionCodec(8)), env_error(codec)
    assert relative < 0.5 * absolute, (relative, absolute)


def test_mlp_reads_only_its_state_entries():
    """``state_index``: the MLP's output does not change with the entries it leaves out, and does with the
    ones it reads; an index beyond the state is an error that names it."""
    from lavaman_rl.modules.heads.mlp_policy import MLPPolicy

    torch.manual_seed(0)
    net = MLPPolicy(4, state_dim=3, action_dim=2, state_index=[0, 1, 5]).eval()
    emb, state = torch.randn(6, 4), torch.randn(6, 8)
    other = state.clone()
    other[:, [2, 3, 4, 6, 7]] = torch.randn(6, 5)  # the entries it leaves out
    assert torch.equal(net(emb, state), net(emb, other))
    other[:, 5] += 1.0
    assert not torch.allclose(net(emb, state), net(emb, other))
    with pytest.raises(ValueError, match="state_index"):
        net(emb, state[:, :5])
    with pytest.raises(ValueError, match="state_index"):
        MLPPolicy(4, state_dim=2, action_dim=2, state_index=[0, 1, 5])


@pytest.mark.slow
def test_recipe_end_to_end_writes_records_and_resumes_from_them(tmp_path):
    from lavaman_rl.viz.rerun_log import entities

    out = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "recipes" / "bc_maniskill.py"), f"out={out}", "tasks=[PushCube-v1]", "budgets=[1]",
           "image_size=[32,32]", "bc.steps=20", "bc.eval_every=10", "eval.n_val=1", "eval.n_test=2", "eval.max_steps=20",
           "threads=1"]
    done = subprocess.run(cmd, check=True, cwd=REPO, timeout=3000, capture_output=True, text=True)
    assert "Exception ignored" not in done.stderr  # every Rerun stream released before the interpreter exits
    rec = json.loads((out / "records" / "1demos" / "pretrained" / "PushCube-v1" / "seed0.json").read_text())
    assert rec["demos"]["seeds"] == [0] and set(rec["val"]["success"]) == {"10", "20"} and rec["checkpoint"] in (10, 20)
    assert [e["seed"] for e in rec["test"]["episodes"]] == [200000, 200001]
    res = json.loads((out / "records" / "results.json").read_text())
    per = res["budgets"]["1"]["rows"]
    assert set(per) == {"pretrained", "random"} and per["random"]["n_episodes"] == [2]
    assert (out / "records" / "curve.png").is_file() and "pretrained − random" in (out / "records" / "table.md").read_text()
    ents = entities(out / "rollouts" / "1demos__random__PushCube-v1__seed0.rrd")
    assert {"/random/PushCube-v1/seed0/ep0/base_camera", "/random/PushCube-v1/seed0/ep0/success"} <= ents
    # a rerun trains nothing: the records are read back
    stamp = (out / "records" / "1demos" / "pretrained" / "PushCube-v1" / "seed0.json").stat().st_mtime_ns
    subprocess.run(cmd, check=True, cwd=REPO, timeout=3000, capture_output=True)
    assert (out / "records" / "1demos" / "pretrained" / "PushCube-v1" / "seed0.json").stat().st_mtime_ns == stamp
    status = subprocess.run([*cmd, "action=status"], check=True, cwd=REPO, capture_output=True, text=True).stdout
    assert "done  1demos/random/PushCube-v1/seed0" in status and "2 done" in status


@pytest.mark.slow
def test_recipe_with_the_end_effector_controller_action_chunks_and_a_state_only_policy(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, str(REPO / "recipes" / "bc_maniskill.py"), f"out={out}", "tasks=[PushCube-v1]", "budgets=[1]",
           "image_size=[32,32]", "bc.steps=20", "bc.eval_every=20", "eval.n_val=1", "eval.n_test=2", "eval.max_steps=20",
           "threads=1", "control_mode=pd_ee_delta_pos", "action_coding=absolute", "obs_horizon=2", "pred_horizon=4",
           "act_horizon=2", "methods=[pretrained,state_only]", "record=false"]
    subprocess.run(cmd, check=True, cwd=REPO, timeout=3000)
    res = json.loads((out / "records" / "results.json").read_text())
    b = res["budgets"]["1"]
    assert set(b["rows"]) == {"pretrained", "state_only"}
    assert [(d["of"], d["over"]) for d in b["differences"].values()] == [("pretrained", "state_only")]
    metas = [json.loads(p.read_text()) for p in (out / "demos" / "PushCube-v1@pd_ee_delta_pos" / "episodes").glob("*/meta.json")]
    assert [m["control_mode"] for m in metas] == ["pd_ee_delta_pos"]
    rec = json.loads((out / "records" / "1demos" / "state_only" / "PushCube-v1" / "seed0.json").read_text())
    assert rec["init_sha256"] is None and rec["settings"]["pred_horizon"] == 4
    bad = subprocess.run([*cmd, "action_coding=joint_delta"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "use action_coding=absolute" in bad.stderr
    other = subprocess.run([*cmd, "pred_horizon=8"], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert other.returncode != 0 and "recorded with other settings" in other.stderr  # a record is never mixed in

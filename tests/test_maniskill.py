"""ManiSkill3 wrapper: specs, determinism, bad input, motion-planned demonstrations and their pairs, planner
failures vs other exceptions, ParallelEnv and collectors."""

import json

import pytest
import torch
from omegaconf import OmegaConf
from torchrl.envs.utils import check_env_specs

from lavaman_rl import keys
from lavaman_rl.envs.maniskill import TASKS, ManiSkillEnv


@pytest.fixture(scope="module")
def env():
    e = ManiSkillEnv("PickCube-v1", pixels=True, image_size=(48, 48))
    yield e
    e.close()


def test_specs_and_rollout(env):
    check_env_specs(env)
    td = env.rollout(4)
    assert td[keys.OBS_IMAGE].shape == (4, 3, 48, 48) and td[keys.OBS_IMAGE].dtype == torch.uint8
    assert td[keys.INSTRUCTION][0] == TASKS["PickCube-v1"][0]
    assert td["next", keys.REWARD].shape == (4, 1)


def test_same_seed_same_scene(env):
    env.set_seed(11)
    a = env.reset()
    env.set_seed(11)
    b = env.reset()
    assert torch.equal(a[keys.OBS_IMAGE], b[keys.OBS_IMAGE]) and torch.equal(a[keys.OBS_STATE], b[keys.OBS_STATE])
    c = env.reset()  # the next scene
    assert not torch.equal(a[keys.OBS_STATE], c[keys.OBS_STATE])


def test_truncates_at_max_steps():
    e = ManiSkillEnv("PushCube-v1", pixels=False, max_steps=3)
    try:
        td = e.rollout(10, break_when_any_done=True)
        assert td.shape[0] == 3 and bool(td["next", keys.TRUNCATED][-1]) and not bool(td["next", keys.TRUNCATED][0])
        assert keys.OBS_IMAGE not in td.keys(True)
    finally:
        e.close()


def test_bad_input(env):
    with pytest.raises(ValueError, match="unknown ManiSkill task 'Nope'.*PickCube-v1"):
        ManiSkillEnv("Nope")
    env.reset()
    n = env.full_action_spec[keys.ACTION].shape[0]
    with pytest.raises(ValueError, match="expected float"):
        env.step(env.reset().set(keys.ACTION, torch.zeros(n + 1)))
    with pytest.raises(ValueError, match="finite"):
        env.step(env.reset().set(keys.ACTION, torch.full((n,), float("nan"))))


def test_motion_planned_demos_and_pairs(tmp_path):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "recipes"))
    from generate_maniskill_demos import generate

    from lavaman_rl.data.demos import DemoStore
    from lavaman_rl.data.pairs import PairDataset

    cfg = OmegaConf.create({"task": "PickCube-v1", "n": 1, "seed0": 0, "max_tries": 5, "image_size": [48, 48],
                            "out": str(tmp_path), "pairs": True})
    summary = generate(cfg)
    assert summary["n_saved"] == 1
    steps, meta = DemoStore(tmp_path / "episodes")[0]
    assert bool(steps[keys.SUCCESS][-1]) and steps[keys.ACTION].shape[1] == 8  # 7 joints + gripper
    assert meta["instruction"] == TASKS["PickCube-v1"][0]
    pairs = PairDataset(tmp_path / "pairs")
    assert len(pairs) == 1
    assert torch.equal(pairs[0][keys.OBS_IMAGE], steps[keys.OBS_IMAGE][0])
    assert torch.equal(pairs[0][keys.GOAL_IMAGE], steps[keys.OBS_IMAGE][-1])
    # a rerun tries no seed again
    tried = [json.loads(x)["seed"] for x in (tmp_path / "attempts.jsonl").read_text().splitlines()]
    again = generate(cfg)
    assert again["n_saved"] == 1
    assert [json.loads(x)["seed"] for x in (tmp_path / "attempts.jsonl").read_text().splitlines()] == tried
    assert len(PairDataset(tmp_path / "pairs")) == 1  # pairs rebuilt, not appended twice


# -- planner failures vs other exceptions -------------------------------------------------------------
def test_planner_failure_is_a_failed_demo(monkeypatch):
    """mplib's own RuntimeError (here: TOPP cannot time the path) is a failed demo, named in last_plan_status."""
    import toppra.algorithm

    monkeypatch.setattr(toppra.algorithm.TOPPRA, "compute_trajectory", lambda self, *a, **k: None)
    e = ManiSkillEnv("PickCube-v1", pixels=False)
    try:
        assert e.plan_demo(0) is None
        assert e.last_plan_status.startswith("planner failed") and "parameterize" in e.last_plan_status
    finally:
        e.close()


@pytest.mark.parametrize("exc", [ValueError("recorder broke"), RuntimeError("env broke")])
def test_non_planner_exception_propagates(monkeypatch, exc):
    """Exceptions not raised by the planner (even RuntimeErrors from elsewhere) are not failed demos."""
    from mani_skill.examples.motionplanning.panda import solutions

    def solve(env, seed=None, debug=False, vis=False):
        env.reset(seed=seed)
        raise exc

    monkeypatch.setattr(solutions, "solvePickCube", solve)
    e = ManiSkillEnv("PickCube-v1", pixels=False)
    try:
        with pytest.raises(type(exc), match=str(exc)):
            e.plan_demo(0)
    finally:
        e.close()


# -- TorchRL batched envs and collectors --------------------------------------------------------------
@pytest.mark.slow
def test_parallel_env_and_collector():
    """Two workers under ParallelEnv, then a Collector over them: batched specs, per-worker seeds, resets
    after truncation, the instruction carried along."""
    import functools

    from torchrl.collectors import Collector
    from torchrl.envs import ParallelEnv

    make = functools.partial(ManiSkillEnv, "PushCube-v1", pixels=True, image_size=(32, 32), max_steps=3)
    penv = ParallelEnv(2, make)
    try:
        check_env_specs(penv)
        penv.set_seed(5)
        td = penv.reset()
        assert td[keys.OBS_IMAGE].shape == (2, 3, 32, 32)
        assert not torch.equal(td[keys.OBS_STATE][0], td[keys.OBS_STATE][1])  # workers build different scenes
        assert list(td[keys.INSTRUCTION]) == [TASKS["PushCube-v1"][0]] * 2
        col = Collector(penv, policy=None, frames_per_batch=8, total_frames=16)
        batches = list(col)
        col.shutdown()
        assert len(batches) == 2 and all(b.batch_size == (2, 4) for b in batches)
        trunc = torch.cat([b["next", keys.TRUNCATED].squeeze(-1) for b in batches], dim=1)
        assert trunc.sum(dim=1).tolist() == [2, 2]  # 8 steps per worker, truncated at steps 3 and 6
        assert batches[0][keys.OBS_IMAGE].dtype == torch.uint8
    finally:
        if not penv.is_closed:
            penv.close()

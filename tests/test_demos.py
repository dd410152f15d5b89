"""DemoStore: atomic episode directories of TensorDict memmaps + JSON metadata."""

import os
from multiprocessing import get_context

import pytest
import torch
from tensordict import NonTensorStack, TensorDict

from lavaman_rl.data.demos import DemoStore


def _episode(t: int, fill: int) -> TensorDict:
    return TensorDict(
        {
            ("observation", "image"): torch.full((t, 3, 8, 4), fill, dtype=torch.uint8),
            ("action", "pick"): torch.randn(t, 3),
            "reward": torch.full((t, 1), 1.0 / t),
            "language_instruction": NonTensorStack(*[f"step {i}" for i in range(t)]),
        },
        batch_size=[t],
    )


def test_append_read_roundtrip(tmp_path):
    store = DemoStore(tmp_path / "demos")
    assert len(store) == 0 and store.seeds() == set()
    eps = [_episode(3, 7), _episode(1, 9)]
    for seed, ep in zip([4, 10], eps):
        assert store.append(ep, {"seed": seed, "task": "t", "total_reward": 1.0}) == len(store) - 1
    store = DemoStore(tmp_path / "demos")  # reopen
    assert len(store) == 2 and store.seeds() == {4, 10}
    td, meta = store[1]
    assert meta == {"seed": 10, "task": "t", "total_reward": 1.0}
    assert td.batch_size == (1,) and td["observation", "image"].dtype == torch.uint8
    assert torch.equal(store[0][0]["action", "pick"], eps[0]["action", "pick"])
    assert list(store[0][0]["language_instruction"]) == ["step 0", "step 1", "step 2"]
    assert [m["seed"] for _, m in store] == [4, 10]
    with pytest.raises(IndexError):
        store[2]


def test_bad_input_and_no_partial_episode(tmp_path):
    store = DemoStore(tmp_path)
    with pytest.raises(ValueError, match="batch size"):
        store.append(TensorDict({"a": torch.zeros(2, 3)}, batch_size=[2, 3]), {})
    with pytest.raises(TypeError, match="meta"):
        store.append(_episode(2, 0), {"bad": object()})
    assert len(store) == 0 and not any(p.name.startswith(".tmp") for p in tmp_path.iterdir())


def _writer(args):
    root, seed = args
    DemoStore(root).append(_episode(2, seed), {"seed": seed})


def test_concurrent_writers(tmp_path):
    with get_context("spawn").Pool(2) as pool:
        pool.map(_writer, [(str(tmp_path), s) for s in range(6)])
    store = DemoStore(tmp_path)
    assert len(store) == 6 and store.seeds() == set(range(6))
    assert sorted(os.listdir(tmp_path)) == [f"ep_{i:06d}" for i in range(6)]


def test_episode_instructions_one_per_step_from_steps_or_metadata():
    from tensordict import NonTensorStack, TensorDict

    from lavaman_rl import keys
    from lavaman_rl.data.demos import episode_instructions

    steps = TensorDict({"reward": torch.zeros(3, 1)}, batch_size=[3])
    own = steps.clone()
    own.set(keys.INSTRUCTION, NonTensorStack("a", "b", "c"))
    assert episode_instructions(own, {"instructions": ["x"]}) == ["a", "b", "c"]  # the steps' own win
    assert episode_instructions(steps, {"instructions": ["x", "y"]}) == ["x", "y", "y"]
    assert episode_instructions(steps, {"instruction": "z"}) == ["z", "z", "z"]
    with pytest.raises(KeyError, match="seed 7"):
        episode_instructions(steps, {"seed": 7})


class _PlannerStub:
    """A ManiSkill env whose planner solves every scene whose seed is not divisible by 3."""

    task, instruction, control_mode = "PickCube-v1", "pick up the cube", "pd_joint_pos"

    def __init__(self, *a, **k):
        self.last_plan_status = None
        self.closed = False

    def demo(self, seed):
        if seed % 3 == 0:
            self.last_plan_status = "planner failed: no IK"
            return None
        self.last_plan_status = "success"
        return TensorDict({"action": torch.full((2, 8), float(seed))}, [2])

    def close(self):
        self.closed = True


def test_maniskill_collector_keeps_the_first_solved_scenes_and_logs_every_failure(tmp_path, monkeypatch):
    import json

    from lavaman_rl.data import seeded_demos
    from lavaman_rl.data.collect import collect_maniskill_demos

    monkeypatch.setattr(seeded_demos, "maniskill_env", _PlannerStub)
    rep = collect_maniskill_demos("PickCube-v1", tmp_path, n=4, image_size=(8, 8), seed0=0, max_tries=10)
    assert DemoStore(tmp_path / "episodes").seeds() == {1, 2, 4, 5}  # 0 and 3 unsolved
    assert rep["saved"] == 4 and rep["tried"] == 6 and rep["failures"] == {"planner failed: no IK": 2}
    log = [json.loads(x) for x in (tmp_path / "attempts.jsonl").read_text().splitlines()]
    assert [r["seed"] for r in log] == [0, 1, 2, 3, 4, 5]
    assert [r.get("status") for r in log if not r["saved"]] == ["planner failed: no IK"] * 2
    # more demos later: the scenes tried are not planned again, the next ones are
    rep = collect_maniskill_demos("PickCube-v1", tmp_path, n=6, image_size=(8, 8), seed0=0, max_tries=10)
    assert DemoStore(tmp_path / "episodes").seeds() == {1, 2, 4, 5, 7, 8}
    assert rep["tried"] == 9 and [json.loads(x)["seed"] for x in (tmp_path / "attempts.jsonl").read_text().splitlines()] == list(range(9))

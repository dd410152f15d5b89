"""Evaluation episodes: the split's first seeds whose scene builds, unbuildable ones skipped and listed."""

import pytest

from lavaman_rl.envs.tabletop import SceneBuildError
from lavaman_rl.evaluate import tabletop


class _NoEnv:
    def close(self):
        pass


def _fake_episode(bad):
    def run(env, policy, seed, recorder=None, method="policy", task=""):
        if seed in bad:
            raise SceneBuildError(f"no free pose (seed {seed})")
        return {"seed": seed, "total_reward": 1.0 if seed % 4 == 1 else 0.5, "success": seed % 4 == 1, "steps": 1}
    return run


def test_unbuildable_seeds_are_skipped_for_the_next_ones(monkeypatch, tmp_path):
    monkeypatch.setattr(tabletop, "_make_env", lambda task, split, mode: _NoEnv())
    monkeypatch.setattr(tabletop, "run_episode", _fake_episode({3, 7}))
    res = tabletop.evaluate_policy(None, ["packing-boxes-pairs"], "val", 4, progress=False,
                                   episodes_path=tmp_path / "ep.jsonl")
    row = res["packing-boxes-pairs"]
    assert row["n_episodes"] == 4 and row["unbuildable_seeds"] == [3, 7]
    seeds = [int(ln.split('"seed": ')[1].split(",")[0]) for ln in (tmp_path / "ep.jsonl").read_text().splitlines()]
    assert seeds == [1, 5, 9, 11]  # val seeds 1, 3, 5, ... without 3 and 7
    assert row["score"] == pytest.approx(100 * (1.0 + 1.0 + 1.0 + 0.5) / 4)  # seeds 1, 5, 9 score 1, 11 scores 0.5


def test_too_many_unbuildable_seeds_is_an_error(monkeypatch):
    monkeypatch.setattr(tabletop, "_make_env", lambda task, split, mode: _NoEnv())
    monkeypatch.setattr(tabletop, "run_episode", _fake_episode(set(range(10_000))))
    with pytest.raises(RuntimeError, match="seeds build a scene"):
        tabletop.evaluate_policy(None, ["packing-boxes-pairs"], "val", 3, progress=False)


def test_a_real_unbuildable_val_seed_raises_scene_build_error():
    """Val seed 9 of packing-boxes-pairs leaves no free pose for a box (the case the rule exists for)."""
    from lavaman_rl.envs.tabletop import TabletopEnv

    env = TabletopEnv(task="packing-boxes-pairs", split="val")
    try:
        env.set_seed(9)
        with pytest.raises(SceneBuildError):
            env.reset()
        env.set_seed(11)
        assert env.reset() is not None  # the env is usable after a failed build
    finally:
        env.close()

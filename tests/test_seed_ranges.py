"""Seed hygiene: pretraining never sees a scene of a fine-tuning split. The purposes' ranges are
disjoint, every consumer stays inside its range for every task (OOPP included), the shipped
weights' pretraining config lies in the pretraining range, and the pair generator refuses an
evaluation seed, naming it and its split."""

from pathlib import Path

import pytest
from omegaconf import OmegaConf

from lavaman_rl.data.seeds import (EVALUATION_PURPOSES, SEED_RANGES, check_seeds, purpose_of, seed_spans,
                                   split_seed_range, split_seeds)
from lavaman_rl.envs.tabletop.tasks.registry import TASKS
from lavaman_rl.evaluate.tabletop import MAX_UNBUILDABLE

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def _overlap(a: range, b: range) -> bool:
    """Whether two ranges share an element (arithmetic, no enumeration of millions of seeds)."""
    lo, hi = max(a.start, b.start), min(a.stop, b.stop)
    if lo >= hi:
        return False
    if a.step == b.step == 2 and a.start % 2 != b.start % 2:
        return False  # interleaved parities
    return True


def test_purpose_ranges_are_pairwise_disjoint():
    names = list(SEED_RANGES)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not _overlap(SEED_RANGES[a], SEED_RANGES[b]), (a, b)
    assert _overlap(range(0, 10, 2), range(4, 8))  # the check can fail


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_consumer_of_every_task_stays_in_its_range(task):
    """For each task: the seeds the evaluation harness tries (val and test, 100 episodes each), the
    seeds the demo collectors draw (train), the shipped weights' pretraining and held-out pretext seeds
    (recipes/config/pretrain_preset/tiny_tabletop.yaml, with the recipe's first seeds)."""
    used = {"val": split_seeds("val", 2 * 100 + MAX_UNBUILDABLE), "test": split_seeds("test", 2 * 100 + MAX_UNBUILDABLE),
            "train": list(split_seed_range("train"))}
    base = OmegaConf.load(RECIPES / "config" / "pretrain_goal_image.yaml").data.generate
    preset = OmegaConf.load(RECIPES / "config" / "pretrain_preset" / "tiny_tabletop.yaml").data.generate
    n_train = max(preset.train.values())  # the same first seed for every task: the largest count covers all
    n_held = max([*preset.heldout.values(), *preset.heldout_inter.values()])
    used["pretrain"] = list(range(base.seed, base.seed + n_train))
    used["pretext_heldout"] = list(range(base.heldout_seed, base.heldout_seed + n_held))
    for purpose, seeds in used.items():
        check_seeds(seeds, purpose, task)
    for a in used:
        for b in used:
            if a < b:
                assert not set(used[a]) & set(used[b]), (task, a, b)


def test_pair_generator_refuses_evaluation_seeds_naming_seed_and_split(tmp_path):
    from lavaman_rl.data.sim_pairs import generate_sim_pairs

    for task, seed, split in (("put-block-in-bowl", 1, "val"), ("packing-objects-seq", 10001, "test"),
                              ("packing-objects-inter-seq", 0, "train")):
        with pytest.raises(ValueError, match=rf"seed {seed} of {task} belongs to {split} \(a fine-tuning split\)"):
            generate_sim_pairs(tmp_path / "p", tmp_path / "d", {task: 3}, seed=seed)
    with pytest.raises(ValueError, match="belongs to pretext_heldout"):  # held-out pretext scenes are not pretraining's
        generate_sim_pairs(tmp_path / "p", tmp_path / "d", {"put-block-in-bowl": 2}, seed=100_000)
    with pytest.raises(ValueError, match="belongs to pretrain"):
        generate_sim_pairs(tmp_path / "p", tmp_path / "d", {"put-block-in-bowl": 2}, seed=1_000_000,
                           purpose="pretext_heldout")
    assert not (tmp_path / "d").exists()  # refused before any rollout


def test_split_seeds_stop_at_the_end_of_their_range():
    assert split_seeds("val", 3) == [1, 3, 5] and split_seeds("test", 2) == [10001, 10003]
    assert split_seed_range("train")[-1] == 9998
    with pytest.raises(ValueError, match="val range"):
        split_seeds("val", 5001)
    assert {purpose_of(s) for s in (0, 1, 10000, 99999, 100000, 1_000_000)} == {*EVALUATION_PURPOSES, "pretext_heldout",
                                                                               "pretrain"}


def test_seed_spans_compact_consecutive_seeds():
    assert seed_spans([5, 1, 2, 3, 9, 10]) == [[1, 3], [5, 5], [9, 10]]

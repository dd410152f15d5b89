"""CLIPort's episode rules shared by every collector and evaluator: the seeds of each split (train
0, 2, 4, …; val 1, 3, …; test 10001, 10003, …) and the total reward above which an episode counts as
solved."""

from __future__ import annotations

__all__ = ["SUCCESS_THRESHOLD", "FIRST_SEED", "first_seed", "split_seeds"]

SUCCESS_THRESHOLD = 0.99
FIRST_SEED = {"train": 0, "val": 1, "test": 10001}


def first_seed(split: str) -> int:
    """The first CLIPort seed of ``split``; its seeds then step by 2."""
    if split not in FIRST_SEED:
        raise ValueError(f"split: expected one of {sorted(FIRST_SEED)}, got {split!r}")
    return FIRST_SEED[split]


def split_seeds(split: str, n: int) -> list[int]:
    """CLIPort's first ``n`` seeds of ``split``: train 0, 2, 4, …; val 1, 3, 5, …; test 10001, 10003, …"""
    start = first_seed(split)
    return [start + 2 * i for i in range(n)]

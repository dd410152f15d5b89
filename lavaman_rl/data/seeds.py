"""Which scene seeds each job may use, and CLIPort's episode rules.

A tabletop / OOPP scene is a function of its task and seed, so keeping pretraining away from the
scenes fine-tuning is chosen and scored on is a matter of seed ranges. Every seed belongs to exactly
one *purpose* (the same ranges for every task, OOPP included):

=================== ========================== =============================================
purpose             seeds                      used by
=================== ========================== =============================================
``train``           0, 2, 4, …, 9998           fine-tuning demonstrations (CLIPort train)
``val``             1, 3, 5, …, 9999           checkpoint selection (CLIPort val)
``test``            10000 … 99999 (10001, …)   the test episodes, read once (CLIPort test)
``pretext_heldout`` 100000 … 999999            held-out pretext pairs (pretext metrics)
``pretrain``        1000000 … 9999999          pretraining pairs
=================== ========================== =============================================

``check_seeds(seeds, purpose)`` refuses a seed outside its purpose's range and names the purpose
that owns it; the pair generator calls it for every seed, and the demo collectors and the
evaluation harness stay inside their split's range (``split_seed_range``; ``split_seeds`` raises past
its end).
"""

from __future__ import annotations

from typing import Iterable

from lavaman_rl.workspace import SUCCESS_THRESHOLD  # re-exported: the demo collectors read it here

__all__ = ["SUCCESS_THRESHOLD", "FIRST_SEED", "SEED_RANGES", "EVALUATION_PURPOSES", "first_seed", "split_seed_range",
           "split_seeds",
           "purpose_of", "check_seeds", "seed_spans"]

FIRST_SEED = {"train": 0, "val": 1, "test": 10001}

SEED_RANGES: dict[str, range] = {
    "train": range(0, 10_000, 2),
    "val": range(1, 10_000, 2),
    "test": range(10_000, 100_000),
    "pretext_heldout": range(100_000, 1_000_000),
    "pretrain": range(1_000_000, 10_000_000),
}
EVALUATION_PURPOSES = ("train", "val", "test")  # the fine-tuning splits: never in a pretraining pair


def _describe(purpose: str) -> str:
    r = SEED_RANGES[purpose]
    step = " (every other seed)" if r.step == 2 else ""
    return f"{r.start}…{r.stop - 1}{step}"


def first_seed(split: str) -> int:
    """The first CLIPort seed of ``split``; its seeds then step by 2."""
    if split not in FIRST_SEED:
        raise ValueError(f"split: expected one of {sorted(FIRST_SEED)}, got {split!r}")
    return FIRST_SEED[split]


def split_seed_range(split: str) -> range:
    """Every CLIPort seed of ``split`` in order, inside its range: train 0, 2, …, 9998; val 1, 3, …,
    9999; test 10001, 10003, …, 99999 (the demo collectors draw from it)."""
    return range(first_seed(split), SEED_RANGES[split].stop, 2)


def split_seeds(split: str, n: int) -> list[int]:
    """CLIPort's first ``n`` seeds of ``split``: train 0, 2, 4, …; val 1, 3, 5, …; test 10001, 10003, …
    Raises when ``n`` seeds would leave the split's range (``SEED_RANGES``)."""
    seeds = split_seed_range(split)
    if n > len(seeds):
        raise ValueError(f"{n} {split} seeds asked for; the {split} range {_describe(split)} holds {len(seeds)}")
    return list(seeds[:n])


def purpose_of(seed: int) -> str:
    """The purpose whose range holds ``seed``."""
    for purpose, r in SEED_RANGES.items():
        if int(seed) in r:
            return purpose
    raise ValueError(f"seed {seed} is in no seed range ({', '.join(f'{p}: {_describe(p)}' for p in SEED_RANGES)})")


def check_seeds(seeds: Iterable[int], purpose: str, task: str | None = None) -> None:
    """Raise ``ValueError`` naming the first seed of ``seeds`` outside ``purpose``'s range, and the
    purpose (split) it belongs to."""
    if purpose not in SEED_RANGES:
        raise ValueError(f"purpose: expected one of {sorted(SEED_RANGES)}, got {purpose!r}")
    for s in seeds:
        if int(s) not in SEED_RANGES[purpose]:
            owner = purpose_of(s) if 0 <= int(s) < SEED_RANGES["pretrain"].stop else "no range"
            what = f" of {task}" if task else ""
            kind = " (a fine-tuning split)" if owner in EVALUATION_PURPOSES else ""
            raise ValueError(f"seed {int(s)}{what} belongs to {owner}{kind}, not to {purpose}: {purpose} seeds are "
                             f"{_describe(purpose)}")


def seed_spans(seeds: Iterable[int]) -> list[list[int]]:
    """Sorted seeds as inclusive runs ``[[first, last], ...]`` of consecutive integers (a compact record)."""
    spans: list[list[int]] = []
    for s in sorted({int(s) for s in seeds}):
        if spans and s == spans[-1][1] + 1:
            spans[-1][1] = s
        else:
            spans.append([s, s])
    return spans

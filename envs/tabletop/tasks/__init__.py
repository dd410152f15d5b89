"""Tabletop tasks, registered by name in ``TASKS`` (name -> Task subclass).

Add a task by subclassing ``Task`` and calling ``register(cls)`` (or adding it below).
"""

from __future__ import annotations

from .base import Goal, SceneBuildError, Task
from .assembling_kits_seq import AssemblingKitsSeq
from .packing_boxes_pairs import PackingBoxesPairs
from .put_block_in_bowl import PutBlockInBowl
from .separating_piles import SeparatingPiles
from .stack_block_pyramid_seq import StackBlockPyramidSeq
from .towers_of_hanoi_seq import TowersOfHanoiSeq

TASKS: dict[str, type[Task]] = {}


def register(cls: type[Task]) -> type[Task]:
    """Add a ``Task`` subclass to ``TASKS`` under ``cls.name`` (usable as a decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Task)):
        raise TypeError(f"register: expected a Task subclass, got {cls!r}")
    TASKS[cls.name] = cls
    return cls


for _cls in (PutBlockInBowl, StackBlockPyramidSeq, TowersOfHanoiSeq, PackingBoxesPairs,
             AssemblingKitsSeq, SeparatingPiles):
    register(_cls)

__all__ = ["TASKS", "Task", "Goal", "SceneBuildError", "register"]
from . import packing_objects  # noqa: E402,F401  (OOPP packing tasks register themselves)

"""Tabletop tasks, registered by name in ``TASKS`` (name -> Task subclass).

Add a task by subclassing ``Task`` and calling ``register(cls)`` (or adding it below).
"""

from __future__ import annotations

from .base import Goal, SceneBuildError, Task
from .registry import TASKS, register
from .assembling_kits_seq import AssemblingKitsSeq
from .packing_boxes_pairs import PackingBoxesPairs
from .put_block_in_bowl import PutBlockInBowl
from .separating_piles import SeparatingPiles
from .stack_block_pyramid_seq import StackBlockPyramidSeq
from .towers_of_hanoi_seq import TowersOfHanoiSeq

for _cls in (PutBlockInBowl, StackBlockPyramidSeq, TowersOfHanoiSeq, PackingBoxesPairs,
             AssemblingKitsSeq, SeparatingPiles):
    register(_cls)

__all__ = ["TASKS", "Task", "Goal", "SceneBuildError", "register"]
from . import packing_objects  # noqa: E402,F401  (OOPP packing tasks register themselves)

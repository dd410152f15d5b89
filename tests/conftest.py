"""Shared fixtures; the recipes' config schemas registered for tests that compose recipe configs."""

from pathlib import Path

import numpy as np
import pytest
import torch

from lavaman_rl.data.pairs import PairWriter
from lavaman_rl.studies.ablations import OOPP_SOURCE
from lavaman_rl.train.configs import register_configs

register_configs()


@pytest.fixture(scope="module")
def one_thread():
    """Small models gain little from threads and stall badly when the shared CPUs are busy."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def write_square_pairs(root: Path, n: int, seed: int, size=(160, 80)) -> None:
    """``n`` pairs of a coloured square moving, alternately of source tabletop and oopp."""
    rng = np.random.default_rng(seed)
    colours = {"red": (220, 40, 40), "green": (40, 200, 60), "blue": (40, 60, 220)}
    h, w = size
    side = min(h, w) // 5
    with PairWriter(root) as wr:
        for i in range(n):
            name, rgb = list(colours.items())[i % 3]
            start = torch.full((3, h, w), 90, dtype=torch.uint8)
            goal = start.clone()
            for img in (start, goal):
                r, c = int(rng.integers(0, h - side)), int(rng.integers(0, w - side))
                img[:, r:r + side, c:c + side] = torch.tensor(rgb, dtype=torch.uint8)[:, None, None]
            wr.add(start, goal, f"move the {name} block", source=OOPP_SOURCE if i % 2 else "tabletop")

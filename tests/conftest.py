"""Shared fixtures; the recipes' config schemas registered for tests that compose recipe configs."""

import pytest
import torch

from lavaman_rl.train.configs import register_configs

register_configs()


@pytest.fixture(scope="module")
def one_thread():
    """Small models gain little from threads and stall badly when the shared CPUs are busy."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)

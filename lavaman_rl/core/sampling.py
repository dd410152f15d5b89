"""Minibatches of a fixed training set through TorchRL's replay buffer.

``uniform_buffer(data, batch_size, generator)`` puts ``data`` (a TensorDict ``[N]``: the samples
themselves, or the indices of samples that stay memory-mapped elsewhere) into a
``TensorDictReplayBuffer`` over a ``LazyTensorStorage`` with a ``RandomSampler``: every ``sample()``
draws ``batch_size`` rows uniformly with replacement, from ``generator``, so a trainer that checkpoints
the generator's state resumes the same sequence of batches.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

__all__ = ["uniform_buffer"]


def uniform_buffer(data: TensorDictBase, batch_size: int, generator: torch.Generator) -> TensorDictReplayBuffer:
    """A replay buffer holding the rows of ``data [N]``, sampling ``batch_size`` of them per ``sample()``."""
    if data.batch_dims != 1 or data.batch_size[0] < 1:
        raise ValueError(f"data: expected a TensorDict [N] with N >= 1, got batch size {list(data.batch_size)}")
    if batch_size < 1:
        raise ValueError(f"batch_size: expected >= 1, got {batch_size}")
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(data.batch_size[0]), sampler=RandomSampler(),
                                    batch_size=batch_size, generator=generator)
    buffer.extend(data)
    return buffer

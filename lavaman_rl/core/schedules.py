"""Learning-rate schedules shared by the trainers."""

from __future__ import annotations

import math

__all__ = ["warmup_cosine"]


def warmup_cosine(warmup: int, total: int, min_ratio: float = 0.0):
    """LambdaLR factor: linear warmup to 1 over ``warmup`` steps, then cosine to ``min_ratio``."""

    def f(step: int) -> float:
        if warmup > 0 and step < warmup:
            return (step + 1) / warmup
        t = min(1.0, (step - warmup) / max(1, total - warmup))
        return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * t))

    return f

"""How many CPU threads a process computes with: one setting for torch and for the BLAS under numpy/scipy.

``torch.set_num_threads`` sizes torch's own pool only. numpy and scipy each load an OpenBLAS that
starts one thread per core by itself, so a process told to use one core still wakes two BLAS threads
on every LAPACK call. When every core is already busy (two study workers on two cores) such a call can
stall for seconds: scipy's Delaunay point location behind an OOPP object's footprint
(``envs.oopp.scene.footprint_points``) took 2–5 s instead of ~1 ms on one mesh in three with the BLAS
at two threads, and ~1 ms on every mesh at one (docs/tabletop_finetune.md, "Evaluation speed").

``set_threads(n)`` limits both: torch, every BLAS already loaded (``threadpoolctl``) and, through
``OPENBLAS_NUM_THREADS``, one loaded later in this process or in a process it starts.
"""

from __future__ import annotations

import os

import torch
from threadpoolctl import threadpool_limits

__all__ = ["set_threads"]


def set_threads(n: int) -> None:
    """Compute with ``n`` threads from now on: torch's intra-op pool and every BLAS (``n >= 1``)."""
    n = int(n)
    if n < 1:
        raise ValueError(f"threads: expected >= 1, got {n}")
    torch.set_num_threads(n)
    os.environ["OPENBLAS_NUM_THREADS"] = str(n)
    threadpool_limits(limits=n, user_api="blas")

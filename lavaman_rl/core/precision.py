"""Mixed precision: which autocast dtype a run uses on the machine at hand."""

from __future__ import annotations

from pathlib import Path

import torch

__all__ = ["cpu_has_bf16", "autocast_dtype", "machine_info"]


def cpu_has_bf16() -> bool:
    """True when /proc/cpuinfo lists AVX512_BF16 or AMX-BF16 (fast bf16 matmuls on CPU)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def autocast_dtype(amp: str, device: torch.device) -> torch.dtype | None:
    """bf16 for "bf16", and for "auto" on CUDA or bf16-capable CPUs; None (fp32) otherwise."""
    if amp == "fp32":
        return None
    if amp == "bf16" or device.type == "cuda" or cpu_has_bf16():
        return torch.bfloat16
    return None


def machine_info() -> dict:
    """What a measured number ran on: ``{cpu, amx, avx512_bf16, cores, torch, threads}`` (the CPU model
    as ``lscpu`` names it, from /proc/cpuinfo)."""
    import os

    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        info = ""
    model = next((ln.split(":", 1)[1].strip() for ln in info.splitlines() if ln.startswith("model name")), "unknown")
    return {"cpu": model, "amx": "amx_bf16" in info, "avx512_bf16": "avx512_bf16" in info,
            "cores": os.cpu_count(), "torch": torch.__version__, "threads": torch.get_num_threads()}

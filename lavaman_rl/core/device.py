"""Which device a trainer or evaluator runs on: one helper for all of them.

``resolve_device("auto")`` is the first CUDA device when one is present, else the CPU; ``"cpu"``,
``"cuda"`` and ``"cuda:<i>"`` name one. Asking for CUDA on a machine without it is an error naming
the setting, not a silent fall-back. ``pin_memory(device)``: whether host batches should be pinned
(CUDA only).
"""

from __future__ import annotations

import torch

__all__ = ["resolve_device", "pin_memory", "to_device"]


def resolve_device(spec: str | torch.device | None = "auto") -> torch.device:
    """``"auto"`` (or None) → ``cuda`` when available, else ``cpu``; ``"cpu"``, ``"cuda"``, ``"cuda:<i>"``
    as named. Raises ``ValueError`` for any other string and when CUDA is asked for but absent."""
    if isinstance(spec, torch.device):
        spec = str(spec)
    spec = "auto" if spec is None else str(spec)
    if spec == "auto":
        return torch.device("cuda") if torch.cuda.is_available() else torch.device("cpu")
    if spec != "cpu" and not spec.startswith("cuda"):
        raise ValueError(f"device: expected 'auto', 'cpu', 'cuda' or 'cuda:<index>', got {spec!r}")
    try:
        dev = torch.device(spec)
    except RuntimeError as e:
        raise ValueError(f"device: {spec!r} is not a device name ({e})") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device={spec!r}, but this machine has no CUDA device (torch {torch.__version__}); "
                             "use device=auto or device=cpu")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"device={spec!r}: only {torch.cuda.device_count()} CUDA device(s) here")
    return dev


def pin_memory(device: torch.device) -> bool:
    """Pin host tensors before copying them to ``device`` (only helps, and only works, with CUDA)."""
    return device.type == "cuda"


def to_device(td, device: torch.device):
    """A TensorDict (or tensor) on ``device``: pinned and copied asynchronously to CUDA, unchanged on CPU."""
    if device.type == "cpu":
        return td
    if pin_memory(device):
        td = td.pin_memory()
    return td.to(device, non_blocking=True)

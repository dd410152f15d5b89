"""Training checkpoints of every trainer: the model + optimiser/scheduler/step/RNG state, written atomically.

Layout of a checkpoint directory ``ckpt_dir/step_00001000/``::

    model.safetensors   trainable weights and buffers (frozen parameters such as the text tower
                        are rebuilt from the model config and not stored)
    config.json         the model config (``dataclasses.asdict(model.config)``) when it has one
    train_state.pt      {"step", "optimizer", "scheduler", "rng", "extra"}; "rng" is
                        :func:`rng_state`'s layout (python, numpy, torch, named generators, cuda)

A trainer whose model has its own saved form passes ``write_model`` (the affordance fine-tuning
writes ``save_affordance``'s directory, loadable by ``load_affordance``, in place of the first two
files) and its own directory ``name``. Every checkpoint is written to a temporary directory and
renamed into place, then ``latest`` (a one-line file naming it) is replaced atomically; a crash never
leaves a half checkpoint that ``latest`` points to. ``keep`` bounds how many are kept.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
import shutil
import uuid
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from lavaman_rl.atomic import atomic_write, atomic_write_text

WEIGHTS = "model.safetensors"
STATE = "train_state.pt"
LEGACY_STATE = "trainer.pt"  # the fine-tuning state file of earlier runs (read for resuming)
LATEST = "latest"


def rng_state(generators: dict[str, torch.Generator] | None = None) -> dict:
    """Snapshot of python/numpy/torch (and CUDA) RNGs plus named ``torch.Generator``s."""
    st = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
          "generators": {k: g.get_state() for k, g in (generators or {}).items()}}
    if torch.cuda.is_available():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def set_rng_state(st: dict, generators: dict[str, torch.Generator] | None = None) -> None:
    random.setstate(st["python"])
    np.random.set_state(st["numpy"])
    torch.set_rng_state(st["torch"])
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])
    for k, g in (generators or {}).items():
        if k in st["generators"]:
            g.set_state(st["generators"][k])


def _frozen_names(model: torch.nn.Module) -> set[str]:
    return {n for n, p in model.named_parameters() if not p.requires_grad}


def trainable_state_dict(model: torch.nn.Module) -> dict[str, torch.Tensor]:
    """State dict without frozen parameters; tensors detached, contiguous and unshared (safetensors)."""
    frozen = _frozen_names(model)
    out, seen = {}, set()
    for k, v in model.state_dict().items():
        if k in frozen:
            continue
        t = v.detach().cpu().contiguous()
        if t.data_ptr() in seen:  # tied weights: store a copy
            t = t.clone()
        seen.add(t.data_ptr())
        out[k] = t
    return out


def _write_weights(model: torch.nn.Module, directory: Path, step: int) -> None:
    state = trainable_state_dict(model)
    atomic_write(directory / WEIGHTS, lambda tmp: save_file(state, tmp, metadata={"step": str(step)}))
    cfg = getattr(model, "config", None)
    if cfg is not None and dataclasses.is_dataclass(cfg):
        (directory / "config.json").write_text(json.dumps(dataclasses.asdict(cfg), indent=1, default=str))


def train_state(step: int, optimizer=None, scheduler=None, generators: dict[str, torch.Generator] | None = None,
                extra: dict | None = None) -> dict:
    """What ``train_state.pt`` holds: ``{"step", "optimizer", "scheduler", "rng", "extra"}``."""
    return {"step": step,
            "optimizer": optimizer.state_dict() if optimizer is not None else None,
            "scheduler": scheduler.state_dict() if scheduler is not None else None,
            "rng": rng_state(generators), "extra": extra or {}}


def save_checkpoint(ckpt_dir: str | os.PathLike, step: int, model: torch.nn.Module,
                    optimizer: torch.optim.Optimizer | None = None, scheduler=None,
                    generators: dict[str, torch.Generator] | None = None, extra: dict | None = None,
                    keep: int | None = 3, write_model: Callable[[torch.nn.Module, Path], object] | None = None,
                    name: str | None = None) -> Path:
    """Write ``ckpt_dir/<name>`` (default ``step_{step:08d}``) atomically and point ``latest`` at it;
    returns its path. ``write_model(model, directory)`` replaces the default weights + config files."""
    ckpt_dir = Path(ckpt_dir)
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    name = name or f"step_{step:08d}"
    final = ckpt_dir / name
    tmp = ckpt_dir / f".tmp-{name}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        if write_model is None:
            _write_weights(model, tmp, step)
        else:
            write_model(model, tmp)
        torch.save(train_state(step, optimizer, scheduler, generators, extra), tmp / STATE)
        if final.exists():
            shutil.rmtree(final)
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    atomic_write_text(ckpt_dir / LATEST, name + "\n")
    if keep is not None:
        for p in list_checkpoints(ckpt_dir)[:-keep]:
            shutil.rmtree(p, ignore_errors=True)
    return final


def list_checkpoints(ckpt_dir: str | os.PathLike) -> list[Path]:
    """The complete checkpoints ``ckpt_dir/step_*`` (those with a train state), in step order."""
    root = Path(ckpt_dir)
    if not root.is_dir():
        return []
    found = [p for p in root.iterdir() if p.is_dir() and p.name.startswith("step_") and p.name[5:].isdigit()
             and ((p / STATE).is_file() or (p / LEGACY_STATE).is_file())]
    return sorted(found, key=lambda p: int(p.name[5:]))


def latest_checkpoint(ckpt_dir: str | os.PathLike) -> Path | None:
    """The checkpoint ``latest`` names, or None when there is none."""
    f = Path(ckpt_dir) / LATEST
    if not f.is_file():
        return None
    p = Path(ckpt_dir) / f.read_text().strip()
    if not (p / WEIGHTS).is_file() or not (p / STATE).is_file():
        raise FileNotFoundError(f"{f} names {p.name}, which is incomplete (needs {WEIGHTS} and {STATE})")
    return p


def checkpoint_step(path: str | os.PathLike) -> int:
    """The step of a checkpoint directory ``.../step_00001000`` (1000)."""
    name = Path(path).name
    if not name.startswith("step_") or not name[5:].isdigit():
        raise ValueError(f"{path}: not a checkpoint directory (expected a name step_XXXXXXXX)")
    return int(name[5:])


def checkpoint_at(ckpt_dir: str | os.PathLike, step: int) -> Path:
    """The complete checkpoint of ``step`` in ``ckpt_dir``; FileNotFoundError naming it otherwise."""
    p = Path(ckpt_dir) / f"step_{int(step):08d}"
    if not (p / WEIGHTS).is_file() or not (p / STATE).is_file():
        raise FileNotFoundError(f"checkpoint {p} is missing or incomplete (needs {WEIGHTS} and {STATE})")
    return p


def load_weights(path: str | os.PathLike, model: torch.nn.Module) -> None:
    """Load ``model.safetensors`` of a checkpoint into ``model``; only frozen parameters may be absent."""
    path = Path(path)
    sd = load_file(str(path / WEIGHTS if path.is_dir() else path))
    missing, unexpected = model.load_state_dict(sd, strict=False)
    bad_missing = set(missing) - _frozen_names(model)
    if bad_missing or unexpected:
        raise KeyError(f"checkpoint {path} does not match the model: missing {sorted(bad_missing)[:8]}, "
                       f"unexpected {sorted(unexpected)[:8]}")


def _legacy_state(path: Path) -> dict:
    """A fine-tuning ``trainer.pt`` of earlier runs in :func:`train_state`'s layout."""
    st = torch.load(path / LEGACY_STATE, map_location="cpu", weights_only=False)
    return {"step": st["step"], "optimizer": st["optimizer"], "scheduler": None,
            "rng": {"python": st["py_rng"], "numpy": st["np_rng"], "torch": st["torch_rng"],
                    "generators": {"sample": st["gen_rng"]}},
            "extra": {"config": st.get("config")}}


def load_train_state(path: str | os.PathLike, optimizer=None, scheduler=None,
                     generators: dict[str, torch.Generator] | None = None, restore_rng: bool = True) -> dict:
    """Restore optimiser, scheduler and RNG state of a checkpoint; returns its train state (step, extra)."""
    path = Path(path)
    if (path / STATE).is_file():
        st = torch.load(path / STATE, map_location="cpu", weights_only=False)
    elif (path / LEGACY_STATE).is_file():
        st = _legacy_state(path)
    else:
        raise FileNotFoundError(f"checkpoint {path} has no {STATE}")
    if optimizer is not None and st["optimizer"] is not None:
        optimizer.load_state_dict(st["optimizer"])
    if scheduler is not None and st["scheduler"] is not None:
        scheduler.load_state_dict(st["scheduler"])
    if restore_rng:
        set_rng_state(st["rng"], generators)
    return st


def load_checkpoint(path: str | os.PathLike, model: torch.nn.Module, optimizer=None, scheduler=None,
                    generators: dict[str, torch.Generator] | None = None, restore_rng: bool = True) -> dict:
    """Restore a checkpoint written by :func:`save_checkpoint`; returns its state dict (step, extra)."""
    load_weights(path, model)
    return load_train_state(path, optimizer, scheduler, generators, restore_rng)

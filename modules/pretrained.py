"""One model I/O idiom for every network of the project: ``model.save_pretrained(directory)`` and
``Class.from_pretrained(directory)``, one ``config.json`` + one ``model.safetensors`` per directory
(the layout of Hugging Face models and LeRobot policies).

:class:`Pretrained` is the small base the backbone (:class:`~lavaman_rl.modules.lavaman.LavaMan`), the
affordance policy's network (:class:`~lavaman_rl.modules.heads.affordance.LavaManAffordance`), the
behaviour-cloning MLP and its action codec (:mod:`~lavaman_rl.modules.heads.mlp_policy`) and the
grounding box head (:class:`~lavaman_rl.modules.heads.grounding.BoxHead`) share. A subclass says what
its config is (:meth:`Pretrained.pretrained_config`, a JSON-able dict) and how to build itself from one
(:meth:`Pretrained.from_config`); it may leave parts of its state out of ``model.safetensors``
(:meth:`Pretrained.pretrained_state`, e.g. a frozen text tower referenced by name) or store a part in a
sub-directory of its own (the affordance model's ``backbone/``). ``config.json`` names the class
(``"model_type"``), so a directory cannot be loaded as the wrong kind of model.

Both files are written atomically (``lavaman_rl.atomic``): a crash leaves the previous pair or none.
Loading errors name the file: missing, corrupt, of another model type, or weights that do not match
the config.
"""

from __future__ import annotations

import abc
import json
import os
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from lavaman_rl.atomic import atomic_write, atomic_write_text, read_json

__all__ = ["CONFIG_NAME", "WEIGHTS_NAME", "Pretrained", "read_config", "read_weights"]

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"


def read_config(directory: str | os.PathLike, model_type: str | None = None) -> dict:
    """``directory/config.json`` as a dict without its ``"model_type"`` entry; with ``model_type``, an
    error when the file names another type (a file without one is accepted: the layout before the
    entry existed)."""
    path = Path(directory) / CONFIG_NAME
    if not path.is_file():
        raise FileNotFoundError(f"no {model_type or 'model'} config at {str(path)!r} "
                                f"(expected a directory written by save_pretrained)")
    raw = read_json(path, f"{model_type or 'model'} config")
    if not isinstance(raw, dict):
        raise ValueError(f"config {str(path)!r}: expected a JSON object, got {type(raw).__name__}")
    found = raw.pop("model_type", None)
    if model_type is not None and found is not None and found != model_type:
        raise ValueError(f"{str(path)!r} holds a {found!r}, not a {model_type!r}")
    return raw


def read_weights(directory: str | os.PathLike, map_location: str | torch.device = "cpu",
                 name: str = WEIGHTS_NAME) -> dict[str, torch.Tensor]:
    """The tensors of ``directory/<name>``; errors name the file when it is missing or corrupt."""
    path = Path(directory) / name
    if not path.is_file():
        raise FileNotFoundError(f"weights {str(path)!r} do not exist")
    try:
        return load_file(str(path), device=str(map_location))
    except Exception as e:  # safetensors raises its own SafetensorError for truncated / foreign files
        raise ValueError(f"weights {str(path)!r} are corrupt: {e}") from e


class Pretrained(abc.ABC):
    """Mixin for an ``nn.Module``: ``save_pretrained`` / ``from_pretrained`` over ``config.json`` +
    ``model.safetensors``. Subclasses implement :meth:`pretrained_config` and :meth:`from_config`
    (a class lacking either cannot be instantiated)."""

    @abc.abstractmethod
    def pretrained_config(self) -> dict:
        """What :meth:`from_config` needs to rebuild this module (JSON-serialisable)."""

    @classmethod
    @abc.abstractmethod
    def from_config(cls, config: dict, directory: Path, map_location: str | torch.device = "cpu", **kwargs):
        """A freshly initialised module of ``config``; ``directory`` is where it is being loaded from
        (for parts stored in sub-directories)."""

    def pretrained_state(self) -> dict[str, torch.Tensor]:
        """The tensors written to ``model.safetensors`` (default: the whole state dict)."""
        return self.state_dict()

    def save_extra(self, directory: Path) -> None:
        """Write parts kept outside ``model.safetensors`` (default: none)."""

    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        """Write ``config.json`` and ``model.safetensors`` to ``directory`` (created), each atomically."""
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        self.save_extra(out)
        state = {k: v.detach().cpu().contiguous() for k, v in self.pretrained_state().items()}
        atomic_write(out / WEIGHTS_NAME, lambda p: save_file(state, p, metadata={"format": "pt"}))
        config = {"model_type": type(self).__name__, **self.pretrained_config()}
        atomic_write_text(out / CONFIG_NAME, json.dumps(config, indent=2))
        return out

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike, map_location: str | torch.device = "cpu", **kwargs):
        """The module :meth:`save_pretrained` wrote to ``directory``, on ``map_location``."""
        d = Path(directory)
        model = cls.from_config(read_config(d, cls.__name__), d, map_location=map_location, **kwargs)
        model.load_pretrained_state(read_weights(d, map_location), d)
        return model.to(map_location)

    def load_pretrained_state(self, state: dict[str, torch.Tensor], directory: Path) -> None:
        """Load ``model.safetensors``' tensors; an error naming ``directory`` if they do not match (the
        entries :meth:`pretrained_state` leaves out, e.g. a frozen text tower, are not expected)."""
        missing, unexpected = self.load_state_dict(state, strict=False)
        saved = set(self.pretrained_state())
        missing = [k for k in missing if k in saved]
        if missing or unexpected:
            raise ValueError(f"weights in {str(directory)!r} do not match its config: "
                             f"missing {sorted(missing)}, unexpected {sorted(unexpected)}")

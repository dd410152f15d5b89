"""Weights this project trained and ships inside the package, loadable by name and offline.

``load_lavaman("tiny-tabletop")`` reads ``modules/weights/tiny-tabletop/`` (``save_lavaman``
format). Each entry has a model card in ``docs/`` with the data, the command that produced it, the
machine, the wall time and the pretext metrics.
"""

from __future__ import annotations

from pathlib import Path

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"

# name -> model card (relative to the repository root)
SHIPPED: dict[str, str] = {
    "tiny-tabletop": "docs/model_card_tiny_tabletop.md",
    "tiny-tabletop-no-language": "docs/model_card_tiny_tabletop_no_language.md",
    "tiny-tabletop-mae": "docs/model_card_tiny_tabletop_mae.md",
}


def shipped_dir(name: str) -> Path:
    """Directory of the shipped weights ``name``; a clear error when unknown or missing."""
    if name not in SHIPPED:
        raise KeyError(f"unknown shipped model {name!r}; shipped: {sorted(SHIPPED)}")
    d = WEIGHTS_DIR / name
    if not (d / "config.json").is_file() or not (d / "model.safetensors").is_file():
        raise FileNotFoundError(f"shipped model {name!r}: {d} lacks config.json or model.safetensors "
                                "(reinstall the package, or retrain with the command in its model card)")
    return d


def is_shipped_name(x) -> bool:
    return isinstance(x, str) and x in SHIPPED


def check_backbone_source(spec, what: str = "backbone") -> None:
    """A backbone a recipe was given: the name of shipped weights or a ``save_lavaman`` directory
    (config.json + model.safetensors). Raises ``FileNotFoundError`` naming ``spec`` otherwise, so a
    recipe can check every backbone before it trains any."""
    if is_shipped_name(spec):
        shipped_dir(spec)
        return
    d = Path(str(spec))
    if not (d / "config.json").is_file() or not (d / "model.safetensors").is_file():
        raise FileNotFoundError(f"{what} {str(spec)!r}: expected the name of shipped weights {sorted(SHIPPED)} or a "
                                f"directory written by save_lavaman (config.json + model.safetensors)")

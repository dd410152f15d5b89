"""One config idiom: each trainer default lives once, in its ConfigStore dataclass; a recipe's YAML
carries only what that recipe changes, and reads the node back as the dataclass."""

import dataclasses
import re
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from lavaman_rl.train.configs import SCHEMAS

CONFIG = Path(__file__).resolve().parents[1] / "recipes" / "config"
RECIPE_CONFIGS = sorted(p.stem for p in CONFIG.glob("*.yaml"))


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _as_yaml(v):
    return list(v) if isinstance(v, tuple) else v


def schema_nodes(text: str) -> list[tuple[str, type]]:
    """``(node, dataclass)`` for every ``- <group>@<node>: base`` of a recipe config's defaults list."""
    out = []
    for entry in yaml.safe_load(text).get("defaults", []):
        if isinstance(entry, dict):
            for key, value in entry.items():
                m = re.fullmatch(r"(\w+)@(\w+)", key)
                if m and m.group(1) in SCHEMAS and value == "base":
                    out.append((m.group(2), SCHEMAS[m.group(1)]))
    return out


def repeated_defaults(text: str) -> list[str]:
    """``node.field`` of every YAML value equal to its schema's default."""
    cfg = yaml.safe_load(text)
    found = []
    for node, schema in schema_nodes(text):
        defaults = {f.name: _default(f) for f in dataclasses.fields(schema)}
        for key, value in (cfg.get(node) or {}).items():
            if key in defaults and _as_yaml(defaults[key]) == value:
                found.append(f"{node}.{key}")
    return found


def test_the_check_finds_a_repeated_default():
    text = "defaults:\n  - finetune@train: base\ntrain:\n  steps: 300\n  batch_size: 8\n  map_stride: 2\n"
    assert repeated_defaults(text) == ["train.batch_size"]  # steps and map_stride differ from the schema


@pytest.mark.parametrize("name", RECIPE_CONFIGS)
def test_recipe_yaml_lists_only_what_it_changes(name):
    assert repeated_defaults((CONFIG / f"{name}.yaml").read_text()) == []


@pytest.mark.parametrize("name", RECIPE_CONFIGS)
def test_recipe_config_composes_and_its_schema_nodes_read_back_as_dataclasses(name):
    with initialize_config_dir(config_dir=str(CONFIG), version_base=None):
        cfg = compose(config_name=name)
    for node, schema in schema_nodes((CONFIG / f"{name}.yaml").read_text()):
        obj = OmegaConf.to_object(cfg[node])
        assert isinstance(obj, schema)
        for key, value in (yaml.safe_load((CONFIG / f"{name}.yaml").read_text()).get(node) or {}).items():
            if isinstance(value, (int, float, str, bool)) and not (isinstance(value, str) and "${" in value):
                assert getattr(obj, key) == value, f"{name}: {node}.{key}"

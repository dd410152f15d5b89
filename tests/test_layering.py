"""The package's layers (docs/architecture.md), read from the source: every import, at module or
function level, goes to a lower layer or stays inside its own package; training and evaluation never
import each other; no import cycles between modules; the training code loads no simulator."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# source directories of the installed package (pyproject.toml [tool.setuptools.package-dir])
SOURCES = {"lavaman_rl": ROOT / "lavaman_rl", "lavaman_rl.modules": ROOT / "modules", "lavaman_rl.envs": ROOT / "envs"}

# lower layers first; a unit may import its own package and any unit of a lower layer
LAYERS = [
    ["keys"],
    ["atomic", "images", "instructions", "threads", "workspace"],
    ["core"],
    ["modules", "envs"],
    ["transforms"],
    ["data", "viz"],
    ["evaluate"],
    ["train"],
    ["studies", "deploy"],
]
LAYER_OF = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def _modules() -> dict[str, Path]:
    """Dotted module name → file, for every source file of the package."""
    out = {}
    for prefix, root in SOURCES.items():
        for path in root.rglob("*.py"):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            name = ".".join([prefix, *parts])
            out[name] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[tuple[str, int, bool]]:
    """``(imported module, line, at module level)`` for every import of the package in ``path``."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    found = []

    def visit(node, top: bool):
        for child in ast.iter_child_nodes(node):
            inner = top and not isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, top) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")
                    base = base[: len(base) - (child.level - 1)]
                    mod = ".".join(base + ([child.module] if child.module else []))
                else:
                    mod = child.module or ""
                found.append((mod, child.lineno, top))
                for a in child.names:  # ``from pkg import submodule``
                    if f"{mod}.{a.name}" in MODULES:
                        found.append((f"{mod}.{a.name}", child.lineno, top))
            visit(child, inner)

    visit(ast.parse(path.read_text()), True)
    # ``from lavaman_rl import keys`` counts as an import of ``lavaman_rl.keys`` (added above)
    return [(m, ln, top) for m, ln, top in found if m.startswith("lavaman_rl.")]


def unit_of(module: str) -> str:
    """The layer unit of a dotted module: ``lavaman_rl.train.pretrain`` → ``train``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "lavaman_rl"


def violations() -> list[str]:
    bad = []
    for name, path in MODULES.items():
        if name == "lavaman_rl":  # the empty root package
            continue
        src = unit_of(name)
        if src not in LAYER_OF:
            bad.append(f"{name}: unit {src!r} is in no layer of LAYERS")
            continue
        for mod, line, _ in _imports(name, path):
            dst = unit_of(mod)
            if dst == src:
                continue
            if dst not in LAYER_OF:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod} (unit {dst!r} is in no layer)")
            elif LAYER_OF[dst] >= LAYER_OF[src]:
                bad.append(f"{path.relative_to(ROOT)}:{line} imports {mod}: {src} (layer {LAYER_OF[src]}) may not "
                           f"import {dst} (layer {LAYER_OF[dst]})")
    return bad


def test_every_import_goes_down_the_layers():
    assert violations() == []


def test_the_checker_sees_function_level_and_relative_imports(tmp_path, monkeypatch):
    """A function-level ``evaluate → train`` import (evaluate is the lower layer) and a relative one are both caught."""
    pkg = tmp_path / "lavaman_rl"
    (pkg / "train").mkdir(parents=True)
    (pkg / "evaluate").mkdir()
    for p in (pkg / "__init__.py", pkg / "train" / "__init__.py", pkg / "evaluate" / "__init__.py",
              pkg / "train" / "steps.py"):
        p.write_text("")
    (pkg / "evaluate" / "loop.py").write_text("def f():\n    from lavaman_rl.train import steps\n")
    (pkg / "evaluate" / "rel.py").write_text("from ..train.steps import x\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    monkeypatch.setattr(sys.modules[__name__], "SOURCES", {"lavaman_rl": pkg})
    monkeypatch.setattr(sys.modules[__name__], "MODULES", _modules())
    bad = violations()
    assert any("lavaman_rl/evaluate/loop.py:2 imports lavaman_rl.train" in b for b in bad), bad
    assert any("lavaman_rl/evaluate/rel.py:1 imports lavaman_rl.train.steps" in b for b in bad), bad
    assert not any("train/steps.py" in b for b in bad), bad


def _cycles() -> list[list[str]]:
    """Strongly connected components (size > 1) of the module-level import graph between modules."""
    graph = {n: sorted({m for m, _, top in _imports(n, p) if top and m in MODULES and m != n})
             for n, p in MODULES.items()}
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for v in graph:
        if v not in index:
            strong(v)
    return out


def test_no_import_cycles():
    assert _cycles() == []


@pytest.mark.parametrize("module", ["lavaman_rl.train.affordance", "lavaman_rl.train.pretrain",
                                    "lavaman_rl.modules.heads.affordance_policy", "lavaman_rl.evaluate.pretext_metrics"])
def test_training_and_policy_code_load_no_simulator(module):
    """Neither the project's envs (PyBullet tabletop, OOPP object library, ManiSkill) nor their engines.
    (``import torchrl`` itself imports mujoco when it is installed, for TorchRL's own mujoco envs.)"""
    code = (f"import sys, {module}; bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('pybullet', 'mani_skill', 'sapien', 'trimesh') or m.startswith('lavaman_rl.envs')); "
            "print(bad); sys.exit(1 if bad else 0)")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, f"importing {module} loads {run.stdout.strip()} {run.stderr[-2000:]}"

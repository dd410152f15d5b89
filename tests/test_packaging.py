"""The package layout: card top level on disk, namespaced imports, a wheel with the same names (the
layers are tests/test_layering.py's)."""
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]


def test_namespaced_imports_map_to_card_folders():
    import lavaman_rl.envs
    import lavaman_rl.modules

    assert Path(lavaman_rl.modules.__file__).parent == ROOT / "modules"
    assert Path(lavaman_rl.envs.__file__).parent == ROOT / "envs"


def test_wheel_ships_the_same_names(tmp_path):
    # build from a copy so setuptools' build/ folder never lands in the checkout
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".venv", ".git", "build", "runs", "outputs", "*.egg-info", "__pycache__", ".gl"))
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path), str(src)]
    subprocess.run(cmd, check=True, capture_output=True)
    (wheel,) = tmp_path.glob("lavaman_rl-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for pkg in ("lavaman_rl/__init__.py", "lavaman_rl/keys.py", "lavaman_rl/modules/__init__.py", "lavaman_rl/envs/__init__.py"):
        assert pkg in names, f"{pkg} missing from the wheel"
    # every python file on disk under the installed packages reaches the wheel
    for folder, prefix in (("modules", "lavaman_rl/modules"), ("envs", "lavaman_rl/envs"), ("lavaman_rl", "lavaman_rl")):
        for f in (ROOT / folder).rglob("*.py"):
            rel = f.relative_to(ROOT / folder).as_posix()
            assert f"{prefix}/{rel}" in names, f"{folder}/{rel} is not packaged (add its folder to pyproject packages)"

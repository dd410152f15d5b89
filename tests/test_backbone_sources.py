"""Every recipe that takes backbones accepts shipped names and checks every backbone before training any."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from lavaman_rl.modules.zoo import check_backbone_source, shipped_dir

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_names_and_save_lavaman_directories_are_backbones(tmp_path):
    check_backbone_source("tiny-tabletop")
    d = tmp_path / "mine"
    shutil.copytree(shipped_dir("tiny-tabletop"), d)
    check_backbone_source(str(d))
    (d / "model.safetensors").unlink()
    with pytest.raises(FileNotFoundError, match=r"backbones.mine '.*mine': expected the name of shipped weights"):
        check_backbone_source(str(d), "backbones.mine")
    with pytest.raises(FileNotFoundError, match="tiny-tabletop"):  # the message lists what is shipped
        check_backbone_source("tiny-tabletp")


@pytest.mark.parametrize("recipe,args,name", [
    ("grounding_ocid.py", ["+backbones.shipped=tiny-tabletop", "+backbones.bad=/no/such/dir"], "backbones.bad"),
    ("lift_study.py", ["+backbones.bad=/no/such/dir"], "backbones.bad"),
    ("reproduce.py", ["+backbones.bad=/no/such/dir"], "backbones.bad"),
    ("bc_franka_kitchen.py", ["backbone_ckpt=/no/such/dir"], "backbone_ckpt"),
    ("bc_maniskill.py", ["backbone_ckpt=/no/such/dir"], "backbone_ckpt"),
])
def test_a_bad_backbone_fails_before_anything_is_trained(tmp_path, recipe, args, name):
    out = tmp_path / "out"
    where = [f"work={out}", f"records={out}/records"] if recipe in ("lift_study.py", "reproduce.py") else [f"out={out}"]
    res = subprocess.run([sys.executable, str(ROOT / "recipes" / recipe), *args, *where], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0
    assert f"{name} '/no/such/dir': expected the name of shipped weights" in res.stderr
    assert not (out / "data").exists() and not (out / "demos").exists()  # nothing generated, nothing trained

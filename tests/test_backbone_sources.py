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


@pytest.mark.parametrize("recipe,args", [
    ("grounding_ocid.py", ["+backbones.shipped=tiny-tabletop", "+backbones.bad=/no/such/dir"]),
    ("lift_study.py", ["+backbones.bad=/no/such/dir"]),
    ("reproduce.py", ["+backbones.bad=/no/such/dir"]),
])
def test_a_bad_backbone_fails_before_anything_is_trained(tmp_path, recipe, args):
    out = tmp_path / "out"
    cmd = [sys.executable, str(ROOT / "recipes" / recipe), *args, f"out={out}", f"work={out}", f"records={out}/records"]
    cmd = [a for a in cmd if recipe == "grounding_ocid.py" or not a.startswith("out=")]
    if recipe == "grounding_ocid.py":
        cmd = [a for a in cmd if not a.startswith(("work=", "records="))]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert res.returncode != 0
    assert "backbones.bad '/no/such/dir': expected the name of shipped weights" in res.stderr
    assert not (out / "data").exists() and not (out / "demos").exists()  # nothing generated, nothing trained

"""Bad input names itself: corrupt or missing model files, corrupt pair / episode metadata,
unreadable grounding images, and non-finite kitchen actions."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lavaman_rl.data.demos import DemoStore
from lavaman_rl.data.grounding import OCIDRefDataset, write_ocidref
from lavaman_rl.data.pairs import PairDataset, PairWriter
from lavaman_rl.modules import load_lavaman, make_lavaman, save_lavaman


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    d = tmp_path_factory.mktemp("model")
    save_lavaman(make_lavaman("tiny", "minilm", (64, 32)), d)
    return d


def _copy(src, dst):
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def test_load_lavaman_bad_files(saved, tmp_path):
    assert load_lavaman(saved).config.image_size == (64, 32)
    bad = _copy(saved, tmp_path / "corrupt_config")
    (bad / "config.json").write_text("{not json")
    with pytest.raises(ValueError, match="corrupt_config/config.json.*corrupt"):
        load_lavaman(bad)
    extra = _copy(saved, tmp_path / "unknown_field")
    cfg = json.loads((extra / "config.json").read_text())
    cfg["fancy_layers"] = 3
    (extra / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="unknown fields \\['fancy_layers'\\]"):
        load_lavaman(extra)
    nowt = _copy(saved, tmp_path / "no_weights")
    (nowt / "model.safetensors").unlink()
    with pytest.raises(FileNotFoundError, match="no_weights/model.safetensors"):
        load_lavaman(nowt)
    trunc = _copy(saved, tmp_path / "truncated")
    (trunc / "model.safetensors").write_bytes((saved / "model.safetensors").read_bytes()[:100])
    with pytest.raises(ValueError, match="truncated/model.safetensors.*corrupt"):
        load_lavaman(trunc)


def test_pair_and_demo_metadata_corrupt(tmp_path):
    img = np.zeros((3, 16, 8), np.uint8)
    with PairWriter(tmp_path / "pairs") as w:
        w.add(img, img, "move it", source="synthetic")
    shard = next((tmp_path / "pairs" / "shards").iterdir())
    (shard / "pairs.json").write_text("[1, 2")
    with pytest.raises(ValueError, match=f"{shard.name}/pairs.json.*corrupt"):
        PairDataset(tmp_path / "pairs")
    store = DemoStore(tmp_path / "demos")
    store.append(TensorDict({"x": torch.zeros(2, 1)}, batch_size=[2]), {"seed": 0})
    meta = next((tmp_path / "demos").rglob("meta.json"))
    meta.write_text("")
    with pytest.raises(ValueError, match="meta.json.*corrupt"):
        store.metas()


def test_ocidref_skips_unreadable_images(tmp_path):
    img = np.full((24, 32, 3), 200, np.uint8)
    ex = [{"scene_path": f"s/{i}.png", "sentence": "the box", "bbox": [2, 2, 10, 10], "take_id": 1} for i in range(3)]
    write_ocidref(tmp_path, "val", ex, {f"s/{i}.png": img for i in range(3)})
    broken = next(tmp_path.rglob("1.png"))
    broken.write_bytes(b"\x89PNG not really")
    with pytest.raises(ValueError, match="1.png is unreadable"):
        OCIDRefDataset(tmp_path, "val")
    ds = OCIDRefDataset(tmp_path, "val", on_error="skip")
    assert len(ds) == 2 and ds.skipped == {"ValueError": 1}


def test_kitchen_rejects_non_finite_and_integer_actions():
    pytest.importorskip("gymnasium_robotics")
    from lavaman_rl import keys
    from lavaman_rl.envs.kitchen import KitchenEnv

    env = KitchenEnv("slide_door", image_size=32, render_size=48, horizon=3)
    td = env.reset()
    for bad, err, match in ((torch.full((9,), float("nan")), ValueError, "finite"),
                            (torch.tensor([0.0] * 8 + [float("inf")]), ValueError, "finite"),
                            (torch.zeros(9, dtype=torch.int64), TypeError, "float")):
        with pytest.raises(err, match=match):
            env._step(td.clone().set(keys.ACTION, bad))
    env.close()

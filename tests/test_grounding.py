"""Referring-expression grounding: OCID-Ref layout reader/writer, box maths, head, simulated scenes,
and a short training run."""

import json

import numpy as np
import pytest
import torch

from lavaman_rl import keys
from lavaman_rl.data.grounding import OCIDRefDataset, clutter_of, collate, write_ocidref
from lavaman_rl.evaluate.grounding import accuracy_by_clutter, evaluate_grounding, grounding_table
from lavaman_rl.modules import make_lavaman
from lavaman_rl.modules.heads.grounding import BoxHead, TokenBoxHead, box_iou, giou_loss, load_box_head
from lavaman_rl.train.grounding import GroundingConfig, train_grounding

COLOURS = {"red": (220, 30, 30), "green": (30, 200, 40), "blue": (30, 40, 220)}


def _squares_dataset(root, split, n_images, seed):
    """Images with three coloured squares; one expression per square ("the red square")."""
    rng = np.random.default_rng(seed)
    examples, images = [], {}
    for i in range(n_images):
        img = np.full((48, 64, 3), 200, np.uint8)
        rel = f"scenes/{split}/{i:04d}.png"
        cells = rng.permutation(6)[:3]
        for (name, rgb), cell in zip(COLOURS.items(), cells):
            x, y = 4 + (cell % 3) * 20, 4 + (cell // 3) * 22
            img[y:y + 16, x:x + 16] = rgb
            examples.append({"scene_path": rel, "sentence": f"the {name} square", "bbox": [x, y, x + 16, y + 16],
                             "take_id": int(rng.integers(0, 21))})
        images[rel] = img
    write_ocidref(root, split, examples, images)


def test_clutter_levels_follow_ocid_take_ids():
    assert [clutter_of(t) for t in (0, 9, 10, 16, 17, 20)] == [0, 0, 1, 1, 2, 2]
    with pytest.raises(ValueError, match="take_id"):
        clutter_of(21)


def test_layout_round_trip(tmp_path):
    _squares_dataset(tmp_path, "val", 2, seed=0)
    raw = json.loads((tmp_path / "OCID-Ref/val_expressions.json").read_text())
    assert isinstance(raw["0"]["bbox"], str)  # OCID-Ref stores boxes as JSON strings
    ds = OCIDRefDataset(tmp_path, "val", image_size=(48, 64))
    assert len(ds) == 6
    s = ds[0]
    assert s[keys.OBS_IMAGE].dtype == torch.uint8 and s[keys.OBS_IMAGE].shape == (3, 48, 64)
    x1, y1, x2, y2 = (s[keys.GROUNDING_BOX] * torch.tensor([64, 48, 64, 48])).round().int().tolist()
    patch = s[keys.OBS_IMAGE][:, y1:y2, x1:x2].float().mean((1, 2))
    assert torch.allclose(patch, torch.tensor(COLOURS["red"], dtype=torch.float), atol=2)
    batch = collate([ds[i] for i in range(4)])
    assert batch[keys.OBS_IMAGE].shape == (4, 3, 48, 64) and batch[keys.INSTRUCTION][1] == "the green square"


def test_bad_examples_raise_or_are_counted(tmp_path):
    img = np.zeros((48, 64, 3), np.uint8)
    good = {"scene_path": "a.png", "sentence": "the cup", "bbox": [1, 1, 10, 10], "take_id": 3}
    bad = [{**good, "scene_path": "missing.png"}, {**good, "sentence": "  "}, {**good, "bbox": [10, 1, 5, 9]}]
    write_ocidref(tmp_path, "val", [good, *bad], {"a.png": img})
    with pytest.raises(FileNotFoundError, match="example 1: image .*missing.png"):
        OCIDRefDataset(tmp_path, "val")
    ds = OCIDRefDataset(tmp_path, "val", on_error="skip")
    assert len(ds) == 1 and ds.skipped == {"FileNotFoundError": 1, "ValueError": 2}
    with pytest.raises(FileNotFoundError, match="test_expressions.json"):
        OCIDRefDataset(tmp_path, "test")


def test_box_iou_and_giou():
    a = torch.tensor([[0.0, 0.0, 0.5, 0.5]])
    assert box_iou(a, a).item() == pytest.approx(1.0)
    assert box_iou(a, torch.tensor([[0.25, 0.0, 0.75, 0.5]])).item() == pytest.approx(1 / 3)
    assert giou_loss(a, a).item() == pytest.approx(0.0, abs=1e-6)
    far = torch.tensor([[0.6, 0.6, 1.0, 1.0]])
    assert giou_loss(a, far).item() > 1.0  # disjoint boxes: GIoU < 0
    acc = accuracy_by_clutter(torch.cat([a, a]), torch.cat([a, far]), torch.tensor([0, 2]))
    assert acc["Minimum"]["acc"] == 1.0 and acc["Maximum"]["acc"] == 0.0 and acc["Total"]["acc"] == 0.5
    assert "| m | 1.00 | nan | 0.00 | 0.50 |" in grounding_table({"m": acc})


def test_box_head_outputs_valid_boxes_and_ignores_padding():
    head = BoxHead(32, hidden=16, heads=4)
    fused, text = torch.randn(3, 12, 32), torch.randn(3, 5, 32)
    mask = torch.tensor([[1, 1, 1, 0, 0], [1, 1, 1, 1, 1], [1, 0, 0, 0, 0]], dtype=torch.bool)
    box = head(fused, text, mask)
    assert box.shape == (3, 4) and (box[:, 2:] >= box[:, :2]).all() and box.min() >= 0 and box.max() <= 1
    text2 = text.clone()
    text2[~mask] = 100.0  # padding rows must not matter
    assert torch.allclose(head(fused, text2, mask), box)


def test_token_head_boxes_its_best_token_and_ignores_padding():
    head = TokenBoxHead(32, grid=(3, 4), hidden=16).eval()
    fused, text = torch.randn(2, 12, 32), torch.randn(2, 5, 32)
    mask = torch.tensor([[1, 1, 0, 0, 0], [1, 1, 1, 1, 1]], dtype=torch.bool)
    box, logits, token_boxes = head(fused, text, mask)
    best = logits.argmax(1)
    assert torch.equal(box, token_boxes[torch.arange(2), best])
    centre = (token_boxes[..., :2] + token_boxes[..., 2:]) / 2  # within one cell of the token's own cell centre
    assert ((centre - head.centres).abs() <= head.cell + 1e-6).all()
    text2 = text.clone()
    text2[~mask] = 100.0
    assert torch.allclose(head(fused, text2, mask)[0], box)
    with_cls = torch.cat([torch.randn(2, 1, 32), fused], 1)  # a leading cls token is dropped
    assert torch.equal(head(with_cls, text, mask)[0], box)
    with pytest.raises(ValueError, match="3x4 patch grid"):
        head(torch.randn(2, 10, 32), text, mask)
    # the target token is the cell holding the box centre (row-major)
    assert head.target_token(torch.tensor([[0.0, 0.0, 0.2, 0.2], [0.5, 0.4, 1.0, 0.5]])).tolist() == [0, 7]


def test_simulated_scene_boxes_and_unique_expressions():
    from lavaman_rl.envs.oopp import default_library
    from lavaman_rl.envs.oopp import language
    from lavaman_rl.envs.oopp.grounding import IMAGE_WH, render_scene, scene_expressions

    scene = render_scene(default_library(), seed=3, clutter="free")
    assert scene.image.shape == (IMAGE_WH[1], IMAGE_WH[0], 3) and 0 <= scene.take_id <= 9
    assert len(scene.objects) >= 2
    for o in scene.objects:
        x1, y1, x2, y2 = o.box
        assert 0 <= x1 < x2 <= IMAGE_WH[0] and 0 <= y1 < y2 <= IMAGE_WH[1]
    for phrase, target in scene_expressions(scene, np.random.default_rng(0)):
        others = [o for o in scene.objects if o is not target]
        core = phrase[len("the "):]
        named = [f for f in language.referring_forms(target.inst) if core.startswith(f)]
        assert named, phrase
        assert not any(set(named) & set(language.referring_forms(o.inst)) for o in others), phrase


@pytest.mark.parametrize("fusion_block,head", [("cross", "pool"), ("biattn", "pool"), ("cross", "token")])
def test_short_training_learns_to_ground(tmp_path, fusion_block, head):  # biattn: text kept at its own width (ref, b16)
    torch.manual_seed(0)
    _squares_dataset(tmp_path, "train", 40, seed=1)
    _squares_dataset(tmp_path, "val", 8, seed=2)
    model = make_lavaman("tiny", image_size=(48, 64), patch_size=8, fusion_block=fusion_block)
    train = OCIDRefDataset(tmp_path, "train", image_size=(48, 64))
    val = OCIDRefDataset(tmp_path, "val", image_size=(48, 64))
    cfg = GroundingConfig(steps=250, batch_size=32, lr=2e-3, log_every=10, head=head)
    backbone, head = train_grounding(model, train, cfg, tmp_path / "run")
    rows = [json.loads(x) for x in (tmp_path / "run/metrics.jsonl").read_text().splitlines()]
    assert rows[-1]["loss"] < 0.6 * rows[0]["loss"]
    acc, pred = evaluate_grounding(backbone, head, val)
    assert pred.shape == (len(val), 4)
    # three candidate squares per image: well above what picking a square at random gives
    assert acc["Total"]["acc"] > 0.5, acc
    reloaded, again = evaluate_grounding(backbone, load_box_head(tmp_path / "run"), val)  # the saved head
    assert torch.equal(again, pred) and reloaded == acc

"""The affordance head's ``map_stride``: maps at 1/s resolution, cell labels, cell → pixel actions."""

import math

import pytest
import torch
from scenes import blocks
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.modules.heads.affordance import AffordanceHead, AffordanceHeadConfig, load_affordance, save_affordance
from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy
from lavaman_rl.train.affordance import FinetuneConfig, affordance_loss, build_model

torch.set_num_threads(2)
H, W = 128, 96  # a small map keeps the tests cheap


def _batch(b: int, seed: int = 0, rot: int = 5) -> TensorDict:
    img, hgt, pick, place = blocks(b, H, W, seed)
    return TensorDict({
        keys.DECODED: torch.zeros(b, (H // 32) * (W // 32), 16),  # an uninformative backbone
        keys.OBS_IMAGE: img, keys.OBS_HEIGHT: hgt, keys.AFFORD_PICK_PIX: pick,
        keys.LABEL_PICK: pick, keys.LABEL_PLACE: place, keys.LABEL_ROT: torch.full((b,), rot, dtype=torch.long),
    }, [b])


def _head(stride: int) -> AffordanceHead:
    torch.manual_seed(0)
    return AffordanceHead(AffordanceHeadConfig(16, cell_size=32, image_size=(H, W), channels=(16, 16, 8, 8),
                                               map_stride=stride))


@pytest.mark.parametrize("stride", [2, 4])
def test_strided_loss_is_the_full_resolution_loss_of_the_repeated_map(stride):
    """The strided loss equals the cross-entropy of the full-resolution map that repeats each cell over its
    stride × stride pixels, less log(stride²): the label of a pixel is the cell that holds it."""
    head = _head(stride)
    with torch.no_grad():
        td = head(_batch(6, seed=1))
    pick, place = td[keys.AFFORD_PICK], td[keys.AFFORD_PLACE]
    assert pick.shape == (6, H // stride, W // stride) and place.shape == (6, 36, H // stride, W // stride)
    l_pick, l_place = affordance_loss(td)
    full = td.clone()
    full[keys.AFFORD_PICK] = pick.repeat_interleave(stride, -2).repeat_interleave(stride, -1)
    full[keys.AFFORD_PLACE] = place.repeat_interleave(stride, -2).repeat_interleave(stride, -1)
    f_pick, f_place = affordance_loss(full)
    offset = math.log(stride * stride)
    assert float(f_pick - l_pick) == pytest.approx(offset, abs=1e-4)
    assert float(f_place - l_place) == pytest.approx(offset, abs=1e-4)


def test_half_resolution_head_learns_pick_and_place_to_the_cell():
    head = _head(2)
    td = _batch(4)
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)
    losses = []
    for _ in range(40):
        out = head(td.clone())
        l_pick, l_place = affordance_loss(out)
        opt.zero_grad()
        (l_pick + l_place).backward()
        opt.step()
        losses.append(float((l_pick + l_place).detach()))
    uniform = math.log((H // 2) * (W // 2)) + math.log(36 * (H // 2) * (W // 2))
    assert losses[0] == pytest.approx(uniform, rel=0.1)
    assert losses[-1] < 0.25 * losses[0]
    with torch.no_grad():
        out = head(td.clone().exclude(keys.AFFORD_PICK_PIX))
    # the pick the head chose (map cell → the cell's centre pixel) is at the red block
    assert ((out[keys.AFFORD_PICK_PIX] - td[keys.LABEL_PICK]).abs().amax(-1) <= 2).all()
    k_rc = AffordanceHead.argmax_place(out[keys.AFFORD_PLACE])
    assert (k_rc[:, 0] == 5).all()
    assert ((head.cells_to_pixels(k_rc[:, 1:]) - td[keys.LABEL_PLACE]).abs().amax(-1) <= 2).all()


def test_policy_acts_at_the_centre_of_the_chosen_cell(tmp_path):
    """The policy turns the argmax cell of a stride-2 head into the pixel at the cell's centre, and the
    stride survives a checkpoint round trip."""
    from lavaman_rl.envs.tabletop.camera import HEIGHT_PX, WIDTH_PX

    torch.manual_seed(0)
    model = build_model(None, "tiny", image_size=(160, 80), model_overrides={"goal_residual": True},
                        channels=(16, 16, 8, 8), map_stride=2)
    head = model.head
    assert head.cfg.map_size == (HEIGHT_PX // 2, WIDTH_PX // 2)
    cell = (37, 21)
    with torch.no_grad():  # a pick map that peaks at one cell: the output conv's bias alone cannot, so mark it
        head.pick_out.weight.zero_()
        head.pick_out.bias.zero_()
    orig = head.pick_logits

    def peaked(grid, skip):
        out = orig(grid, skip).clone()
        out[:, cell[0], cell[1]] = 100.0
        return out

    head.pick_logits = peaked
    obs = TensorDict({keys.OBS_IMAGE: torch.randint(0, 256, (3, HEIGHT_PX, WIDTH_PX), dtype=torch.uint8),
                      keys.OBS_HEIGHT: torch.zeros(1, HEIGHT_PX, WIDTH_PX),
                      keys.INSTRUCTION: "put the red block in a green bowl"}, [])
    out = AffordancePolicy(model)(obs)
    assert out[keys.AFFORD_PICK_PIX].tolist() == [2 * cell[0] + 1, 2 * cell[1] + 1]
    place_pix = out[keys.AFFORD_PLACE_PIX]
    place_cell = AffordanceHead.argmax_place(out[keys.AFFORD_PLACE][None])[0, 1:]
    assert torch.equal(place_pix, place_cell * 2 + 1)
    del head.pick_logits
    save_affordance(model, tmp_path / "ckpt")
    assert load_affordance(tmp_path / "ckpt").head.cfg.map_stride == 2


def test_stride_settings_are_checked(tmp_path):
    with pytest.raises(ValueError, match="map_stride 3"):
        AffordanceHeadConfig(16, cell_size=32, image_size=(H, W), map_stride=3)  # 96 % 3 == 0 but 32 % 3 != 0
    with pytest.raises(ValueError, match="only the expanded place head"):
        AffordanceHeadConfig(16, cell_size=32, image_size=(H, W), place_head="transport", map_stride=2)
    with pytest.raises(ValueError, match="map_stride"):
        FinetuneConfig(map_stride=0)
    old = AffordanceHeadConfig(16, cell_size=32).to_dict()
    del old["map_stride"]  # a checkpoint written before the option reads as full resolution
    assert AffordanceHeadConfig.from_dict(old).map_stride == 1
    # a model built at one stride cannot be trained under a config naming another
    from lavaman_rl.train.affordance import finetune

    model = build_model(None, "tiny", image_size=(160, 80), channels=(16, 16, 8, 8), map_stride=1)
    with pytest.raises(ValueError, match="map_stride=2"):
        finetune(model, _OneStep(), FinetuneConfig(map_stride=2, steps=1), tmp_path / "run")


class _OneStep:
    def __len__(self):
        return 1

"""CLIPort's transport as a place head: crops, rotation, correlation, learning, checkpoints, config."""

import math

import pytest
import torch
from scenes import blocks
import torch.nn.functional as F
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.modules.heads.affordance import (
    AffordanceHead,
    AffordanceHeadConfig,
    load_affordance,
    make_affordance_model,
    save_affordance,
)
from lavaman_rl.modules.heads.transport import correlate, rotated_crops
from lavaman_rl.train.affordance import FinetuneConfig, affordance_loss

torch.set_num_threads(1)
H, W = 320, 160


def _l_shape(h: int, w: int, centre: tuple[int, int], theta: float, bar: bool = False) -> torch.Tensor:
    """``[h, w]`` map with an L of 26 unit pixels (arms along +x and +y, x = column, y = row), or a straight
    bar of 26 pixels, around ``centre`` (row, col), turned by ``theta`` in the x→y direction, blurred."""
    pts = [(d, 0) for d in range(-6, 13)] + [(0, d) for d in range(1, 8)]  # (dx, dy); long arm +x, short +y
    if bar:
        pts = [(d, 0) for d in range(-12, 14)]
    m = torch.zeros(1, 1, h, w)
    for dx, dy in pts:
        x = dx * math.cos(theta) - dy * math.sin(theta)
        y = dx * math.sin(theta) + dy * math.cos(theta)
        m[0, 0, round(centre[0] + y), round(centre[1] + x)] = 1.0
    return F.avg_pool2d(m, 3, stride=1, padding=1)[0, 0]


def test_correlate_equals_a_direct_cross_correlation():
    g = torch.Generator().manual_seed(0)
    key = torch.randn(2, 3, 20, 12, generator=g)
    kernels = torch.randn(2, 5, 3, 6, 6, generator=g)
    # kernel centre (3, 3) on the output pixel: pad 3 before and 2 after
    ref = torch.stack([F.conv2d(F.pad(key[i : i + 1], (3, 2, 3, 2)), kernels[i])[0] for i in range(2)])
    assert torch.allclose(correlate(key, kernels), ref, atol=1e-4)


def test_rotated_crop_zero_is_the_patch_and_rotation_follows_the_yaw_direction():
    g = torch.Generator().manual_seed(1)
    x = torch.randn(1, 2, 40, 30, generator=g)
    crops = rotated_crops(x, torch.tensor([[20, 12]]), 8, 4)
    assert torch.equal(crops[0, 0], x[0, :, 16:24, 8:16])
    # a dot 3 px along +x (column) from the pick appears 3 px along +y (row) after a quarter turn
    dot = torch.zeros(1, 1, 40, 30)
    dot[0, 0, 20, 15] = 1.0
    c = rotated_crops(dot, torch.tensor([[20, 12]]), 8, 4)[0, :, 0]
    peak = [divmod(int(c[k].argmax()), 8) for k in range(4)]
    assert peak == [(4, 7), (7, 4), (4, 1), (1, 4)]  # (row, col) in the crop, centre (4, 4)
    # zeros outside the image, like CLIPort's padded input
    edge = rotated_crops(torch.ones(1, 1, 40, 30), torch.tensor([[0, 0]]), 8, 1)[0, 0, 0]
    assert edge[:4].abs().max() < 1e-5 and edge[:, :4].abs().max() < 1e-5 and edge[4:, 4:].min() > 1 - 1e-5


@pytest.mark.parametrize("k_true", [5, 27])
def test_transport_finds_the_place_and_the_rotation_on_a_constructed_map(k_true):
    pick, place = (80, 50), (230, 100)
    theta = k_true * 2 * math.pi / 36
    scene = _l_shape(H, W, pick, 0.0)[None, None]  # the object, at the pick
    key = _l_shape(H, W, place, theta)[None, None]  # where it fits, turned by theta
    key = key + _l_shape(H, W, (150, 40), theta, bar=True)[None, None]  # a distractor: a bar of the same mass
    kernels = rotated_crops(scene, torch.tensor([pick]), 64, 36)
    out = correlate(key, kernels)[0]  # [36, H, W]
    k, r, c = AffordanceHead.argmax_place(out[None])[0].tolist()
    assert k == k_true
    assert abs(r - place[0]) <= 1 and abs(c - place[1]) <= 1
    # the opposite turn (the mirrored convention) scores lower at the place
    assert out[k_true, place[0], place[1]] > out[(36 - k_true) % 36, place[0], place[1]] + 1.0


def _blocks(b: int, seed: int = 0, h: int = H, w: int = W):
    return blocks(b, h, w, seed)


def test_transport_head_learns_a_fixed_place_problem():
    torch.manual_seed(0)
    h, w = 128, 96  # a small map keeps the test cheap
    head = AffordanceHead(AffordanceHeadConfig(16, cell_size=32, image_size=(h, w), channels=(16, 16, 8, 8),
                                               place_head="transport"))
    b = 4
    img, hgt, pick, place = _blocks(b, h=h, w=w)
    td = TensorDict({
        keys.DECODED: torch.zeros(b, (h // 32) * (w // 32), 16),  # an uninformative backbone
        keys.OBS_IMAGE: img, keys.OBS_HEIGHT: hgt, keys.AFFORD_PICK_PIX: pick,
        keys.LABEL_PICK: pick, keys.LABEL_PLACE: place, keys.LABEL_ROT: torch.zeros(b, dtype=torch.long),
    }, [b])
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        out = head(td.clone())
        _, l_place = affordance_loss(out)
        opt.zero_grad()
        l_place.backward()
        opt.step()
        losses.append(float(l_place.detach()))
    assert losses[0] > 8  # log(36·h·w) = 13.0 for a uniform map
    assert losses[-1] < 0.15 * losses[0]
    with torch.no_grad():
        k_rc = AffordanceHead.argmax_place(head(td.clone())[keys.AFFORD_PLACE])
    assert ((k_rc[:, 1:] - place).abs().amax(-1) <= 2).all()  # every argmax at the green square's centre


def test_transport_checkpoint_round_trip_gives_identical_place_maps(tmp_path):
    from lavaman_rl.modules import make_lavaman

    torch.manual_seed(0)
    model = make_affordance_model(make_lavaman("tiny", image_size=(160, 80), goal_residual=True), place_head="transport",
                                  channels=(16, 16, 8, 8))
    for p in model.head.parameters():  # move away from the zero-initialised pick bias
        p.data.add_(0.01 * torch.randn_like(p))
    img, hgt, pick, _ = _blocks(2, seed=3)
    td = TensorDict({keys.OBS_IMAGE: img, keys.OBS_HEIGHT: hgt, keys.INSTRUCTION: ["put the red block in a green bowl"] * 2}, [2])
    model.eval()
    with torch.no_grad():
        a = model(td.clone())
    save_affordance(model, tmp_path / "ckpt")
    loaded = load_affordance(tmp_path / "ckpt").eval()
    assert loaded.head.cfg.to_dict() == model.head.cfg.to_dict() and loaded.head.cfg.place_head == "transport"
    with torch.no_grad():
        b = loaded(td.clone())
    assert torch.equal(a[keys.AFFORD_PLACE], b[keys.AFFORD_PLACE]) and torch.equal(a[keys.AFFORD_PICK], b[keys.AFFORD_PICK])
    assert a[keys.AFFORD_PLACE].shape == (2, 36, H, W)


def test_bad_place_head_values_give_clear_errors(tmp_path):
    with pytest.raises(ValueError, match=r"place_head: expected one of \('expanded', 'transport'\), got 'transporter'"):
        FinetuneConfig(place_head="transporter")
    with pytest.raises(ValueError, match="place_head"):
        AffordanceHeadConfig(16, cell_size=32, place_head="cliport")
    with pytest.raises(ValueError, match="transport_stride"):
        AffordanceHeadConfig(16, cell_size=32, place_head="transport", transport_stride=3)
    # a model built with one head cannot be trained under a config naming the other
    from lavaman_rl.train.affordance import finetune

    head = AffordanceHead(AffordanceHeadConfig(16, cell_size=32))

    class _Model(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.head = head

    with pytest.raises(ValueError, match="place_head='transport' but the model's head is 'expanded'"):
        finetune(_Model(), [0], FinetuneConfig(place_head="transport"), tmp_path, progress=False)


def test_transport_rotation_matches_the_demonstrated_turns_in_the_simulator(tmp_path):
    """Packing boxes: the height crop around the pick, turned by the demonstrated rotation bin, matches
    the next observation's crop around the place better than the opposite turn, on most turned steps."""
    from lavaman_rl.data.collect import collect_oracle_demos
    from lavaman_rl.modules.heads.affordance_policy import pose_labels

    store = collect_oracle_demos("packing-boxes-pairs", "train", 1, tmp_path / "demos", progress=False)
    td, _ = store[0]
    pick_pix, place_pix, rot = pose_labels(td.get(keys.ACTION_PICK).float(), td.get(keys.ACTION_PLACE).float())
    now = td.get(keys.OBS_HEIGHT).float()
    nxt = now[1:]  # the observation after step t is the next step's (the stored rollout keeps no next height)
    wins = turned = 0
    for t in range(td.batch_size[0] - 1):
        k = int(rot[t])
        if k in (0, 18):  # no turn or a half turn: both directions agree
            continue
        crops = rotated_crops(now[t : t + 1], pick_pix[t : t + 1], 20, 36)[0, :, 0]
        target = rotated_crops(nxt[t : t + 1], place_pix[t : t + 1], 20, 1)[0, 0, 0]
        err = ((crops - target) ** 2).sum((-1, -2))
        turned += 1
        wins += bool(err[k] < err[(36 - k) % 36])
    assert turned >= 2 and wins >= 0.75 * turned

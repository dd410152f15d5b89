"""``ResizeImage``: a torchvision-free resize in TorchRL envs (uint8 and float images, specs, reset/step/rollout)."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs import Compose, ToTensorImage, TransformedEnv
from torchrl.envs.utils import check_env_specs

from lavaman_rl import keys
from lavaman_rl.envs.tabletop import OraclePolicy, TabletopEnv
from lavaman_rl.images import resize_uint8
from lavaman_rl.transforms import ResizeImage

torch.set_num_threads(1)

SMALL, FLOAT = ("observation", "small"), ("observation", "float_small")


@pytest.fixture(scope="module")
def base():
    env = TabletopEnv("stack-block-pyramid-seq", split="train")  # [3, 320, 160] images that change every step
    yield env
    env.close()


def test_resize_uint8_images_in_a_rollout(base):
    env = TransformedEnv(base, ResizeImage(80, 40, out_keys=[SMALL]))
    check_env_specs(env)
    spec = env.observation_spec[SMALL]
    assert spec.shape == (3, 80, 40) and spec.dtype == torch.uint8 and isinstance(spec, Bounded)
    assert int(spec.space.low.max()) == 0 and int(spec.space.high.min()) == 255
    assert env.observation_spec[keys.OBS_IMAGE].shape == (3, 320, 160)  # the input is kept
    env.set_seed(4)
    reset = env.reset()
    assert torch.equal(reset[SMALL], resize_uint8(reset[keys.OBS_IMAGE], (80, 40)))
    env.set_seed(4)
    td = env.rollout(3, OraclePolicy(base))
    assert td.batch_size[0] == 3 and not torch.equal(td[SMALL][0], td[SMALL][-1])
    assert torch.equal(td[SMALL], resize_uint8(td[keys.OBS_IMAGE], (80, 40)))
    assert torch.equal(td["next", SMALL], resize_uint8(td["next", keys.OBS_IMAGE], (80, 40)))
    # default out_keys: the image itself is replaced, spec included
    inplace = TransformedEnv(base, ResizeImage(64, 32))
    check_env_specs(inplace)
    assert inplace.observation_spec[keys.OBS_IMAGE].shape == (3, 64, 32)
    inplace.set_seed(4)
    assert torch.equal(inplace.reset()[keys.OBS_IMAGE], resize_uint8(reset[keys.OBS_IMAGE], (64, 32)))


def test_resize_float_images_after_totensorimage(base):
    env = TransformedEnv(base, Compose(
        ToTensorImage(in_keys=[keys.OBS_IMAGE], out_keys=[FLOAT], shape_tolerant=True),
        ResizeImage(80, 40, in_keys=[FLOAT]),
        ResizeImage(80, 40, out_keys=[SMALL]),
    ))
    check_env_specs(env)
    spec = env.observation_spec[FLOAT]
    assert spec.shape == (3, 80, 40) and spec.dtype == torch.float32
    assert float(spec.space.low.max()) == 0.0 and float(spec.space.high.min()) == 1.0
    env.set_seed(4)
    td = env.rollout(2, OraclePolicy(base))
    raw = td[keys.OBS_IMAGE].float() / 255
    ref = F.interpolate(raw, size=(80, 40), mode="bilinear", align_corners=False, antialias=True)
    torch.testing.assert_close(td[FLOAT], ref, rtol=0, atol=1e-6)
    # the uint8 path is the float path rounded: within half a grey level
    assert (td[FLOAT] * 255 - td[SMALL].float()).abs().max() <= 0.5 + 1e-3


def test_resize_as_a_module_on_any_batch():
    img = torch.randint(0, 256, (2, 5, 3, 32, 16), dtype=torch.uint8)
    td = TensorDict({keys.OBS_IMAGE: img}, batch_size=[2, 5])
    out = ResizeImage(8, 4)(td)
    assert torch.equal(out[keys.OBS_IMAGE], resize_uint8(img, (8, 4)))
    # an antialiased 3x downsize averages: a one-pixel checkerboard becomes mid grey (plain bilinear would
    # land on pixel centres and return 0s and 255s)
    board = ((torch.arange(36)[:, None] + torch.arange(18)[None]) % 2 * 255).to(torch.uint8).expand(3, 36, 18)
    small = ResizeImage(12, 6)(TensorDict({keys.OBS_IMAGE: board}, batch_size=[]))[keys.OBS_IMAGE]
    assert small.min() >= 120 and small.max() <= 135
    plain = F.interpolate(board[None].float(), size=(12, 6), mode="bilinear", align_corners=False)
    assert plain.min() == 0 and plain.max() == 255


@pytest.mark.parametrize("h, w, name", [(0, 40, "h"), (80, -1, "w"), (80, 2.5, "w"), ("80", 40, "h"), (True, 40, "h")])
def test_bad_sizes(h, w, name):
    with pytest.raises(ValueError, match=rf"^{name}: expected a positive int"):
        ResizeImage(h, w)


def test_bad_inputs(base):
    with pytest.raises(ValueError, match="out_keys"):
        ResizeImage(8, 8, in_keys=[keys.OBS_IMAGE], out_keys=[SMALL, FLOAT])
    with pytest.raises(KeyError, match="no image key"):
        TransformedEnv(base, ResizeImage(8, 8, in_keys=[("observation", "rgb")])).observation_spec
    with pytest.raises(TypeError, match="int64"):
        ResizeImage(8, 8)(TensorDict({keys.OBS_IMAGE: torch.zeros(3, 16, 16, dtype=torch.int64)}, batch_size=[]))
    with pytest.raises(ValueError, match=r"\[C, H, W\]|\[\*B, C, H, W\]"):
        ResizeImage(8, 8)(TensorDict({keys.OBS_IMAGE: torch.zeros(16, 16)}, batch_size=[]))

"""The three TorchRL envs (tabletop, Franka Kitchen, ManiSkill) follow one set of conventions: ``success`` is
an observation entry that sets ``terminated``, images are bounded uint8 ``[3, H, W]``, ``set_seed(s)`` makes
the next reset build episode ``s`` (then ``s + 1``, ...) and returns TorchRL's next seed, and TorchRL's pixel
transforms ``ToTensorImage`` + ``CatFrames`` see the env's own frames."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDictBase
from torchrl._utils import seed_generator
from torchrl.data import Bounded
from torchrl.envs import CatFrames, Compose, ToTensorImage, TransformedEnv
from torchrl.envs.utils import check_env_specs

from lavaman_rl import keys

torch.set_num_threads(1)

PIX = ("observation", "pixels")


class _Constant:
    """Policy writing the same ``"action"`` every step."""

    def __init__(self, action: torch.Tensor):
        self.action = action

    def __call__(self, td: TensorDictBase) -> TensorDictBase:
        return td.set(keys.ACTION, self.action.clone())


def _tabletop():
    from lavaman_rl.envs.tabletop import OraclePolicy, TabletopEnv

    env = TabletopEnv("stack-block-pyramid-seq", split="train")  # six oracle steps, each moves a block
    return env, OraclePolicy(env), 10


def _kitchen():
    from lavaman_rl.envs.kitchen import KitchenEnv

    env = KitchenEnv("slide_door", views=("left_cap", "right_cap"), image_size=64, render_size=80, horizon=4)
    return env, _Constant(torch.full((9,), 0.5)), 4


def _maniskill():
    from lavaman_rl.envs.maniskill import ManiSkillEnv

    env = ManiSkillEnv("PickCube-v1", pixels=True, image_size=(48, 48), max_steps=4)
    spec = env.full_action_spec[keys.ACTION]
    target = spec.space.low + 0.3 * (spec.space.high - spec.space.low)  # joints driven away from the start pose
    return env, _Constant(target.float()), 4


@pytest.fixture(scope="module", params=["tabletop", "kitchen", "maniskill"])
def setup(request):
    env, policy, steps = {"tabletop": _tabletop, "kitchen": _kitchen, "maniskill": _maniskill}[request.param]()
    yield env, policy, steps
    if not env.is_closed:
        env.close()


def _image_keys(env) -> list:
    return [k for k in env.observation_spec.keys(True, True) if isinstance(k, tuple) and k[-1].startswith("image")]


def test_specs(setup):
    """``success`` bool [1] in the observation spec (not a done key), the three done keys, images bounded uint8."""
    env, _, _ = setup
    check_env_specs(env)
    assert keys.SUCCESS in env.observation_spec.keys()
    spec = env.observation_spec[keys.SUCCESS]
    assert spec.dtype == torch.bool and spec.shape == (1,)
    assert sorted(env.done_keys) == sorted([keys.DONE, keys.TERMINATED, keys.TRUNCATED])
    images = _image_keys(env)
    assert keys.OBS_IMAGE in images
    for k in images:
        s = env.observation_spec[k]
        assert isinstance(s, Bounded) and s.dtype == torch.uint8 and s.shape[0] == 3, (k, s)
        assert int(s.space.low.min()) == 0 and int(s.space.low.max()) == 0, k
        assert int(s.space.high.min()) == 255 and int(s.space.high.max()) == 255, k


def test_success_sets_terminated(setup):
    """False at reset; every step with ``success`` is ``terminated`` (and so ``done``)."""
    env, policy, steps = setup
    env.set_seed(4)
    td = env.rollout(steps, policy, break_when_any_done=True)
    assert not td[0][keys.SUCCESS].any()
    nxt = td["next"]
    assert (nxt[keys.TERMINATED] | ~nxt[keys.SUCCESS]).all() and (nxt[keys.DONE] | ~nxt[keys.TERMINATED]).all()
    if env.__class__.__name__ == "TabletopEnv":  # the oracle solves the pyramid: the episode ends on success
        assert nxt[keys.SUCCESS][-1].item() and nxt[keys.TERMINATED][-1].item() and td.batch_size[0] == 6


def _obs(td):
    return {k: td.get(k).clone() for k in (keys.OBS_IMAGE, keys.OBS_STATE) if k in td.keys(True)}


def test_seeding_rule(setup):
    """``set_seed(s)``: the next reset builds episode ``s``, the one after ``s + 1``, whatever came before; it
    returns TorchRL's next seed."""
    env, _, _ = setup
    assert env.set_seed(21) == seed_generator(21)
    a = _obs(env.reset())
    assert env.episode_seed == 21
    b = _obs(env.reset())
    assert env.episode_seed == 22
    assert any(not torch.equal(a[k], b[k]) for k in a)  # a different episode
    env.set_seed(5)
    env.reset()  # another history
    env.set_seed(22)
    again_b = _obs(env.reset())
    env.set_seed(21)
    again_a = _obs(env.reset())
    for k in a:
        assert torch.equal(a[k], again_a[k]) and torch.equal(b[k], again_b[k]), k


def test_totensorimage_and_catframes(setup):
    """``ToTensorImage`` → float ``[3, H, W]`` = the env's uint8 image / 255; ``CatFrames(N=2, dim=-3)`` →
    ``[6, H, W]`` = (previous frame, current frame), the first frame repeated at reset."""
    env, policy, steps = setup
    tenv = TransformedEnv(env, Compose(
        ToTensorImage(in_keys=[keys.OBS_IMAGE], out_keys=[PIX], shape_tolerant=True),  # channel-first input
        CatFrames(N=2, dim=-3, in_keys=[PIX]),
    ))
    check_env_specs(tenv)
    spec = tenv.observation_spec[PIX]
    _, h, w = env.observation_spec[keys.OBS_IMAGE].shape
    assert spec.shape == (6, h, w) and spec.dtype == torch.float32
    tenv.set_seed(4)
    td = tenv.rollout(steps, policy, break_when_any_done=True)
    T = td.batch_size[0]
    assert T >= 3
    raw, raw_next = td[keys.OBS_IMAGE], td["next", keys.OBS_IMAGE]
    assert raw.dtype == torch.uint8 and not torch.equal(raw[0], raw[-1])  # the frames change
    prev = torch.cat([raw[:1], raw[:-1]])
    exp = torch.cat([prev, raw], dim=-3).float() / 255
    exp_next = torch.cat([raw, raw_next], dim=-3).float() / 255
    torch.testing.assert_close(td[PIX], exp, rtol=0, atol=1e-6)
    torch.testing.assert_close(td["next", PIX], exp_next, rtol=0, atol=1e-6)

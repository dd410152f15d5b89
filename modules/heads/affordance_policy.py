"""The tabletop policy: env observation → SE(2) pick and place poses through the affordance maps.

Pixel ↔ pose conversion is the workspace's (:mod:`lavaman_rl.workspace`): pixel ``(row u, col v)`` ↔
world ``x = x0 + (v + ½)·ps``, ``y = y0 + (u + ½)·ps``, ``z`` from the height map. The pick
is a suction point (yaw 0); the place yaw is the rotation bin ``k · 10°`` of the place map (expanded
or transport), i.e. the rotation applied to the object between pick and place (CLIPort's convention:
the label is ``place_yaw - pick_yaw``).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from lavaman_rl import keys
from lavaman_rl.workspace import HEIGHT_PX, WIDTH_PX, pixels_to_xyz, xy_to_pixels

from .affordance import AffordanceHead, LavaManAffordance, bin_yaw, rotation_bin

__all__ = ["pose_labels", "AffordancePolicy"]


def pose_labels(pick: torch.Tensor, place: torch.Tensor, rotations: int = 36) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Demonstrated poses ``[B, 3]`` (x, y, yaw) → pick pixel ``[B, 2]``, place pixel ``[B, 2]`` and
    rotation bin ``[B]`` of ``place_yaw - pick_yaw``."""
    for name, t in (("pick", pick), ("place", place)):
        if t.ndim != 2 or t.shape[-1] != 3:
            raise ValueError(f"{name}: expected poses [B, 3] (x, y, yaw), got {list(t.shape)}")
    return xy_to_pixels(pick), xy_to_pixels(place), rotation_bin(place[:, 2] - pick[:, 2], rotations)


class AffordancePolicy(TensorDictModuleBase):
    """TorchRL policy: ``OBS_IMAGE``, ``OBS_HEIGHT``, ``INSTRUCTION`` → ``ACTION_PICK``, ``ACTION_PLACE``.

    Accepts unbatched env observations (``[3, H, W]``) or batched ones (``[B, 3, H, W]``). Deterministic
    (argmax of the pick map, then of the pick-conditioned place map). Also writes the affordance
    logits and the predicted goal image, for logging. ``bf16=True`` runs the network under bf16
    autocast (faster on AVX512-BF16 CPUs and GPUs; argmax ties may resolve differently than in fp32).
    The network runs on the device of its parameters (``policy.model.to("cuda")``); observations and
    outputs stay on the host.
    """

    in_keys = [keys.OBS_IMAGE, keys.OBS_HEIGHT, keys.INSTRUCTION]
    out_keys = [keys.ACTION_PICK, keys.ACTION_PLACE, keys.AFFORD_PICK, keys.AFFORD_PLACE, keys.GOAL_PRED]

    def __init__(self, model: LavaManAffordance, bf16: bool = False):
        super().__init__()
        self.model = model
        self.bf16 = bf16

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        image = td.get(keys.OBS_IMAGE)
        unbatched = image.ndim == 3
        inp = td.select(*self.in_keys, strict=True)
        if unbatched:
            inp = inp.unsqueeze(0)
        if inp.get(keys.OBS_IMAGE).shape[-2:] != (HEIGHT_PX, WIDTH_PX):
            raise ValueError(f"{keys.OBS_IMAGE}: expected [..., 3, {HEIGHT_PX}, {WIDTH_PX}], got {list(image.shape)}")
        was_training = self.model.training
        if was_training:  # eval() walks every submodule: ~15 % of a batch-1 call if done on every step
            self.model.eval()
        host = image.device
        dev = next(self.model.parameters()).device  # the network's device; observations come from the host
        with torch.autocast(dev.type, dtype=torch.bfloat16, enabled=self.bf16):
            out = self.model(inp.to(dev)).to(host)
        if was_training:
            self.model.train()
        place = out.get(keys.AFFORD_PLACE).float()
        pick_pix = out.get(keys.AFFORD_PICK_PIX)
        k_rc = AffordanceHead.argmax_place(place)
        k_rc[:, 1:] = self.model.head.cells_to_pixels(k_rc[:, 1:])  # map cells → pixels of the observation
        height = inp.get(keys.OBS_HEIGHT)
        pick_xyz = pixels_to_xyz(pick_pix, height).float()
        place_xyz = pixels_to_xyz(k_rc[:, 1:], height).float()  # z unused by the SE(2) action
        yaw = bin_yaw(k_rc[:, 0], place.shape[1])
        act_pick = torch.cat([pick_xyz[:, :2], torch.zeros_like(yaw)[:, None]], -1)
        act_place = torch.cat([place_xyz[:, :2], yaw[:, None]], -1)
        results = {
            keys.ACTION_PICK: act_pick,
            keys.ACTION_PLACE: act_place,
            keys.AFFORD_PICK: out.get(keys.AFFORD_PICK),
            keys.AFFORD_PLACE: place,
            keys.AFFORD_PICK_PIX: pick_pix,
            keys.GOAL_PRED: out.get(keys.GOAL_PRED),
            keys.AFFORD_PLACE_PIX: k_rc[:, 1:],
        }
        for k, v in results.items():
            td.set(k, v[0] if unbatched else v)
        return td


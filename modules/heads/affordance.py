"""Affordance head: decoder features → pick map ``[B, H, W]`` and place map ``[B, R, H, W]``.

Paper appendix "Affordance head": 4 convolutional stages with skip connections turn the transformer
output (goal fully masked) into full-resolution affordance maps; the input image and the predicted goal
image are concatenated into the convolutions; rotation is an expanded map of 36 instances of 10°, with
one softmax over the expanded map.

Here each stage upsamples (the product of the 4 factors is the patch size, so ``p = 16`` gives
×2 ×2 ×2 ×2 back to full resolution), concatenates the skip inputs resized to that resolution
(RGB, height map, predicted goal RGB: 7 channels, plus the pick marker for the place branch) and applies
a residual 3×3 conv block. The place branch is conditioned on the pick (its decoder feature added to
every cell and a marker channel at the pick pixel), so the placement and rotation follow the object
picked; during training the pick is the demonstrated one, at inference the argmax of the pick map.

``map_stride=s`` (default 1, the paper's full resolution) runs the whole head on the image
area-pooled to ``H/s × W/s`` and writes its maps at that size, one cell per ``s × s`` pixels: a
step costs ~1/s² of the convolutions, the labels become cells (``pixel // s``) and the chosen cell's
centre is the action's pixel (``cells_to_pixels``).

``place_head="transport"`` replaces the expanded place map with CLIPort's transport (rotated crops
around the pick cross-correlated with a key map, ``modules/heads/transport.py``); both write the same
``[B, R, H, W]`` place logits and are trained, saved and evaluated by the same code.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from lavaman_rl import keys
from lavaman_rl.atomic import read_json
from lavaman_rl.images import resize_uint8

from ..pixels import normalize
from ..pretrained import CONFIG_NAME, Pretrained, read_weights
from .transport import TransportQuery, correlate, rotated_crops

BACKBONE_DIR = "backbone"  # the backbone's save_pretrained directory inside an affordance checkpoint
LEGACY_CONFIG, LEGACY_WEIGHTS = "head.json", "head.safetensors"  # the layout before save_pretrained

__all__ = ["AffordanceHead", "AffordanceHeadConfig", "PLACE_HEADS", "upsample_factors", "native_cell_size"]

PLACE_HEADS = ("expanded", "transport")  # the paper's 36-channel map | CLIPort's transport

DEFAULT_CHANNELS = (64, 32, 16, 8)  # measured on 2 CPU cores: ~30 ms per action for the head

_SKIP_CHANNELS = 7  # RGB (3) + height (1) + predicted goal RGB (3)
_HEIGHT_SCALE = 10.0  # metres → roughly unit range (tabletop heights are 0 … 0.28 m)


def upsample_factors(cell_size: int, stages: int = 4) -> list[int]:
    """Integer upsampling factors for ``stages`` stages whose product is ``cell_size``.

    Powers of two are spread from the first stage (16 → [2, 2, 2, 2], 8 → [2, 2, 2, 1],
    32 → [4, 2, 2, 2]); other sizes put the odd remainder in the first stage.
    """
    if cell_size < 1:
        raise ValueError(f"cell_size: expected a positive integer, got {cell_size}")
    twos = 0
    rest = cell_size
    while rest % 2 == 0:
        rest //= 2
        twos += 1
    factors = [1] * stages
    for i in range(twos):
        factors[i % stages] *= 2
    factors[0] *= rest
    return sorted(factors, reverse=True)


def native_cell_size(backbone_config, image_size: tuple[int, int] = (320, 160)) -> int:
    """Map pixels per backbone token when the backbone sees the map at the size it was built for.

    A backbone built for ``image_size / f`` (the same integer ``f`` for height and width, e.g. 160×80
    for the 320×160 map) sees the map resized to its own size, ``f · patch`` map pixels per token
    (patch 16 at 160×80 → 32, patch 8 at 160×80 → 16); any other backbone size (e.g. 224×224) gets 16:
    the full map at patch 16, position grid interpolated."""
    (h, w), (bh, bw) = image_size, backbone_config.image_size
    if h % bh == 0 and w % bw == 0 and h // bh == w // bw:
        return h // bh * backbone_config.patch_size
    return 16


class AffordanceHeadConfig:
    """Plain settings of the head (kept JSON-friendly: see ``to_dict``).

    ``cell_size``: full-resolution pixels per token of the backbone grid (16 for patch 16 on the
    320×160 map or patch 8 on a 160×80 copy of it, 32 for patch 16 on a 160×80 copy).
    ``place_head``: ``"expanded"`` (one 1×1 conv to ``rotations`` channels, the paper's) or
    ``"transport"`` (CLIPort's: ``crop_size`` px crops around the pick, rotated ``rotations`` times,
    correlated with a ``transport_dim``-channel key map at 1/``transport_stride`` resolution).
    ``map_stride``: image pixels per side of a map cell (1: maps at full resolution; 2: at half
    resolution, ~4× fewer operations; the expanded place head only)."""

    def __init__(
        self,
        decoder_width: int,
        cell_size: int = 16,
        image_size: tuple[int, int] = (320, 160),
        channels: tuple[int, ...] = DEFAULT_CHANNELS,
        rotations: int = 36,
        place_head: str = "expanded",
        crop_size: int = 64,
        transport_dim: int = 3,
        transport_stride: int = 2,
        map_stride: int = 1,
    ):
        if len(channels) != 4:
            raise ValueError(f"channels: expected 4 stage widths, got {channels}")
        h, w = image_size
        if h % cell_size or w % cell_size:
            raise ValueError(f"image_size {image_size} is not divisible by cell_size {cell_size}")
        if map_stride < 1 or h % map_stride or w % map_stride or cell_size % map_stride:
            raise ValueError(f"map_stride {map_stride}: must be a positive integer dividing image_size {image_size} "
                             f"and cell_size {cell_size}")
        if map_stride > 1 and place_head != "expanded":
            raise ValueError(f"map_stride {map_stride}: only the expanded place head has a stride option "
                             f"(place_head={place_head!r} needs map_stride=1)")
        if place_head not in PLACE_HEADS:
            raise ValueError(f"place_head: expected one of {PLACE_HEADS}, got {place_head!r}")
        if transport_stride < 1 or h % transport_stride or w % transport_stride or crop_size % (2 * transport_stride):
            raise ValueError(f"transport_stride {transport_stride}: must divide image_size {image_size} and "
                             f"crop_size {crop_size} into an even number of pixels")
        self.decoder_width = int(decoder_width)
        self.cell_size = int(cell_size)
        self.image_size = (int(h), int(w))
        self.channels = tuple(int(c) for c in channels)
        self.rotations = int(rotations)
        self.place_head = place_head
        self.crop_size = int(crop_size)
        self.transport_dim = int(transport_dim)
        self.transport_stride = int(transport_stride)
        self.map_stride = int(map_stride)

    @property
    def map_size(self) -> tuple[int, int]:
        """Height and width of the maps the head writes: ``image_size // map_stride``."""
        return self.image_size[0] // self.map_stride, self.image_size[1] // self.map_stride

    def to_dict(self) -> dict:
        return {
            "decoder_width": self.decoder_width,
            "cell_size": self.cell_size,
            "image_size": list(self.image_size),
            "channels": list(self.channels),
            "rotations": self.rotations,
            "place_head": self.place_head,
            "crop_size": self.crop_size,
            "transport_dim": self.transport_dim,
            "transport_stride": self.transport_stride,
            "map_stride": self.map_stride,
        }

    @classmethod
    def from_dict(cls, d: dict) -> "AffordanceHeadConfig":
        """Inverse of ``to_dict``; checkpoints written before the transport option read as ``expanded``."""
        return cls(
            decoder_width=d["decoder_width"],
            cell_size=d["cell_size"],
            image_size=tuple(d["image_size"]),
            channels=tuple(d["channels"]),
            rotations=d["rotations"],
            place_head=d.get("place_head", "expanded"),
            crop_size=d.get("crop_size", 64),
            transport_dim=d.get("transport_dim", 3),
            transport_stride=d.get("transport_stride", 2),
            map_stride=d.get("map_stride", 1),
        )


def _group_norm(c: int) -> nn.GroupNorm:
    return nn.GroupNorm(min(8, c), c)


class _Stage(nn.Module):
    """Upsample ×f, concatenate the skip input, residual 3×3 conv block: ``[B,Ci,h,w] → [B,Co,fh,fw]``."""

    def __init__(self, c_in: int, c_skip: int, c_out: int, factor: int):
        super().__init__()
        self.factor = factor
        self.proj = nn.Conv2d(c_in + c_skip, c_out, 3, padding=1)
        self.block = nn.Sequential(_group_norm(c_out), nn.GELU(), nn.Conv2d(c_out, c_out, 3, padding=1))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        if self.factor > 1:
            x = F.interpolate(x, scale_factor=self.factor, mode="bilinear", align_corners=False)
        s = F.interpolate(skip, size=x.shape[-2:], mode="area") if skip.shape[-2:] != x.shape[-2:] else skip
        x = self.proj(torch.cat([x, s], dim=1))
        return F.gelu(x + self.block(x))


class _Trunk(nn.Module):
    """Patch-grid features ``[B, Dd, h, w]`` + skip ``[B, Cs, H/s, W/s]`` → ``[B, C_last, H/s, W/s]``
    (``s = cfg.map_stride``)."""

    def __init__(self, cfg: AffordanceHeadConfig, c_skip: int):
        super().__init__()
        ch = cfg.channels
        self.inp = nn.Conv2d(cfg.decoder_width, ch[0], 1)
        factors = upsample_factors(cfg.cell_size // cfg.map_stride, 4)
        c_in = [ch[0], ch[0], ch[1], ch[2]]
        self.stages = nn.ModuleList(_Stage(ci, c_skip, co, f) for ci, co, f in zip(c_in, ch, factors))

    def forward(self, grid: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = self.inp(grid)
        for stage in self.stages:
            x = stage(x, skip)
        return x


class AffordanceHead(TensorDictModuleBase):
    """TensorDict module: ``DECODED [B,N,Dd]`` (+ image, height, predicted goal) → affordance logits.

    Reads ``keys.DECODED`` ``[B, N, Dd]`` (N = (H/p)·(W/p), row-major patch grid), ``keys.OBS_IMAGE``
    uint8 ``[B, 3, H, W]``, ``keys.OBS_HEIGHT`` float ``[B, 1, H, W]`` (metres), ``keys.GOAL_PRED``
    float ``[B, 3, h, w]`` (optional, any size, resized to H×W; zeros when absent) and ``keys.AFFORD_PICK_PIX`` long ``[B, 2]``
    (row, col) of the pick to condition the place map on (optional; argmax of the pick map when
    absent). Writes ``keys.AFFORD_PICK`` ``[B, H/s, W/s]`` and ``keys.AFFORD_PLACE`` ``[B, R, H/s, W/s]``
    logits (softmax over the cells and over R × the cells; ``s = cfg.map_stride``, 1 by default) and
    ``keys.AFFORD_PICK_PIX`` (pixels) if absent.
    """

    in_keys = [keys.DECODED, keys.OBS_IMAGE, keys.OBS_HEIGHT]
    out_keys = [keys.AFFORD_PICK, keys.AFFORD_PLACE]

    def __init__(self, cfg: AffordanceHeadConfig):
        super().__init__()
        self.cfg = cfg
        self.pick_trunk = _Trunk(cfg, _SKIP_CHANNELS)
        self.pick_out = nn.Conv2d(cfg.channels[-1], 1, 1)
        if cfg.place_head == "expanded":
            self.place_trunk = _Trunk(cfg, _SKIP_CHANNELS + 1)
            self.pick_cond = nn.Linear(cfg.decoder_width, cfg.decoder_width)
            self.place_out = nn.Conv2d(cfg.channels[-1], cfg.rotations, 1)
            nn.init.zeros_(self.pick_cond.weight)
            nn.init.zeros_(self.pick_cond.bias)
        else:  # transport: the key map sees the scene, the query the rotated crops around the pick
            self.place_trunk = _Trunk(cfg, _SKIP_CHANNELS)
            self.place_out = nn.Conv2d(cfg.channels[-1], cfg.transport_dim, 1)
            self.query = TransportQuery(_SKIP_CHANNELS, cfg.decoder_width, cfg.transport_dim)

    # -- pieces ------------------------------------------------------------------------------------
    def _grid(self, decoded: torch.Tensor) -> torch.Tensor:
        b, n, d = decoded.shape
        h, w = self.cfg.image_size
        gh, gw = h // self.cfg.cell_size, w // self.cfg.cell_size
        if n != gh * gw or d != self.cfg.decoder_width:
            raise ValueError(
                f"{keys.DECODED}: expected [B, {gh * gw}, {self.cfg.decoder_width}] for image "
                f"{h}x{w} and cell {self.cfg.cell_size}, got {list(decoded.shape)}"
            )
        return decoded.transpose(1, 2).reshape(b, d, gh, gw)

    def _skip(self, image: torch.Tensor, height: torch.Tensor, goal: torch.Tensor | None) -> torch.Tensor:
        """Image ``[B, 3, H, W]``, height ``[B, 1, H, W]``, goal ``[B, 3, h', w']`` or None → skip input
        ``[B, 7, H/s, W/s]`` (area-pooled when ``s = map_stride > 1``)."""
        b = image.shape[0]
        h, w = self.cfg.image_size
        s = self.cfg.map_stride
        if image.shape[1:] != (3, h, w) or height.shape[1:] != (1, h, w):
            raise ValueError(
                f"{keys.OBS_IMAGE}/{keys.OBS_HEIGHT}: expected [B, 3, {h}, {w}] and [B, 1, {h}, {w}], "
                f"got {list(image.shape)} and {list(height.shape)}"
            )
        dtype = self.pick_out.weight.dtype
        rgb = normalize(image, "centered").to(dtype) if image.dtype == torch.uint8 else image.to(dtype)
        hgt = height.to(dtype) * _HEIGHT_SCALE
        if s > 1:
            rgb, hgt = F.avg_pool2d(rgb, s), F.avg_pool2d(hgt, s)
        mh, mw = self.cfg.map_size
        if goal is None:
            goal = torch.zeros(b, 3, mh, mw, dtype=dtype, device=image.device)
        elif tuple(goal.shape[-2:]) != (mh, mw):  # predicted at the backbone's input size
            goal = F.interpolate(goal.to(dtype), size=(mh, mw), mode="bilinear", align_corners=False)
        return torch.cat([rgb, hgt, goal.to(dtype)], dim=1)

    def pick_logits(self, grid: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        """``[B, Dd, h, w]``, ``[B, 7, H/s, W/s]`` → pick logits ``[B, H/s, W/s]``."""
        return self.pick_out(self.pick_trunk(grid, skip))[:, 0]

    def place_logits(self, grid: torch.Tensor, skip: torch.Tensor, pick_pix: torch.Tensor) -> torch.Tensor:
        """Place logits ``[B, R, H/s, W/s]`` conditioned on ``pick_pix`` long ``[B, 2]`` (row, col in pixels)."""
        b = grid.shape[0]
        h, w = self.cfg.image_size
        p = self.cfg.cell_size
        s = self.cfg.map_stride
        rows = pick_pix[:, 0].clamp(0, h - 1)
        cols = pick_pix[:, 1].clamp(0, w - 1)
        cell = grid[torch.arange(b, device=grid.device), :, rows // p, cols // p]  # [B, Dd]
        if self.cfg.place_head == "transport":
            return self.transport_logits(grid, skip, torch.stack([rows, cols], -1), cell)
        grid = grid + self.pick_cond(cell)[:, :, None, None]
        mh, mw = self.cfg.map_size
        r = torch.arange(mh, device=skip.device)
        c = torch.arange(mw, device=skip.device)
        near_r = (r[None, :] - rows[:, None] // s).abs() <= p // s // 2  # [B, H/s]
        near_c = (c[None, :] - cols[:, None] // s).abs() <= p // s // 2  # [B, W/s]
        marker = (near_r[:, None, :, None] & near_c[:, None, None, :]).to(skip.dtype)  # patch-sized square
        return self.place_out(self.place_trunk(grid, torch.cat([skip, marker], dim=1)))

    def transport_logits(self, grid: torch.Tensor, skip: torch.Tensor, pick_pix: torch.Tensor,
                         cell: torch.Tensor) -> torch.Tensor:
        """CLIPort's transport: key map ``[B, D, H/s, W/s]`` (trunk output, ``s × s`` mean-pooled), query
        kernels from the skip input's ``crop_size`` px crop around ``pick_pix`` ``[B, 2]`` rotated
        ``R`` times (``[B, R, D, k/s, k/s]``), their correlation upsampled ×s → ``[B, R, H, W]``.
        The logits are scaled by ``1/sqrt(D · (k/s)²)``, the number of products each one sums."""
        s = self.cfg.transport_stride
        key = self.place_out(self.place_trunk(grid, skip))
        small = skip
        if s > 1:
            key, small = F.avg_pool2d(key, s), F.avg_pool2d(skip, s)
        centre = (pick_pix.to(torch.float32) + 0.5) / s - 0.5  # the pick in the pooled map's pixels
        k = self.cfg.crop_size // s
        kernels = self.query(rotated_crops(small, centre, k, self.cfg.rotations), cell)
        out = correlate(key, kernels) / math.sqrt(self.cfg.transport_dim * k * k)
        if s > 1:
            out = F.interpolate(out, scale_factor=s, mode="bilinear", align_corners=False)
        return out

    def cells_to_pixels(self, rc: torch.Tensor) -> torch.Tensor:
        """Map cells (row, col) long ``[..., 2]`` → the pixel at each cell's centre (identity at stride 1)."""
        s = self.cfg.map_stride
        return rc * s + s // 2 if s > 1 else rc

    @staticmethod
    def argmax_pick(pick: torch.Tensor) -> torch.Tensor:
        """Pick logits ``[B, H, W]`` → (row, col) long ``[B, 2]`` of the map (cells; ``cells_to_pixels``)."""
        b, h, w = pick.shape
        idx = pick.reshape(b, -1).argmax(-1)
        return torch.stack([idx // w, idx % w], dim=-1)

    @staticmethod
    def argmax_place(place: torch.Tensor) -> torch.Tensor:
        """Place logits ``[B, R, H, W]`` → (rotation, row, col) long ``[B, 3]`` of the map."""
        b, r, h, w = place.shape
        idx = place.reshape(b, -1).argmax(-1)
        return torch.stack([idx // (h * w), (idx // w) % h, idx % w], dim=-1)

    # -- module ------------------------------------------------------------------------------------
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        grid = self._grid(td.get(keys.DECODED))
        skip = self._skip(td.get(keys.OBS_IMAGE), td.get(keys.OBS_HEIGHT), td.get(keys.GOAL_PRED, None))
        pick = self.pick_logits(grid, skip)
        pick_pix = td.get(keys.AFFORD_PICK_PIX, None)
        if pick_pix is None:
            pick_pix = self.cells_to_pixels(self.argmax_pick(pick.detach()))
            td.set(keys.AFFORD_PICK_PIX, pick_pix)
        td.set(keys.AFFORD_PICK, pick)
        td.set(keys.AFFORD_PLACE, self.place_logits(grid, skip, pick_pix.long()))
        return td


def rotation_bin(yaw: torch.Tensor, rotations: int = 36) -> torch.Tensor:
    """Yaw (radians) → nearest rotation bin in ``[0, rotations)`` (bin k = k · 2π / rotations)."""
    step = 2 * math.pi / rotations
    return torch.remainder(torch.round(yaw / step), rotations).long()


def bin_yaw(k: torch.Tensor, rotations: int = 36) -> torch.Tensor:
    """Rotation bin → yaw in ``(-π, π]`` radians."""
    yaw = k.to(torch.float32) * (2 * math.pi / rotations)
    return torch.where(yaw > math.pi, yaw - 2 * math.pi, yaw)


class LavaManAffordance(Pretrained, TensorDictModuleBase):
    """LaVA-Man backbone (goal fully masked) + :class:`AffordanceHead`.

    Reads ``OBS_IMAGE`` uint8 ``[B, 3, H, W]``, ``OBS_HEIGHT`` ``[B, 1, H, W]``, ``INSTRUCTION``
    (B strings) and optionally ``AFFORD_PICK_PIX``; writes ``DECODED``, ``GOAL_PRED`` (at the backbone's
    input size), ``AFFORD_PICK`` ``[B, H/s, W/s]`` and ``AFFORD_PLACE`` ``[B, R, H/s, W/s]`` (``s`` the head's
    ``map_stride``). Any goal image in
    the input is ignored (the goal is what the model imagines). The backbone sees the observation
    resized to ``backbone_size`` (default: one token per ``cell_size`` pixels, e.g. 320×160 for patch 16
    and cell 16, 160×80 for patch 8 and cell 16 or for patch 16 and cell 32); the head works at full
    resolution. ``freeze_backbone=True`` trains the head only.

    Saved with ``save_pretrained(directory)`` (:mod:`~lavaman_rl.modules.pretrained`): ``config.json``
    (the head's config, ``freeze_backbone``, ``backbone_size``), ``model.safetensors`` (the head) and
    ``backbone/`` (the backbone's own ``save_pretrained`` directory); ``from_pretrained`` also reads
    the layout of earlier checkpoints (``head.json`` + ``head.safetensors`` + ``backbone/``).
    """

    in_keys = [keys.OBS_IMAGE, keys.OBS_HEIGHT, keys.INSTRUCTION]
    out_keys = [keys.AFFORD_PICK, keys.AFFORD_PLACE, keys.GOAL_PRED]

    def __init__(self, backbone, head: AffordanceHead, freeze_backbone: bool = False,
                 backbone_size: tuple[int, int] | None = None):
        super().__init__()
        h, w = head.cfg.image_size
        p, c = backbone.config.patch_size, head.cfg.cell_size
        if backbone_size is None:
            backbone_size = (h // c * p, w // c * p)
        backbone_size = (int(backbone_size[0]), int(backbone_size[1]))
        if backbone_size != (h // c * p, w // c * p):
            raise ValueError(
                f"backbone_size {backbone_size} with patch {p} does not give the head's {h // c}x{w // c} grid"
            )
        if head.cfg.decoder_width != backbone.config.decoder_width:
            raise ValueError(
                f"head expects decoder_width={head.cfg.decoder_width}, the backbone has {backbone.config.decoder_width}"
            )
        self.backbone = backbone
        self.head = head
        self.backbone_size = backbone_size
        self.freeze_backbone = freeze_backbone
        if freeze_backbone:
            backbone.requires_grad_(False)

    # -- save_pretrained / from_pretrained (modules.pretrained) -------------------------------------
    def pretrained_config(self) -> dict:
        return {"head": self.head.cfg.to_dict(), "freeze_backbone": self.freeze_backbone,
                "backbone_size": list(self.backbone_size)}

    def pretrained_state(self) -> dict[str, torch.Tensor]:
        return self.head.state_dict()  # the backbone is saved in backbone/

    def save_extra(self, directory: Path) -> None:
        self.backbone.save_pretrained(directory / BACKBONE_DIR)

    @classmethod
    def from_config(cls, config: dict, directory: Path, map_location="cpu") -> "LavaManAffordance":
        from ..lavaman import LavaMan

        head = AffordanceHead(AffordanceHeadConfig.from_dict(config["head"]))
        backbone = LavaMan.from_pretrained(Path(directory) / BACKBONE_DIR, map_location)
        return cls(backbone, head, bool(config.get("freeze_backbone", False)), tuple(config["backbone_size"]))

    def load_pretrained_state(self, state: dict, directory: Path) -> None:
        try:
            self.head.load_state_dict(state)
        except RuntimeError as e:
            raise ValueError(f"head weights in {str(directory)!r} do not match its config: {e}") from None

    @classmethod
    def from_pretrained(cls, directory, map_location: str | torch.device = "cpu") -> "LavaManAffordance":
        d = Path(directory)
        if not (d / CONFIG_NAME).is_file() and (d / LEGACY_CONFIG).is_file():  # the layout before save_pretrained
            meta = read_json(d / LEGACY_CONFIG, "affordance head config")
            config = {"head": meta, "freeze_backbone": meta.get("freeze_backbone", False),
                      "backbone_size": meta["backbone_size"]}
            model = cls.from_config(config, d, map_location)
            model.load_pretrained_state(read_weights(d, map_location, LEGACY_WEIGHTS), d)
            return model.to(map_location)
        if not (d / CONFIG_NAME).is_file():
            raise FileNotFoundError(f"no affordance checkpoint at {str(d)!r} (expected config.json, "
                                    f"model.safetensors and backbone/, written by save_pretrained)")
        return super().from_pretrained(d, map_location)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        inp = td.select(keys.OBS_IMAGE, keys.INSTRUCTION, strict=True)
        inp.set(keys.OBS_IMAGE, resize_uint8(inp.get(keys.OBS_IMAGE), self.backbone_size))
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze_backbone):
            out = self.backbone(inp)
        td.set(keys.DECODED, out.get(keys.DECODED))
        td.set(keys.GOAL_PRED, out.get(keys.GOAL_PRED))
        return self.head(td)


def make_affordance_model(backbone, freeze_backbone: bool = False, backbone_size=None, **head_kwargs) -> LavaManAffordance:
    """Wraps a LaVA-Man ``backbone`` with a fresh head sized from its config (``image_size`` 320×160 and
    ``cell_size`` from :func:`native_cell_size` by default, so the backbone sees the map at the size it
    was built for; every ``AffordanceHeadConfig`` field overridable, e.g. ``place_head``)."""
    image_size = tuple(head_kwargs.get("image_size", (320, 160)))
    head_kwargs.setdefault("cell_size", native_cell_size(backbone.config, image_size))
    cfg = AffordanceHeadConfig(backbone.config.decoder_width, **head_kwargs)
    return LavaManAffordance(backbone, AffordanceHead(cfg), freeze_backbone, backbone_size)


def save_affordance(model: LavaManAffordance, directory) -> Path:
    """``model.save_pretrained(directory)``."""
    return model.save_pretrained(directory)


def load_affordance(directory, map_location: str = "cpu") -> LavaManAffordance:
    """``LavaManAffordance.from_pretrained(directory, map_location)``."""
    return LavaManAffordance.from_pretrained(directory, map_location)


def is_affordance_checkpoint(directory) -> bool:
    """Whether ``directory`` holds a saved :class:`LavaManAffordance` (either layout)."""
    d = Path(directory)
    if (d / LEGACY_CONFIG).is_file():
        return True
    try:
        return read_json(d / CONFIG_NAME, "model config", missing={}).get("model_type") == "LavaManAffordance"
    except ValueError:
        return False


__all__ += ["rotation_bin", "bin_yaw", "LavaManAffordance", "make_affordance_model", "save_affordance", "load_affordance",
            "is_affordance_checkpoint"]

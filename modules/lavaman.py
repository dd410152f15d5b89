"""The composed LaVA-Man network, its presets, and checkpoints.

``make_lavaman(preset, text_encoder, image_size)`` → :class:`LavaMan`, a ``TensorDictSequential`` of
text → masker → Siamese encoder → fusion → decoder → goal-image head.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential

from lavaman_rl import keys

from .decoder import GoalDecoder, StartStreamDecoder
from .fusion import BiAttentionFusion, Fusion
from .heads.goal_image import GoalImageHead
from .masking import GoalMasker
from .pixels import PIXEL_NORMS
from .pretrained import CONFIG_NAME, Pretrained, read_config
from .text import TextEncoder, make_text_encoder
from .vit import SiameseViT


@dataclass
class LavaManConfig:
    """Architecture and pre-training switches. ``image_size`` is the size the sin-cos position grid is
    built for; other sizes divisible by ``patch_size`` are interpolated."""

    preset: str = "tiny"
    patch_size: int = 16
    width: int = 192  # encoder / fusion width D
    depth: int = 2  # ViT encoder blocks
    heads: int = 3
    fusion_depth: int = 2  # bi-directional fusion blocks
    decoder_width: int = 128  # Dd
    decoder_depth: int = 2
    decoder_heads: int = 4
    mlp_ratio: float = 4.0
    fusion_mlp_ratio: float = 4.0  # MLP after each fusion cross-attention pair; 0 = attention-only blocks
    image_size: tuple[int, int] = (224, 224)
    text_encoder: str = "minilm"  # spec string, see modules.text.make_text_encoder
    text_dim: int = 0  # filled from the text encoder
    mask_ratio: float = 0.95  # hidden fraction of goal patches (paper Fig. 6b: 0.95 is best)
    mask_start_ratio: float = 0.0  # > 0: mask the start image too (ablation "w/o asym. mask")
    # hidden goal patches: "round" = round(mask_ratio * N); "reference" = N - int(N * (1 - mask_ratio)),
    # the reference code's count (187 of 196 at 0.95 where "round" hides 186; modules/masking.py)
    mask_rule: str = "round"
    fusion: bool = True  # False: no fusion blocks; text becomes decoder cross-attention memory
    pixel_norm: str = "imagenet"  # "imagenet", "centered" or "clip", see modules.pixels
    norm_pix_loss: bool = False  # per-patch normalised regression targets
    # True: goal patch = normalised start patch + zero-initialised linear output (untrained model =
    # copy-start baseline); False (paper): the head predicts pixels directly
    goal_residual: bool = False
    # > 0: hidden patches whose true start→goal change exceeds change_threshold weigh 1 + changed_weight
    # in the loss (paper: plain MSE, 0); see modules/heads/goal_image.py
    changed_weight: float = 0.0
    change_threshold: float = 0.02
    # block types (docs/model.md, "b16 and ref"): "cross" = two cross-attentions + MLPs, text projected
    # to D; "biattn" = GLIP's bi-attention block (shared map, layer-scale, text at its own width; an
    # image-stream MLP when fusion_mlp_ratio > 0)
    fusion_block: str = "cross"
    # "goal" = goal stream is the residual stream (CroCo style); "start" = the reference decoder (the
    # goal queries the start stream, the start stream carries the residual and the prediction)
    decoder_block: str = "goal"
    cls_token: bool = False  # a cls token in front of the patches through encoder, fusion and decoder
    pos_col_first: bool = False  # sin-cos channels: column half first (MAE's table) instead of row first
    fusion_attn_drop: float = 0.0  # dropout on the bi-attention probabilities ("biattn" only)
    fusion_text_mask: bool = True  # False: "biattn" attends every text row, padding included
    text_pad_features: bool = False  # named text encoders: 77 tokens, the tower's features at padding
    init: str = "mae"  # "reference": PyTorch-default init for the decoder blocks and the patch-embed bias
    # "start" decoder: start tokens enter in a random order per sample, as in the reference code
    # (its unrestored masking shuffle; see modules/decoder.py)
    shuffle_start: bool = False

    @property
    def grid(self) -> tuple[int, int]:
        return self.image_size[0] // self.patch_size, self.image_size[1] // self.patch_size

    def validate(self) -> None:
        h, w = self.image_size
        if h % self.patch_size or w % self.patch_size:
            raise ValueError(f"image_size {h}x{w} must be divisible by patch_size {self.patch_size}")
        for name, dim, heads in (("width", self.width, self.heads), ("decoder_width", self.decoder_width, self.decoder_heads)):
            if dim % heads or dim % 4:
                raise ValueError(f"{name}={dim} must be divisible by its heads ({heads}) and by 4")
        if not 0.0 <= self.mask_ratio <= 1.0:
            raise ValueError(f"mask_ratio must be in [0, 1], got {self.mask_ratio}")
        if not 0.0 <= self.mask_start_ratio < 1.0:
            raise ValueError(f"mask_start_ratio must be in [0, 1), got {self.mask_start_ratio}")
        if self.pixel_norm not in PIXEL_NORMS:
            raise ValueError(f"pixel_norm must be one of {PIXEL_NORMS}, got {self.pixel_norm!r}")
        for name, value, options in (("fusion_block", self.fusion_block, FUSION_BLOCKS),
                                     ("decoder_block", self.decoder_block, DECODER_BLOCKS), ("init", self.init, INITS)):
            if value not in options:
                raise ValueError(f"{name} must be one of {options}, got {value!r}")
        if self.cls_token and (self.fusion_block, self.decoder_block) != ("biattn", "start"):
            raise ValueError("cls_token=True needs fusion_block='biattn' and decoder_block='start' (the reference blocks)")
        if self.shuffle_start and self.decoder_block != "start":
            raise ValueError("shuffle_start=True applies to decoder_block='start' only")
        if self.fusion_block == "cross" and (self.fusion_attn_drop or not self.fusion_text_mask):
            raise ValueError("fusion_attn_drop and fusion_text_mask=False apply to fusion_block='biattn' only")
        if not 0.0 <= self.fusion_attn_drop < 1.0:
            raise ValueError(f"fusion_attn_drop must be in [0, 1), got {self.fusion_attn_drop}")
        if self.goal_residual and self.norm_pix_loss:
            raise ValueError("goal_residual=True (goal = start + change, in pixel space) is incompatible with "
                             "norm_pix_loss=True (per-patch normalised targets); set one of them to False")


FUSION_BLOCKS = ("cross", "biattn")
DECODER_BLOCKS = ("goal", "start")
INITS = ("mae", "reference")

# the reference code's choices beyond sizes, shared by `ref` and `b16`
REFERENCE_BLOCKS = dict(fusion_block="biattn", decoder_block="start", cls_token=True, pos_col_first=True,
                        fusion_attn_drop=0.1, fusion_text_mask=False, text_pad_features=True, pixel_norm="clip",
                        init="reference")

PRESETS: dict[str, dict] = {
    # CPU default: trains in minutes
    "tiny": dict(width=192, depth=2, heads=3, fusion_depth=2, decoder_width=128, decoder_depth=2, decoder_heads=4),
    "small": dict(width=384, depth=4, heads=6, fusion_depth=4, decoder_width=256, decoder_depth=4, decoder_heads=8),
    # paper (appendix "Backbone architecture"): ViT-B/16 split into 6 attention + 6 bi-directional
    # blocks (encoder + fusion of ViT-Base size: each fusion block = bi-attention + image MLP), decoder
    # 8 × 512; CLIP ViT-B/32 text tokens (77 × 512); the reference code where the paper is silent
    "b16": dict(width=768, depth=6, heads=12, fusion_depth=6, decoder_width=512, decoder_depth=8, decoder_heads=16,
                **REFERENCE_BLOCKS, fusion_mlp_ratio=4.0),
    # the reference implementation's registered `mae_fuse`, block for block (docs/model.md)
    "ref": dict(width=768, depth=6, heads=12, fusion_depth=6, decoder_width=512, decoder_depth=4, decoder_heads=8,
                **REFERENCE_BLOCKS, fusion_mlp_ratio=0.0, shuffle_start=True, mask_rule="reference"),
}


class LavaMan(Pretrained, TensorDictSequential):
    """text → masker → encoder → fusion → decoder → head. Input: ``OBS_IMAGE`` uint8 ``[B,3,H,W]``,
    ``INSTRUCTION`` (B strings), optional ``GOAL_IMAGE`` (absent → goal fully masked) and
    ``GOAL_HIDDEN`` (used instead of sampling). Outputs: the ``("lavaman", ...)`` keys of ``lavaman_rl/keys.py``.
    Pass a fresh tensordict per call: a ``GOAL_HIDDEN`` left from a previous call is reused."""

    def __init__(self, config: LavaManConfig, text: TextEncoder, masker: GoalMasker, encoder: SiameseViT,
                 fusion: Fusion, decoder: GoalDecoder, head: GoalImageHead):
        super().__init__(text, masker, encoder, fusion, decoder, head)
        self.config = config

    text = property(lambda self: self.module[0])
    masker = property(lambda self: self.module[1])
    encoder = property(lambda self: self.module[2])
    fusion = property(lambda self: self.module[3])
    decoder = property(lambda self: self.module[4])
    head = property(lambda self: self.module[5])

    # -- save_pretrained / from_pretrained (modules.pretrained) -------------------------------------
    def pretrained_config(self) -> dict:
        cfg = dataclasses.asdict(self.config)
        cfg["image_size"] = list(cfg["image_size"])
        return cfg

    def pretrained_state(self) -> dict[str, torch.Tensor]:
        """The network without the frozen text tower (rebuilt from ``config.text_encoder``)."""
        return {k: v for k, v in self.state_dict().items() if not k.startswith(_TEXT_PREFIX)}

    @classmethod
    def from_config(cls, config: dict, directory: Path, map_location="cpu", text_encoder=None) -> "LavaMan":
        """``text_encoder`` overrides the stored spec (needed for custom encoders, or to point CLIP at
        another directory)."""
        cfg = _config_from_dict(config, Path(directory) / CONFIG_NAME)
        spec = text_encoder if text_encoder is not None else cfg.text_encoder
        if isinstance(spec, str) and spec.startswith("custom:"):
            raise ValueError(f"{directory} was saved with a custom text encoder ({spec}); pass text_encoder=<instance>")
        text = make_text_encoder(spec, pad_features=cfg.text_pad_features)
        if text.dim != cfg.text_dim:
            raise ValueError(f"text encoder {getattr(text, 'spec', spec)!r} has dim {text.dim}, "
                             f"the checkpoint expects {cfg.text_dim}")
        return build_lavaman(cfg, text)

    @classmethod
    def from_pretrained(cls, directory: str | os.PathLike, map_location: str | torch.device = "cpu",
                        text_encoder: "str | TextEncoder | None" = None) -> "LavaMan":
        """A model written by ``save_pretrained``, or shipped weights by name
        (``LavaMan.from_pretrained("tiny-tabletop")``, see :mod:`lavaman_rl.modules.zoo`)."""
        from .zoo import SHIPPED, is_shipped_name, shipped_dir

        if is_shipped_name(directory):
            directory = shipped_dir(directory)
        elif isinstance(directory, str) and not Path(directory).exists():
            raise FileNotFoundError(f"{directory!r} is neither a directory nor a shipped model name ({sorted(SHIPPED)})")
        return super().from_pretrained(directory, map_location, text_encoder=text_encoder)

    def loss(self, td: TensorDictBase) -> torch.Tensor:
        """Runs the model on ``td`` (needs ``GOAL_IMAGE``) and returns the scalar masked-patch MSE."""
        if keys.GOAL_IMAGE not in td.keys(include_nested=True):
            raise KeyError(f"model.loss needs the goal image {keys.GOAL_IMAGE!r} in the input")
        td = self(td)
        return self.head.loss(td)

    def trainable_parameters(self) -> list[torch.nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]


def build_lavaman(config: LavaManConfig, text: TextEncoder) -> LavaMan:
    """Builds the network for ``config`` around an already constructed text encoder."""
    config.text_dim = int(text.dim)
    config.validate()
    grid = config.grid
    masker = GoalMasker(config.patch_size, config.mask_ratio, config.mask_start_ratio, mask_rule=config.mask_rule)
    encoder = SiameseViT(config.patch_size, config.width, config.depth, config.heads, config.mlp_ratio,
                         grid, config.pixel_norm, config.cls_token, config.pos_col_first)
    fusion = _build_fusion(config)
    decoder = _build_decoder(config)
    head = GoalImageHead(config.decoder_width, config.patch_size, config.pixel_norm, config.norm_pix_loss,
                         residual=config.goal_residual, changed_weight=config.changed_weight,
                         change_threshold=config.change_threshold)
    _init_weights(torch.nn.ModuleList([encoder, fusion, decoder, head]))
    if config.init == "reference":
        _reference_init(encoder, decoder)
    head.reset_residual()  # after the generic init: the residual head starts at exactly zero
    return LavaMan(config, text, masker, encoder, fusion, decoder, head)


def random_like(model: LavaMan, seed: int) -> LavaMan:
    """The same architecture as ``model``, randomly initialised from ``seed`` (shares its frozen text
    encoder), in eval mode: the random-backbone baseline of the frozen-feature recipes."""
    import copy

    torch.manual_seed(seed)
    return build_lavaman(copy.deepcopy(model.config), model.text).eval()


def _build_fusion(config: LavaManConfig) -> Fusion | BiAttentionFusion:
    depth = config.fusion_depth if config.fusion else 0
    if config.fusion_block == "biattn":
        return BiAttentionFusion(config.width, config.text_dim, depth, config.heads, config.fusion_mlp_ratio,
                                 config.fusion_attn_drop, config.fusion_text_mask, config.cls_token)
    return Fusion(config.width, config.text_dim, depth, config.heads, config.fusion_mlp_ratio)


def _build_decoder(config: LavaManConfig) -> GoalDecoder | StartStreamDecoder:
    args = (config.width, config.decoder_width, config.decoder_depth, config.decoder_heads, config.patch_size,
            config.mlp_ratio, config.grid)
    text_dim = None if config.fusion else config.text_dim
    if config.decoder_block == "start":
        return StartStreamDecoder(*args, text_dim=text_dim, with_cls=config.cls_token, col_first=config.pos_col_first,
                                  shuffle_start=config.shuffle_start)
    return GoalDecoder(*args, text_dim=text_dim, col_first=config.pos_col_first)


def _reference_init(encoder: SiameseViT, decoder: GoalDecoder | StartStreamDecoder) -> None:
    """The reference code's init where it differs from :func:`_init_weights`: it builds its decoder
    blocks after its init pass (PyTorch defaults) and leaves the patch-embed bias at its default."""
    conv = encoder.vit.patch_embed.proj
    bound = 1.0 / math.sqrt(conv.weight[0].numel())
    torch.nn.init.uniform_(conv.bias, -bound, bound)  # nn.Conv2d's default bias init
    for m in decoder.blocks.modules():
        if isinstance(m, (torch.nn.Linear, torch.nn.LayerNorm)):
            m.reset_parameters()


def _init_weights(mod: torch.nn.Module) -> None:
    """MAE-style init: xavier-uniform linears (and the patch conv viewed as a linear), zero biases."""
    for m in mod.modules():
        if isinstance(m, torch.nn.Linear):
            torch.nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                torch.nn.init.zeros_(m.bias)
        elif isinstance(m, torch.nn.Conv2d):
            torch.nn.init.xavier_uniform_(m.weight.view(m.weight.shape[0], -1))
            if m.bias is not None:
                torch.nn.init.zeros_(m.bias)
        elif isinstance(m, torch.nn.LayerNorm):
            torch.nn.init.ones_(m.weight)
            torch.nn.init.zeros_(m.bias)


def make_config(preset: str = "tiny", image_size: tuple[int, int] = (224, 224), **overrides) -> LavaManConfig:
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; expected one of {sorted(PRESETS)}")
    names = {f.name for f in dataclasses.fields(LavaManConfig)}
    bad = sorted(set(overrides) - names)
    if bad:
        raise TypeError(f"unknown LavaManConfig fields {bad}; valid: {sorted(names)}")
    return LavaManConfig(**{**PRESETS[preset], "preset": preset, "image_size": tuple(int(s) for s in image_size), **overrides})


def make_lavaman(preset: str = "tiny", text_encoder: str | TextEncoder = "minilm",
                 image_size: tuple[int, int] = (224, 224), **overrides) -> LavaMan:
    """Builds a :class:`LavaMan` from a preset (``tiny``, ``small``, ``b16``, ``ref``).

    ``text_encoder``: ``"minilm"`` (offline default), ``"clip"`` / ``"clip:<dir>"`` (raises
    :class:`~lavaman_rl.modules.text.TextEncoderNotFoundError` when absent), or a ``TextEncoder``.
    ``overrides``: any :class:`LavaManConfig` field (e.g. ``fusion=False``, ``mask_start_ratio=0.5``).
    """
    config = make_config(preset, image_size, **overrides)
    config.validate()
    text = make_text_encoder(text_encoder, pad_features=config.text_pad_features)
    config.text_encoder = text.spec or f"custom:{type(text).__name__}"
    return build_lavaman(config, text)


def encoder_fusion(model: LavaMan) -> TensorDictSequential:
    """text → start encoder → fusion (writes ``FUSED [B,N,D]``; no goal needed). Shares the
    model's modules, for frozen-feature policies (paper appendix: Franka Kitchen uses the features
    after the fusion module)."""
    return TensorDictSequential(model.text, model.encoder, model.fusion)


# state-dict prefix of the frozen text tower (the first module of LavaMan), not saved
_TEXT_PREFIX = "module.0."


def _config_from_dict(raw: dict, path: Path) -> LavaManConfig:
    names = {f.name for f in dataclasses.fields(LavaManConfig)}
    unknown = sorted(set(raw) - names)
    if unknown:
        raise ValueError(f"LaVA-Man config {str(path)!r}: unknown fields {unknown}; known: {sorted(names)}")
    raw = dict(raw)
    if "image_size" in raw:
        raw["image_size"] = tuple(raw["image_size"])
    return LavaManConfig(**raw)




def save_lavaman(model: LavaMan, directory: str | os.PathLike) -> Path:
    """``model.save_pretrained(directory)``: ``model.safetensors`` (the network without the frozen text
    tower) and ``config.json`` (the text encoder referenced by its spec); returns the directory."""
    return model.save_pretrained(directory)


def load_config(directory: str | os.PathLike) -> LavaManConfig:
    """The :class:`LavaManConfig` in ``directory/config.json``; errors name the file when it is
    missing, corrupt, of another model type, or holds fields this version does not know."""
    return _config_from_dict(read_config(directory, "LavaMan"), Path(directory) / CONFIG_NAME)


def load_lavaman(directory: str | os.PathLike, text_encoder: str | TextEncoder | None = None,
                 map_location: str | torch.device = "cpu") -> LavaMan:
    """``LavaMan.from_pretrained(directory, map_location, text_encoder=...)``: a model written by
    :func:`save_lavaman`, or shipped weights by name (``load_lavaman("tiny-tabletop")``)."""
    return LavaMan.from_pretrained(directory, map_location, text_encoder=text_encoder)

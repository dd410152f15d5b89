"""Checkpoints of the reference LaVA-Man code (its registered ``mae_fuse`` model) → the ``ref`` preset.

The reference saves ``{"model": state_dict, "optimizer": ..., "epoch": ..., "args": ...}`` (or a bare
state dict) with its own module names: ``cls_token``, ``pos_embed``, ``patch_embed.*``, ``blocks.N.*``
(encoder), ``norm.*``, ``fuse_blocks.N.*`` (bi-attention fusion), ``decoder_embed.*``, ``mask_token``,
``decoder_pos_embed``, ``decoder_blocks.N.*``, ``decoder_norm.*``, ``decoder_pred.*`` and the frozen CLIP
text tower under ``clip_text.*``.

:func:`reference_manifest` is the key/shape table of that state dict for a given
:class:`~lavaman_rl.modules.LavaManConfig`, each key with its role:

* ``"param"``: copied into this project's parameter ``ours`` (rows ``part`` of it where the reference
  splits one of our linears: the decoder cross-attention's separate key and value projections fill
  the two halves of our ``cross.kv``);
* ``"unused"``: parameters the reference builds but never uses (each decoder block's language
  cross-attention and ``norm3``; the last fusion block's text-update path, whose output nothing
  reads): dropped and listed in the report;
* ``"fixed"``: the fixed sin-cos tables ``pos_embed`` and ``decoder_pos_embed``: not loaded (this
  project computes them) but checked to equal ours.

``clip_text.*`` keys are the frozen CLIP ViT-B/32 text tower, which the model loads from its own
directory (``text_encoder="clip:<dir>"``); they are skipped and counted in the report.
"""

from __future__ import annotations

import argparse
import os
from dataclasses import dataclass, field
from pathlib import Path

import torch

from .lavaman import LavaMan, LavaManConfig, make_lavaman
from .text import TextEncoder
from .vit import sincos_pos_embed

TEXT_TOWER_PREFIX = "clip_text."

# our state-dict prefixes (LavaMan = text, masker, encoder, fusion, decoder, head)
_ENC, _FUSE, _DEC, _HEAD = "module.2.vit.", "module.3.blocks.", "module.4.", "module.5."


@dataclass(frozen=True)
class ReferenceEntry:
    """One key of the reference state dict: its shape, role and where it goes in this project."""

    shape: tuple[int, ...]
    role: str  # "param", "unused" or "fixed"
    ours: str | None = None  # our state-dict key (role "param")
    part: tuple[int, int] = (0, 1)  # (index, count): rows [index·n, (index+1)·n) of ``ours``, n = shape[0]


# Per-module tables: (reference name, our name or None, kind, dims). kind "linear": weight [out, in] +
# bias [out]; "norm": weight + bias [d]; "tensor": one tensor of shape dims. Dims are symbols of
# _sizes(). A None our-name marks a parameter the reference never uses.
_ENCODER_BLOCK = (
    ("norm1", "norm1", "norm", ("D",)),
    ("attn.qkv", "attn.qkv", "linear", ("3D", "D")),
    ("attn.proj", "attn.proj", "linear", ("D", "D")),
    ("norm2", "norm2", "norm", ("D",)),
    ("mlp.fc1", "mlp.0", "linear", ("M", "D")),
    ("mlp.fc2", "mlp.2", "linear", ("D", "M")),
)
_FUSION_BLOCK = (
    ("layer_norm_v", "norm_img", "norm", ("D",)),
    ("layer_norm_l", "norm_txt", "norm", ("T",)),
    ("attn.v_proj", "q_img", "linear", ("D", "D")),
    ("attn.l_proj", "k_txt", "linear", ("D", "T")),
    ("attn.values_l_proj", "v_txt", "linear", ("D", "T")),
    ("attn.out_v_proj", "out_img", "linear", ("D", "D")),
    ("gamma_v", "gamma_img", "tensor", ("D",)),
    # the text-update path (absent from our last block)
    ("attn.values_v_proj", "v_img", "linear", ("D", "D")),
    ("attn.out_l_proj", "out_txt", "linear", ("T", "D")),
    ("gamma_l", "gamma_txt", "tensor", ("T",)),
)
_TEXT_UPDATE = ("attn.values_v_proj", "attn.out_l_proj", "gamma_l")
_DECODER_BLOCK = (
    ("norm1", "norm1", "norm", ("E",)),
    ("attn.qkv", "attn.qkv", "linear", ("3E", "E")),
    ("attn.proj", "attn.proj", "linear", ("E", "E")),
    ("norm_y", "norm_goal", "norm", ("E",)),
    ("norm2", "norm_start", "norm", ("E",)),
    ("cross_attn_img.projq", "cross.q", "linear", ("E", "E")),
    ("cross_attn_img.projk", "cross.kv#0", "linear", ("E", "E")),
    ("cross_attn_img.projv", "cross.kv#1", "linear", ("E", "E")),
    ("cross_attn_img.proj", "cross.proj", "linear", ("E", "E")),
    ("norm4", "norm_mlp", "norm", ("E",)),
    ("mlp.fc1", "mlp.0", "linear", ("F", "E")),
    ("mlp.fc2", "mlp.2", "linear", ("E", "F")),
    # the language cross-attention and its norm: built, never called (the decoder gets no text)
    ("cross_attn_lang.projq", None, "linear", ("E", "E")),
    ("cross_attn_lang.projk", None, "linear", ("E", "E")),
    ("cross_attn_lang.projv", None, "linear", ("E", "E")),
    ("cross_attn_lang.proj", None, "linear", ("E", "E")),
    ("norm3", None, "norm", ("E",)),
)
_TOP = (
    ("cls_token", _ENC + "cls_token", "tensor", (1, 1, "D")),
    ("patch_embed.proj", _ENC + "patch_embed.proj", "conv", ("D", 3, "P", "P")),
    ("norm", _ENC + "norm", "norm", ("D",)),
    ("decoder_embed", _DEC + "embed", "linear", ("E", "D")),
    ("mask_token", _DEC + "mask_token", "tensor", (1, 1, "E")),
    ("decoder_norm", _DEC + "norm", "norm", ("E",)),
    ("decoder_pred", _HEAD + "proj", "linear", ("O", "E")),
)


def _sizes(c: LavaManConfig) -> dict[str, int]:
    gh, gw = c.grid
    return {"D": c.width, "3D": 3 * c.width, "M": int(c.width * c.mlp_ratio), "T": c.text_dim,
            "E": c.decoder_width, "3E": 3 * c.decoder_width, "F": int(c.decoder_width * c.mlp_ratio),
            "P": c.patch_size, "O": c.patch_size ** 2 * 3, "N1": gh * gw + 1}


def _expand(rows, ref_prefix: str, our_prefix: str, sizes: dict[str, int], unused: frozenset = frozenset()):
    """Table rows → ``{reference key: ReferenceEntry}``."""
    out = {}
    for ref, ours, kind, dims in rows:
        shape = tuple(sizes[d] if isinstance(d, str) else d for d in dims)
        part = (0, 1)
        if ours is not None and "#" in ours:
            ours, index = ours.split("#")
            part = (int(index), 2)
        tensors = {"linear": (("weight", shape), ("bias", shape[:1])), "conv": (("weight", shape), ("bias", shape[:1])),
                   "norm": (("weight", shape), ("bias", shape)), "tensor": (("", shape),)}[kind]
        for suffix, s in tensors:
            key = f"{ref}.{suffix}" if suffix else ref
            if ours is None or ref in unused:
                out[ref_prefix + key] = ReferenceEntry(s, "unused")
            else:
                our_key = f"{ours}.{suffix}" if suffix else ours
                out[ref_prefix + key] = ReferenceEntry(s, "param", our_prefix + our_key, part)
    return out


def reference_manifest(config: LavaManConfig) -> dict[str, ReferenceEntry]:
    """Every key of the reference ``mae_fuse`` state dict (``clip_text.*`` excluded) for the sizes of
    ``config`` (the ``ref`` preset: 6 + 6 blocks at 768, text 512, decoder 4 × 512), with shape and
    role. ``config.text_dim`` must be set (it is once a model is built)."""
    s = _sizes(config)
    m = _expand(_TOP, "", "", s)
    m["pos_embed"] = ReferenceEntry((1, s["N1"], s["D"]), "fixed")
    m["decoder_pos_embed"] = ReferenceEntry((1, s["N1"], s["E"]), "fixed")
    for i in range(config.depth):
        m.update(_expand(_ENCODER_BLOCK, f"blocks.{i}.", f"{_ENC}blocks.{i}.", s))
    for i in range(config.fusion_depth):
        last = frozenset(_TEXT_UPDATE) if i == config.fusion_depth - 1 else frozenset()
        m.update(_expand(_FUSION_BLOCK, f"fuse_blocks.{i}.", f"{_FUSE}{i}.", s, unused=last))
    for i in range(config.decoder_depth):
        m.update(_expand(_DECODER_BLOCK, f"decoder_blocks.{i}.", f"{_DEC}blocks.{i}.", s))
    return m


@dataclass
class ReferenceReport:
    """What :func:`load_reference_checkpoint` did with each reference key."""

    loaded: list[str] = field(default_factory=list)  # copied into the model
    unused: list[str] = field(default_factory=list)  # parameters the reference never uses: dropped
    fixed: list[str] = field(default_factory=list)  # sin-cos tables: checked equal to ours, not loaded
    text_tower: list[str] = field(default_factory=list)  # clip_text.*: skipped (the tower loads itself)

    def __str__(self) -> str:
        return (f"loaded {len(self.loaded)} tensors; dropped {len(self.unused)} never-used tensors "
                f"({', '.join(self.unused[:3])}{', ...' if len(self.unused) > 3 else ''}); checked "
                f"{len(self.fixed)} fixed tables; skipped {len(self.text_tower)} text-tower tensors")


def read_reference_state(path: str | os.PathLike, trusted: bool = False) -> dict[str, torch.Tensor]:
    """The reference state dict in ``path`` (``.pth``/``.pt`` from ``torch.save``, or
    ``.safetensors``), unwrapped from a ``"model"`` key and from a ``module.`` (DataParallel) prefix.
    ``torch.load`` runs with ``weights_only=True`` (``argparse.Namespace`` allowed, as the reference
    saves its ``args``); ``trusted=True`` lifts that for files you trust."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"reference checkpoint {str(path)!r} does not exist")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file

        raw = load_file(str(path))
    else:
        try:
            with torch.serialization.safe_globals([argparse.Namespace]):
                raw = torch.load(path, map_location="cpu", weights_only=not trusted)
        except Exception as e:  # UnpicklingError for objects outside the allow-list, or a corrupt file
            raise ValueError(f"could not read reference checkpoint {str(path)!r}: {e}. If the file is "
                             "trusted and holds other Python objects, pass trusted=True") from e
    state = raw.get("model", raw) if isinstance(raw, dict) else raw
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise ValueError(f"reference checkpoint {str(path)!r} holds no state dict (expected tensors, "
                         f"optionally under a 'model' key; got {type(state).__name__})")
    if state and all(k.startswith("module.") for k in state):
        state = {k[len("module."):]: v for k, v in state.items()}
    return state


def _fixed_table(config: LavaManConfig, dim: int) -> torch.Tensor:
    """Our sin-cos table in the reference layout: ``[1, 1+N, dim]``, a zero row for the cls token."""
    table = sincos_pos_embed(dim, config.grid, config.grid, config.pos_col_first)
    return torch.cat([table.new_zeros(1, dim), table])[None]


def _listing(keys: list[str], n: int = 8) -> str:
    return ", ".join(keys[:n]) + (f", ... ({len(keys)} in all)" if len(keys) > n else "")


def verify_text_tower(model: LavaMan, state: dict[str, torch.Tensor]) -> None:
    """Compare the checkpoint's text-tower tensors (``clip_text.*``) with the tower ``model``'s text
    encoder loaded (its ``tower``, a ``CLIPTextModel``); ``ValueError`` naming the first tensor that is
    absent from the tower, has another shape or other values, or when the encoder has no tower."""
    names = [k for k in state if k.startswith(TEXT_TOWER_PREFIX)]
    if not names:
        return
    text = model.module[0]
    tower = getattr(text, "tower", None)
    if tower is None:
        raise ValueError(f"the checkpoint holds {len(names)} text-tower tensors ({names[0]}, ...) but the model's text "
                         f"encoder {getattr(text, 'spec', type(text).__name__)!r} has no tower to compare them with; "
                         "load CLIP text (text_encoder='clip:<dir>') or pass check_text_tower=False")
    mine = {**dict(tower.named_buffers()), **tower.state_dict()}
    for key in names:
        sub = key[len(TEXT_TOWER_PREFIX):]
        if sub not in mine:
            raise ValueError(f"text tower: {key} has no counterpart in the loaded {type(tower).__name__}")
        a, b = mine[sub], state[key]
        if tuple(a.shape) != tuple(b.shape):
            raise ValueError(f"text tower: {key} {tuple(b.shape)} differs in shape from the loaded tower's {tuple(a.shape)}")
        if not torch.allclose(a.float(), b.float(), rtol=1e-5, atol=1e-6):
            diff = float((a.float() - b.float()).abs().max())
            raise ValueError(f"text tower: {key} differs from the loaded tower (max |difference| {diff:.3g}): the "
                             "checkpoint was trained with other text weights than the ones loaded")


def load_reference_state(model: LavaMan, state: dict[str, torch.Tensor],
                         check_text_tower: bool = True) -> ReferenceReport:
    """Copies a reference ``mae_fuse`` state dict into ``model`` (built with the ``ref`` preset) in
    place. Raises ``ValueError`` naming every key that has no place in the manifest, every shape
    that differs, every manifest key the state dict lacks and every parameter of ``model`` left
    unset; and, unless ``check_text_tower=False``, the first text-tower tensor that differs from the
    tower the model loaded (:func:`verify_text_tower`)."""
    manifest = reference_manifest(model.config)
    report = ReferenceReport()
    unknown, shapes = [], []
    for key, value in state.items():
        if key.startswith(TEXT_TOWER_PREFIX):
            report.text_tower.append(key)
        elif key not in manifest:
            unknown.append(key)
        elif tuple(value.shape) != manifest[key].shape:
            shapes.append(f"{key} {tuple(value.shape)} (expected {manifest[key].shape})")
    missing = [k for k in manifest if k not in state]
    if unknown or shapes or missing:
        problems = [f"{label}: {_listing(keys)}" for label, keys in
                    (("unknown keys", unknown), ("shape mismatches", shapes), ("missing keys", missing)) if keys]
        raise ValueError("not a checkpoint of the reference mae_fuse model for this configuration "
                         f"(width {model.config.width}, text {model.config.text_dim}, image {model.config.image_size}): "
                         + "; ".join(problems))
    ours = {k: v for k, v in model.state_dict().items() if not k.startswith("module.0.")}
    new, filled, expected = {}, {}, {}
    for key, entry in manifest.items():
        if entry.role == "unused":
            report.unused.append(key)
        elif entry.role == "fixed":
            table = _fixed_table(model.config, entry.shape[-1])
            if not torch.allclose(state[key].float(), table, atol=1e-5):
                raise ValueError(f"{key} differs from this model's sin-cos table for image size "
                                 f"{model.config.image_size}: build the model with the checkpoint's image size")
            report.fixed.append(key)
        else:
            if entry.ours not in ours:
                raise ValueError(f"{key} maps to {entry.ours}, which this model does not have: build it with preset 'ref'")
            target = new.setdefault(entry.ours, torch.empty_like(ours[entry.ours]))
            index, count = entry.part
            n = target.shape[0] // count
            if n != entry.shape[0] or target.shape[1:] != state[key].shape[1:]:
                raise ValueError(f"{key} {tuple(state[key].shape)} does not fit {entry.ours} {tuple(target.shape)}")
            target[index * n:(index + 1) * n] = state[key]
            filled[entry.ours] = filled.get(entry.ours, 0) + 1
            expected[entry.ours] = count
            report.loaded.append(key)
    unset = [k for k in ours if k not in filled or filled[k] != expected[k]]
    if unset:
        raise ValueError(f"the checkpoint leaves these parameters of the model unset: {_listing(unset)}")
    if check_text_tower:
        verify_text_tower(model, state)
    model.load_state_dict(new, strict=False)
    return report


def load_reference_checkpoint(path: str | os.PathLike, model: LavaMan | None = None,
                              text_encoder: str | TextEncoder = "clip", image_size: tuple[int, int] = (224, 224),
                              trusted: bool = False, check_text_tower: bool = True) -> tuple[LavaMan, ReferenceReport]:
    """A checkpoint written by the reference code → ``(model, report)``.

    ``model``: a model built with the ``ref`` preset to load into; by default one is built with
    ``make_lavaman("ref", text_encoder, image_size)`` (the reference pre-trains at 224×224 with CLIP
    ViT-B/32 text). See :func:`load_reference_state` for the checks and :class:`ReferenceReport`;
    ``check_text_tower=False`` skips comparing the checkpoint's ``clip_text.*`` tensors with the
    loaded tower."""
    state = read_reference_state(path, trusted)
    if model is None:
        model = make_lavaman("ref", text_encoder=text_encoder, image_size=image_size)
    return model, load_reference_state(model, state, check_text_tower)

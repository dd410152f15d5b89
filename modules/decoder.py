"""Goal decoders. Both build the goal stream from the encoded visible goal tokens projected to the
decoder width, a learned mask token at hidden positions, plus the decoder's sin-cos position
embedding, and let the goal stream query the fused start tokens. Two block types
(``LavaManConfig.decoder_block``):

* ``"goal"`` (:class:`GoalDecoder`, CroCo style, the ``tiny``/``small`` presets): the goal tokens are
  the queries and the residual stream. Each block: self-attention over the goal stream,
  cross-attention to the fused start tokens (projected, plus position), MLP; all pre-norm residual on
  the goal stream. The start stream is memory only: it is neither shuffled nor updated.
* ``"start"`` (:class:`StartStreamDecoder`, the reference code's decoder, the ``ref`` and ``b16``
  presets): the **start** stream is the residual stream. Each block: self-attention over the start
  stream; the layer-normed goal stream queries the layer-normed start stream and the result is added
  to the start stream; MLP. The goal stream is only layer-normed from block to block; the prediction
  is read from the start stream. One linear embeds both streams.

  ``shuffle_start=True`` (the ``ref`` preset) reproduces a property of the reference code: its
  encoder returns the start image's tokens in a random order (MAE's masking shuffle, run with ratio
  0) that is never restored, so start row i carries the fused token of a random patch while it
  receives the position embedding, the goal query and the prediction of patch i. A fresh random
  permutation per sample is drawn on every call (training and inference).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from lavaman_rl import keys
from .vit import CrossAttention, Mlp, PosEmbed, SelfAttention, grid_of


class DecoderBlock(nn.Module):
    def __init__(self, dim: int, heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = SelfAttention(dim, heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.norm_mem = nn.LayerNorm(dim, eps=1e-6)
        self.cross = CrossAttention(dim, heads)
        self.norm3 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, mlp_ratio)

    def forward(self, x: torch.Tensor, mem: torch.Tensor, mem_valid: torch.Tensor | None) -> torch.Tensor:
        x = x + self.attn(self.norm1(x))
        x = x + self.cross(self.norm2(x), self.norm_mem(mem), mem_valid)
        return x + self.mlp(self.norm3(x))


class GoalDecoder(TensorDictModuleBase):
    """Reads ``GOAL_TOKENS [B,N,D]``, ``GOAL_HIDDEN [B,N]``, ``FUSED [B,N,D]`` (optional
    ``START_HIDDEN``; with ``text_memory`` also ``TEXT_TOKENS``/``TEXT_VALID``, appended to the
    cross-attention memory — the "w/o fusion" ablation). Writes ``DECODED [B,N,Dd]``."""

    in_keys = [keys.OBS_IMAGE, keys.GOAL_TOKENS, keys.GOAL_HIDDEN, keys.FUSED, keys.START_HIDDEN, keys.TEXT_TOKENS, keys.TEXT_VALID]
    out_keys = [keys.DECODED]

    def __init__(self, enc_dim: int, dim: int, depth: int, heads: int, patch: int, mlp_ratio: float = 4.0,
                 base_grid: tuple[int, int] = (14, 14), text_dim: int | None = None, col_first: bool = False):
        super().__init__()
        self.patch = patch
        self.goal_embed = nn.Linear(enc_dim, dim)
        self.mem_embed = nn.Linear(enc_dim, dim)
        self.text_embed = nn.Linear(text_dim, dim) if text_dim else None
        self.mask_token = nn.Parameter(torch.zeros(1, 1, dim))
        nn.init.normal_(self.mask_token, std=0.02)
        self.pos = PosEmbed(dim, base_grid, col_first)
        self.blocks = nn.ModuleList(DecoderBlock(dim, heads, mlp_ratio) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        fused = td.get(keys.FUSED)
        hidden = td.get(keys.GOAL_HIDDEN)
        gh, gw = grid_of(td.get(keys.OBS_IMAGE), self.patch, "OBS_IMAGE")
        goal = self.goal_embed(td.get(keys.GOAL_TOKENS))
        pos = self.pos((gh, gw), goal).to(goal.dtype)
        x = torch.where(hidden[..., None], self.mask_token.to(goal.dtype), goal) + pos
        mem = self.mem_embed(fused)
        mem = mem + pos.to(mem.dtype)
        start_mask = td.get(keys.START_HIDDEN, None)
        valid = None if start_mask is None else ~start_mask
        if self.text_embed is not None:
            txt = self.text_embed(td.get(keys.TEXT_TOKENS))
            txt_valid = td.get(keys.TEXT_VALID)
            mem = torch.cat([mem, txt.to(mem.dtype)], dim=1)
            start_valid = valid if valid is not None else torch.ones(hidden.shape, dtype=torch.bool, device=hidden.device)
            valid = torch.cat([start_valid, txt_valid], dim=1)
        for blk in self.blocks:
            x = blk(x, mem, valid)
        td.set(keys.DECODED, self.norm(x))
        return td


class StartStreamBlock(nn.Module):
    """Reference decoder block: ``start [B, M, Dd]``, ``goal [B, M, Dd]`` → ``(start, goal)``, M the
    same for both streams (patches, plus the cls token where present).

    ``start += SA(LN start)``; ``goal = LN goal``; ``start += CA(queries goal, keys/values LN start)``
    (row i of the update is goal query i's answer, added to start row i); with ``text``:
    ``start += CA(LN start, text)`` (the "w/o fusion" ablation); ``start += MLP(LN start)``.
    """

    def __init__(self, dim: int, heads: int, mlp_ratio: float = 4.0, text: bool = False):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = SelfAttention(dim, heads)
        self.norm_goal = nn.LayerNorm(dim, eps=1e-6)
        self.norm_start = nn.LayerNorm(dim, eps=1e-6)
        self.cross = CrossAttention(dim, heads)
        if text:
            self.norm_text = nn.LayerNorm(dim, eps=1e-6)
            self.cross_text = CrossAttention(dim, heads)
        self.norm_mlp = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, mlp_ratio)

    def forward(self, start: torch.Tensor, goal: torch.Tensor, start_valid: torch.Tensor | None = None,
                text: torch.Tensor | None = None, text_valid: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, torch.Tensor]:
        start = start + self.attn(self.norm1(start), start_valid)
        goal = self.norm_goal(goal)
        start = start + self.cross(goal, self.norm_start(start), start_valid)
        if text is not None:
            start = start + self.cross_text(self.norm_text(start), text, text_valid)
        start = start + self.mlp(self.norm_mlp(start))
        return start, goal


class StartStreamDecoder(TensorDictModuleBase):
    """The reference code's decoder. Reads ``GOAL_TOKENS [B,N,D]``, ``GOAL_HIDDEN [B,N]``, ``FUSED
    [B,N,D]`` (optional ``START_HIDDEN``; with ``with_cls`` also ``FUSED_CLS``/``GOAL_CLS [B,1,D]``, which
    run in front of the patches with a zero position; with ``text_dim`` also ``TEXT_TOKENS``/
    ``TEXT_VALID``, projected to ``Dd`` and attended by the start stream — the "w/o fusion"
    ablation). Writes ``DECODED [B,N,Dd]``: the layer-normed start stream, without the cls row.
    ``shuffle_start``: the start tokens enter in a random order per sample (see the module docstring),
    drawn from ``generator`` when set."""

    in_keys = [keys.OBS_IMAGE, keys.GOAL_TOKENS, keys.GOAL_HIDDEN, keys.FUSED, keys.START_HIDDEN, keys.TEXT_TOKENS, keys.TEXT_VALID]
    out_keys = [keys.DECODED]

    def __init__(self, enc_dim: int, dim: int, depth: int, heads: int, patch: int, mlp_ratio: float = 4.0,
                 base_grid: tuple[int, int] = (14, 14), text_dim: int | None = None, with_cls: bool = False,
                 col_first: bool = False, shuffle_start: bool = False):
        super().__init__()
        self.patch, self.with_cls, self.shuffle_start = patch, with_cls, shuffle_start
        self.generator: torch.Generator | None = None
        self.embed = nn.Linear(enc_dim, dim)  # shared by both streams
        self.text_embed = nn.Linear(text_dim, dim) if text_dim else None
        self.mask_token = nn.Parameter(torch.zeros(1, 1, dim))
        nn.init.normal_(self.mask_token, std=0.02)
        self.pos = PosEmbed(dim, base_grid, col_first)
        self.blocks = nn.ModuleList(StartStreamBlock(dim, heads, mlp_ratio, text=bool(text_dim)) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        if with_cls:
            self.in_keys = [*self.in_keys, keys.FUSED_CLS, keys.GOAL_CLS]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        hidden = td.get(keys.GOAL_HIDDEN)
        grid = grid_of(td.get(keys.OBS_IMAGE), self.patch, "OBS_IMAGE")
        goal = self.embed(td.get(keys.GOAL_TOKENS))
        pos = self.pos(grid, goal).to(goal.dtype)
        goal = torch.where(hidden[..., None], self.mask_token.to(goal.dtype), goal) + pos
        start = self.embed(td.get(keys.FUSED))
        start_mask = td.get(keys.START_HIDDEN, None)
        valid = None if start_mask is None else ~start_mask
        if self.shuffle_start:
            order = torch.rand(hidden.shape, generator=self.generator, device=hidden.device).argsort(1)
            start = start.gather(1, order[..., None].expand_as(start))
            valid = None if valid is None else valid.gather(1, order)
        start = start + pos
        if self.with_cls:  # cls rows first, position zero
            start = torch.cat([self.embed(td.get(keys.FUSED_CLS)), start], 1)
            goal = torch.cat([self.embed(td.get(keys.GOAL_CLS)), goal], 1)
            if valid is not None:
                valid = torch.cat([valid.new_ones(valid.shape[0], 1), valid], 1)
        txt = txt_valid = None
        if self.text_embed is not None:
            txt, txt_valid = self.text_embed(td.get(keys.TEXT_TOKENS)), td.get(keys.TEXT_VALID)
        for blk in self.blocks:
            start, goal = blk(start, goal, valid, txt, txt_valid)
        out = self.norm(start)
        td.set(keys.DECODED, out[:, 1:] if self.with_cls else out)
        return td

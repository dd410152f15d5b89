"""Goal decoder (CroCo style): the goal tokens are the queries and the residual stream.

Goal stream = encoded visible goal tokens projected to the decoder width, a learned mask token at
hidden positions, plus the decoder's sin-cos position embedding. Each block: self-attention over the
goal stream, cross-attention to the fused start tokens (projected, plus position), MLP; all pre-norm
residual on the goal stream. The start stream is memory only: it is neither shuffled nor updated.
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
    """Reads ``GOAL_TOKENS [B,N,D]``, ``GOAL_MASK [B,N]``, ``FUSED [B,N,D]`` (optional
    ``START_MASK``; with ``text_memory`` also ``TEXT_TOKENS``/``TEXT_MASK``, appended to the
    cross-attention memory — the "w/o fusion" ablation). Writes ``DECODED [B,N,Dd]``."""

    in_keys = [keys.OBS_IMAGE, keys.GOAL_TOKENS, keys.GOAL_MASK, keys.FUSED, keys.START_MASK, keys.TEXT_TOKENS, keys.TEXT_MASK]
    out_keys = [keys.DECODED]

    def __init__(self, enc_dim: int, dim: int, depth: int, heads: int, patch: int, mlp_ratio: float = 4.0,
                 base_grid: tuple[int, int] = (14, 14), text_dim: int | None = None):
        super().__init__()
        self.patch = patch
        self.goal_embed = nn.Linear(enc_dim, dim)
        self.mem_embed = nn.Linear(enc_dim, dim)
        self.text_embed = nn.Linear(text_dim, dim) if text_dim else None
        self.mask_token = nn.Parameter(torch.zeros(1, 1, dim))
        nn.init.normal_(self.mask_token, std=0.02)
        self.pos = PosEmbed(dim, base_grid)
        self.blocks = nn.ModuleList(DecoderBlock(dim, heads, mlp_ratio) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        fused = td.get(keys.FUSED)
        hidden = td.get(keys.GOAL_MASK)
        gh, gw = grid_of(td.get(keys.OBS_IMAGE), self.patch, "OBS_IMAGE")
        goal = self.goal_embed(td.get(keys.GOAL_TOKENS))
        pos = self.pos((gh, gw), goal).to(goal.dtype)
        x = torch.where(hidden[..., None], self.mask_token.to(goal.dtype), goal) + pos
        mem = self.mem_embed(fused)
        mem = mem + pos.to(mem.dtype)
        start_mask = td.get(keys.START_MASK, None)
        valid = None if start_mask is None else ~start_mask
        if self.text_embed is not None:
            txt = self.text_embed(td.get(keys.TEXT_TOKENS))
            txt_valid = td.get(keys.TEXT_MASK)
            mem = torch.cat([mem, txt.to(mem.dtype)], dim=1)
            start_valid = valid if valid is not None else torch.ones(hidden.shape, dtype=torch.bool, device=hidden.device)
            valid = torch.cat([start_valid, txt_valid], dim=1)
        for blk in self.blocks:
            x = blk(x, mem, valid)
        td.set(keys.DECODED, self.norm(x))
        return td

"""ViT parts: patch embedding, 2D sin-cos position embedding, pre-norm transformer blocks and the
Siamese encoder that encodes the start image and the visible goal patches with shared weights.

With ``cls_token=True`` (the ``ref`` and ``b16`` presets) a learned cls token, with a zero position
embedding, is encoded in front of the (visible) patches of each image, as in MAE.

Attention runs through ``torch.nn.functional.scaled_dot_product_attention``.
"""

from __future__ import annotations


import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from lavaman_rl import keys
from .pixels import check_image, normalize


def _sincos_1d(dim: int, pos: torch.Tensor) -> torch.Tensor:
    """``pos [M]`` (float) → ``[M, dim]`` (sin half, cos half), MAE convention."""
    omega = torch.arange(dim // 2, dtype=torch.float64, device=pos.device) / (dim / 2.0)
    omega = 1.0 / 10000**omega
    out = pos.double()[:, None] * omega[None]
    return torch.cat([out.sin(), out.cos()], dim=1)


def sincos_pos_embed(dim: int, grid: tuple[int, int], base_grid: tuple[int, int] | None = None,
                     col_first: bool = False) -> torch.Tensor:
    """2D sin-cos position embedding ``[gh*gw, dim]`` (row-major patches).

    With ``base_grid`` different from ``grid``, positions are the base grid's coordinates sampled at
    the new patch centres (the embedding is interpolated, so a model built for 224×224 sees the same
    position range at 320×160). Half the channels encode the row, half the column: the row first, or
    the column first with ``col_first=True`` (the channel order of MAE's and the reference code's
    table).
    """
    if dim % 4:
        raise ValueError(f"embedding width must be divisible by 4 for 2D sin-cos, got {dim}")
    gh, gw = grid
    bh, bw = base_grid or grid
    rows = (torch.arange(gh, dtype=torch.float64) + 0.5) * (bh / gh) - 0.5
    cols = (torch.arange(gw, dtype=torch.float64) + 0.5) * (bw / gw) - 0.5
    r, c = torch.meshgrid(rows, cols, indexing="ij")
    halves = [_sincos_1d(dim // 2, r.reshape(-1)), _sincos_1d(dim // 2, c.reshape(-1))]
    emb = torch.cat(halves[::-1] if col_first else halves, dim=1)
    return emb.float()


class PosEmbed(nn.Module):
    """Cached fixed sin-cos embedding for any grid (no parameters, nothing in the state dict)."""

    def __init__(self, dim: int, base_grid: tuple[int, int], col_first: bool = False):
        super().__init__()
        self.dim, self.base_grid, self.col_first = dim, tuple(base_grid), col_first
        self._cache: dict = {}

    def forward(self, grid: tuple[int, int], ref: torch.Tensor) -> torch.Tensor:
        """→ ``[1, gh*gw, dim]`` on ``ref``'s device."""
        key = (tuple(grid), ref.device)
        if key not in self._cache:
            self._cache[key] = sincos_pos_embed(self.dim, grid, self.base_grid, self.col_first).to(ref.device)[None]
        return self._cache[key]


def grid_of(img: torch.Tensor, patch: int, name: str = "image") -> tuple[int, int]:
    """Patch grid ``(H // p, W // p)`` of ``img [B, C, H, W]``; H and W must be divisible by ``p``."""
    h, w = img.shape[-2:]
    if h % patch or w % patch:
        raise ValueError(f"{name} size {h}x{w} must be divisible by the patch size {patch}")
    return h // patch, w // patch


class PatchEmbed(nn.Module):
    """Non-overlapping ``p×p`` patches → ``[B, N, D]`` (row-major)."""

    def __init__(self, patch: int, dim: int, in_chans: int = 3):
        super().__init__()
        self.patch = patch
        self.proj = nn.Conv2d(in_chans, dim, kernel_size=patch, stride=patch)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


def attend(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, heads: int, key_valid: torch.Tensor | None,
           dropout_p: float = 0.0) -> torch.Tensor:
    """Multi-head SDPA. ``q [B, Lq, D]``, ``k, v [B, Lk, D]``, ``key_valid`` bool ``[B, Lk]`` (True =
    attend) or None → ``[B, Lq, D]``. ``dropout_p``: dropout on the attention probabilities."""
    b, lq, d = q.shape
    lk = k.shape[1]
    q = q.view(b, lq, heads, d // heads).transpose(1, 2)
    k = k.view(b, lk, heads, d // heads).transpose(1, 2)
    v = v.view(b, lk, heads, d // heads).transpose(1, 2)
    mask = None if key_valid is None else key_valid[:, None, None, :]
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=dropout_p)
    return out.transpose(1, 2).reshape(b, lq, d)


class SelfAttention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        if dim % heads:
            raise ValueError(f"width {dim} must be divisible by heads {heads}")
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, key_valid: torch.Tensor | None = None) -> torch.Tensor:
        q, k, v = self.qkv(x).chunk(3, dim=-1)
        return self.proj(attend(q, k, v, self.heads, key_valid))


class CrossAttention(nn.Module):
    """Queries ``x [B, Lq, D]`` attend to ``mem [B, Lk, D]``."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        if dim % heads:
            raise ValueError(f"width {dim} must be divisible by heads {heads}")
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, mem: torch.Tensor, key_valid: torch.Tensor | None = None) -> torch.Tensor:
        k, v = self.kv(mem).chunk(2, dim=-1)
        return self.proj(attend(self.q(x), k, v, self.heads, key_valid))


class Mlp(nn.Sequential):
    def __init__(self, dim: int, ratio: float):
        hidden = int(dim * ratio)
        super().__init__(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))


class Block(nn.Module):
    """Pre-norm transformer block: ``x + SA(LN x)``, ``x + MLP(LN x)``."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = SelfAttention(dim, heads)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, mlp_ratio)

    def forward(self, x: torch.Tensor, key_valid: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.attn(self.norm1(x), key_valid)
        return x + self.mlp(self.norm2(x))


def gather_visible(x: torch.Tensor, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Keep the visible rows of ``x [B, N, D]`` in their original order → ``[B, V, D]`` (V = most
    visible in a row) and a validity mask ``[B, V]`` (None when every row has V visible)."""
    keep = ~hidden
    counts = keep.sum(1)
    v = int(counts.max())
    idx = torch.argsort(hidden.to(torch.int8), dim=1, stable=True)[:, :v]
    xv = x.gather(1, idx[..., None].expand(-1, -1, x.shape[-1]))
    valid = None if bool((counts == v).all()) else torch.arange(v, device=x.device)[None] < counts[:, None]
    return xv, valid


def scatter_visible(xv: torch.Tensor, hidden: torch.Tensor, valid: torch.Tensor | None) -> torch.Tensor:
    """Inverse of :func:`gather_visible`: ``[B, V, D]`` → ``[B, N, D]`` with zeros at hidden rows."""
    b, n = hidden.shape
    vals = xv.reshape(-1, xv.shape[-1]) if valid is None else xv[valid]
    out = xv.new_zeros(b, n, xv.shape[-1])
    return out.index_put((~hidden,), vals)


class ViTEncoder(nn.Module):
    """Patch embedding + sin-cos position + ``depth`` blocks + final LayerNorm.

    ``forward(img, hidden=None)``: ``img`` normalised float ``[B, 3, H, W]``; ``hidden`` bool ``[B, N]``
    (True = not encoded). Returns ``[B, N, D]``; hidden rows are zero. With ``cls_token``: ``[B, 1+N,
    D]``, row 0 the encoded cls token (encoded alone when every patch is hidden).
    """

    def __init__(self, patch: int, dim: int, depth: int, heads: int, mlp_ratio: float, base_grid: tuple[int, int],
                 cls_token: bool = False, col_first: bool = False):
        super().__init__()
        self.patch = patch
        self.patch_embed = PatchEmbed(patch, dim)
        self.pos = PosEmbed(dim, base_grid, col_first)
        self.blocks = nn.ModuleList(Block(dim, heads, mlp_ratio) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6)
        self.cls_token = None
        if cls_token:
            self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
            nn.init.normal_(self.cls_token, std=0.02)

    def embed(self, img: torch.Tensor) -> torch.Tensor:
        grid = grid_of(img, self.patch)
        x = self.patch_embed(img)
        return x + self.pos(grid, x).to(x.dtype)

    def encode_tokens(self, x: torch.Tensor, key_valid: torch.Tensor | None = None) -> torch.Tensor:
        for blk in self.blocks:
            x = blk(x, key_valid)
        return self.norm(x)

    def forward(self, img: torch.Tensor, hidden: torch.Tensor | None = None) -> torch.Tensor:
        if self.cls_token is not None:
            return self._forward_cls(self.embed(img), hidden)
        x = self.embed(img)
        if hidden is None or not bool(hidden.any()):
            return self.encode_tokens(x)
        if bool(hidden.all()):
            return x.new_zeros(x.shape)
        xv, valid = gather_visible(x, hidden)
        return scatter_visible(self.encode_tokens(xv, valid), hidden, valid)

    def _forward_cls(self, x: torch.Tensor, hidden: torch.Tensor | None) -> torch.Tensor:
        """``x [B, N, D]`` embedded patches → ``[B, 1+N, D]``: cls + visible patches encoded together."""
        b, n, d = x.shape
        cls = self.cls_token.to(x.dtype).expand(b, -1, -1)
        if hidden is None or not bool(hidden.any()):
            return self.encode_tokens(torch.cat([cls, x], 1))
        if bool(hidden.all()):  # the cls token alone
            return torch.cat([self.encode_tokens(cls), x.new_zeros(b, n, d)], 1)
        xv, valid = gather_visible(x, hidden)
        cls_valid = None if valid is None else torch.cat([valid.new_ones(b, 1), valid], 1)
        out = self.encode_tokens(torch.cat([cls, xv], 1), cls_valid)
        return torch.cat([out[:, :1], scatter_visible(out[:, 1:], hidden, valid)], 1)


class SiameseViT(TensorDictModuleBase):
    """Encodes the start image (all patches, or the visible ones when ``START_HIDDEN`` is present) and
    the visible goal patches with one shared :class:`ViTEncoder`.

    Reads ``OBS_IMAGE`` uint8 ``[B,3,H,W]``, optional ``GOAL_IMAGE`` and ``GOAL_HIDDEN [B,N]``, optional
    ``START_HIDDEN``. Writes ``START_TOKENS [B,N,D]`` and ``GOAL_TOKENS [B,N,D]`` (zero at hidden rows;
    zero everywhere without a goal image). With ``cls_token`` also ``START_CLS [B,1,D]`` and
    ``GOAL_CLS [B,1,D]`` (without visible goal patches: the cls token encoded alone).
    """

    in_keys = [keys.OBS_IMAGE, keys.GOAL_IMAGE, keys.GOAL_HIDDEN, keys.START_HIDDEN]
    out_keys = [keys.START_TOKENS, keys.GOAL_TOKENS]

    def __init__(self, patch: int, dim: int, depth: int, heads: int, mlp_ratio: float = 4.0,
                 base_grid: tuple[int, int] = (14, 14), pixel_norm: str = "imagenet", cls_token: bool = False,
                 col_first: bool = False):
        super().__init__()
        self.vit = ViTEncoder(patch, dim, depth, heads, mlp_ratio, base_grid, cls_token, col_first)
        self.pixel_norm = pixel_norm
        if cls_token:
            self.out_keys = [*self.out_keys, keys.START_CLS, keys.GOAL_CLS]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        start = td.get(keys.OBS_IMAGE)
        check_image(start, "observation image OBS_IMAGE")
        grid = grid_of(start, self.vit.patch, "OBS_IMAGE")
        start_tokens = self.vit(normalize(start, self.pixel_norm), td.get(keys.START_HIDDEN, None))
        goal_mask = td.get(keys.GOAL_HIDDEN, None)
        goal = td.get(keys.GOAL_IMAGE, None)
        has_cls = self.vit.cls_token is not None
        if goal is None or goal_mask is None or bool(goal_mask.all()):
            goal_tokens = start_tokens.new_zeros(start_tokens.shape)
            if has_cls:  # no visible goal patch: the cls token is encoded alone
                goal_tokens[:, :1] = self.vit.encode_tokens(self.vit.cls_token.expand(start.shape[0], -1, -1))
        else:
            check_image(goal, "goal image GOAL_IMAGE")
            if goal.shape != start.shape:
                raise ValueError(f"GOAL_IMAGE shape {tuple(goal.shape)} must equal OBS_IMAGE shape {tuple(start.shape)}")
            if goal_mask.shape != (start.shape[0], grid[0] * grid[1]):
                raise ValueError(f"GOAL_HIDDEN must be bool [B, N] = {[start.shape[0], grid[0] * grid[1]]}, got {list(goal_mask.shape)}")
            goal_tokens = self.vit(normalize(goal, self.pixel_norm), goal_mask)
        if has_cls:  # row 0 of both streams is the cls token
            td.set(keys.START_CLS, start_tokens[:, :1])
            td.set(keys.GOAL_CLS, goal_tokens[:, :1])
            start_tokens, goal_tokens = start_tokens[:, 1:], goal_tokens[:, 1:]
        td.set(keys.START_TOKENS, start_tokens)
        td.set(keys.GOAL_TOKENS, goal_tokens)
        return td

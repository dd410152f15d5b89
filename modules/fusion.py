"""GLIP-style bi-directional image↔text fusion on the start tokens (paper Sec. 3.1, "Visual-textual
fusion"). Two block types (``LavaManConfig.fusion_block``):

* ``"cross"`` (:class:`Fusion`, the ``tiny``/``small`` presets): text projected to ``D``; each block
  lets the image tokens attend to the text and the text tokens attend to the image, as two separate
  pre-norm residual cross-attentions followed by a residual MLP per stream. Text padding is excluded
  with key-padding masks, so padding never changes the image tokens.
* ``"biattn"`` (:class:`BiAttentionFusion`, the ``ref`` and ``b16`` presets): GLIP's
  bi-directional attention block as the reference code uses it — one attention map shared by both
  directions, layer-scale γ, the update added onto the layer-normed input, text kept at its own width.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from lavaman_rl import keys
from .vit import CrossAttention, Mlp, attend


class BiFusionBlock(nn.Module):
    """``img [B, N, D]``, ``txt [B, L, D]`` → updated ``(img, txt)``. Both directions read the block's
    input states (simultaneous update), then each stream gets its MLP (``mlp_ratio=0``: none)."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm_img = nn.LayerNorm(dim, eps=1e-6)
        self.norm_txt = nn.LayerNorm(dim, eps=1e-6)
        self.img_from_txt = CrossAttention(dim, heads)
        self.txt_from_img = CrossAttention(dim, heads)
        self.has_mlp = mlp_ratio > 0  # 0: attention-only blocks (the reference's GLIP-like BiAttention size)
        if self.has_mlp:
            self.norm_img2 = nn.LayerNorm(dim, eps=1e-6)
            self.norm_txt2 = nn.LayerNorm(dim, eps=1e-6)
            self.mlp_img = Mlp(dim, mlp_ratio)
            self.mlp_txt = Mlp(dim, mlp_ratio)

    def forward(self, img: torch.Tensor, txt: torch.Tensor, txt_valid: torch.Tensor,
                img_valid: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        i, t = self.norm_img(img), self.norm_txt(txt)
        img = img + self.img_from_txt(i, t, txt_valid)
        txt = txt + self.txt_from_img(t, i, img_valid)
        if self.has_mlp:
            img = img + self.mlp_img(self.norm_img2(img))
            txt = txt + self.mlp_txt(self.norm_txt2(txt))
        return img, txt


class Fusion(TensorDictModuleBase):
    """Reads ``START_TOKENS [B,N,D]``, ``TEXT_TOKENS [B,L,Dt]``, ``TEXT_VALID [B,L]`` (and
    ``START_HIDDEN`` when present: hidden start rows are not attended). Text is projected to ``D`` by a
    trainable linear. Writes ``FUSED [B,N,D]`` and ``FUSED_TEXT [B,L,D]`` (rows at text padding are
    meaningless; the last block's text update feeds only ``FUSED_TEXT``, e.g. for heads that read
    the fused text). ``depth=0`` passes the start tokens through (the "w/o fusion" ablation)."""

    in_keys = [keys.START_TOKENS, keys.TEXT_TOKENS, keys.TEXT_VALID, keys.START_HIDDEN]
    out_keys = [keys.FUSED, keys.FUSED_TEXT]

    def __init__(self, dim: int, text_dim: int, depth: int, heads: int, mlp_ratio: float = 4.0):
        super().__init__()
        self.text_proj = nn.Linear(text_dim, dim)
        self.blocks = nn.ModuleList(BiFusionBlock(dim, heads, mlp_ratio) for _ in range(depth))
        self.norm = nn.LayerNorm(dim, eps=1e-6) if depth else nn.Identity()

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        img = td.get(keys.START_TOKENS)
        txt_valid = td.get(keys.TEXT_VALID)
        txt = self.text_proj(td.get(keys.TEXT_TOKENS))
        start_mask = td.get(keys.START_HIDDEN, None)
        img_valid = None if start_mask is None else ~start_mask
        for blk in self.blocks:
            img, txt = blk(img, txt, txt_valid, img_valid)
        td.set(keys.FUSED, self.norm(img))
        td.set(keys.FUSED_TEXT, txt)
        return td


class BiAttentionBlock(nn.Module):
    """GLIP's bi-directional attention block (the reference code's fusion block).

    ``img [B, N, D]``, ``txt [B, L, Dt]`` → updated ``(img, txt)``. Both streams are layer-normed; one
    attention map ``A = (W_q img)(W_k txt)ᵀ / √d`` ``[B, heads, N, L]`` is shared by both directions:
    softmax over the text gives the image update, softmax of ``Aᵀ`` over the image the text update.
    Each update is scaled by a per-channel layer-scale γ (initialised to ``gamma_init``) and added
    onto the **layer-normed** input. The text stream keeps its own width ``Dt``.
    ``update_text=False`` leaves out the text-update path (value, output projection, γ): the text
    then leaves the block layer-normed only. ``mlp_ratio > 0`` adds a pre-norm residual MLP on the
    image stream after the attention (the ``b16`` preset, to reach ViT-Base size).
    """

    def __init__(self, dim: int, text_dim: int, heads: int, mlp_ratio: float = 0.0, attn_drop: float = 0.0,
                 update_text: bool = True, gamma_init: float = 1e-4):
        super().__init__()
        if dim % heads:
            raise ValueError(f"width {dim} must be divisible by heads {heads}")
        self.heads, self.attn_drop, self.update_text = heads, attn_drop, update_text
        self.norm_img = nn.LayerNorm(dim)  # eps 1e-5, as in GLIP
        self.norm_txt = nn.LayerNorm(text_dim)
        self.q_img = nn.Linear(dim, dim)  # queries from the image
        self.k_txt = nn.Linear(text_dim, dim)  # keys from the text
        self.v_txt = nn.Linear(text_dim, dim)  # values of the image update
        self.out_img = nn.Linear(dim, dim)
        self.gamma_img = nn.Parameter(torch.full((dim,), gamma_init))
        if update_text:
            self.v_img = nn.Linear(dim, dim)  # values of the text update
            self.out_txt = nn.Linear(dim, text_dim)
            self.gamma_txt = nn.Parameter(torch.full((text_dim,), gamma_init))
        self.has_mlp = mlp_ratio > 0
        if self.has_mlp:
            self.norm_mlp = nn.LayerNorm(dim, eps=1e-6)
            self.mlp = Mlp(dim, mlp_ratio)

    def forward(self, img: torch.Tensor, txt: torch.Tensor, txt_valid: torch.Tensor | None = None,
                img_valid: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """``txt_valid [B, L]`` / ``img_valid [B, N]`` (True = attend, None = all) mask the keys of each
        direction."""
        i, t = self.norm_img(img), self.norm_txt(txt)
        q, k = self.q_img(i), self.k_txt(t)
        p = self.attn_drop if self.training else 0.0
        # attend(k, q) uses the transposed map of attend(q, k): one map, two softmax directions
        img = i + self.gamma_img * self.out_img(attend(q, k, self.v_txt(t), self.heads, txt_valid, p))
        txt = t
        if self.update_text:
            txt = t + self.gamma_txt * self.out_txt(attend(k, q, self.v_img(i), self.heads, img_valid, p))
        if self.has_mlp:
            img = img + self.mlp(self.norm_mlp(img))
        return img, txt


class BiAttentionFusion(TensorDictModuleBase):
    """Stack of :class:`BiAttentionBlock` on the start tokens (the ``ref`` and ``b16`` presets).

    Reads ``START_TOKENS [B,N,D]``, ``TEXT_TOKENS [B,L,Dt]`` (used at their own width, no projection),
    ``TEXT_VALID [B,L]`` (only with ``text_mask``; without it every text row is attended, padding
    included, as in the reference code), ``START_HIDDEN`` when present, and with ``with_cls`` the
    ``START_CLS [B,1,D]`` token, fused with the patches. Writes ``FUSED [B,N,D]`` (no final
    LayerNorm), ``FUSED_TEXT [B,L,Dt]`` and with ``with_cls`` ``FUSED_CLS [B,1,D]``. The last block has no
    text update (nothing after it reads one), so ``FUSED_TEXT`` is the text as that block read it.
    ``depth=0`` passes the tokens through.
    """

    in_keys = [keys.START_TOKENS, keys.TEXT_TOKENS, keys.TEXT_VALID, keys.START_HIDDEN]
    out_keys = [keys.FUSED, keys.FUSED_TEXT]

    def __init__(self, dim: int, text_dim: int, depth: int, heads: int, mlp_ratio: float = 0.0,
                 attn_drop: float = 0.0, text_mask: bool = False, with_cls: bool = False):
        super().__init__()
        self.blocks = nn.ModuleList(BiAttentionBlock(dim, text_dim, heads, mlp_ratio, attn_drop, update_text=i < depth - 1)
                                    for i in range(depth))
        self.text_mask, self.with_cls = text_mask, with_cls
        if with_cls:
            self.in_keys = [*self.in_keys, keys.START_CLS]
            self.out_keys = [*self.out_keys, keys.FUSED_CLS]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        img = td.get(keys.START_TOKENS)
        txt = td.get(keys.TEXT_TOKENS)
        txt_valid = td.get(keys.TEXT_VALID) if self.text_mask else None
        start_mask = td.get(keys.START_HIDDEN, None)
        img_valid = None if start_mask is None else ~start_mask
        if self.with_cls:
            img = torch.cat([td.get(keys.START_CLS), img], 1)
            if img_valid is not None:
                img_valid = torch.cat([img_valid.new_ones(img_valid.shape[0], 1), img_valid], 1)
        for blk in self.blocks:
            img, txt = blk(img, txt, txt_valid, img_valid)
        if self.with_cls:
            td.set(keys.FUSED_CLS, img[:, :1])
            img = img[:, 1:]
        td.set(keys.FUSED, img)
        td.set(keys.FUSED_TEXT, txt)
        return td

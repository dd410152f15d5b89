"""The reference blocks (`ref` = the reference code's `mae_fuse`, `b16` = the paper preset built from
the same blocks): parameter counts against the architecture, block semantics, CLIP-style text
padding, and the reference-checkpoint converter."""

import argparse
import os

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from lavaman_rl import keys
from lavaman_rl.modules import (
    BiAttentionBlock,
    StartStreamBlock,
    TextEncoder,
    denormalize,
    load_reference_checkpoint,
    make_lavaman,
    normalize,
    reference_manifest,
)
from lavaman_rl.modules.reference import read_reference_state
from lavaman_rl.modules.vit import sincos_pos_embed

os.environ.setdefault("HF_HUB_OFFLINE", "1")

# measured on the reference code (its registered mae_fuse, CLIP ViT-B/32 text, 224x224)
REFERENCE_TRAINABLE = 82_680_064
REFERENCE_NEVER_USED = 5_191_424
REFERENCE_TRAINED = REFERENCE_TRAINABLE - REFERENCE_NEVER_USED  # 77,488,640


pytestmark = pytest.mark.usefixtures("one_thread")


class FixedText(TextEncoder):
    """Stand-in for CLIP's text tower: ``dim``-wide features, always ``length`` tokens (one per word,
    then padding tokens, whose features are non-zero as a transformer's would be)."""

    def __init__(self, dim: int = 512, length: int = 77, pad_features: bool = True):
        super().__init__(pad_to=length, pad_features=pad_features)
        self.dim, self.spec = dim, "custom:FixedText"
        self.table = nn.Embedding(97, dim)
        self.freeze()

    def _embed(self, texts):
        n = self.pad_to
        idx = torch.full((len(texts), n), 96, dtype=torch.long)  # 96 = padding token
        mask = torch.zeros(len(texts), n, dtype=torch.bool)
        for i, t in enumerate(texts):
            ids = [sum(map(ord, w)) % 96 for w in t.split()][:n]
            idx[i, : len(ids)] = torch.tensor(ids, dtype=torch.long)
            mask[i, : len(ids)] = True
        return self.table(idx), mask


def batch(b, h, w, instr="put the red block in the green bowl", goal=True, seed=0):
    g = torch.Generator().manual_seed(seed)
    data = {keys.OBS_IMAGE: torch.randint(0, 256, (b, 3, h, w), dtype=torch.uint8, generator=g),
            keys.INSTRUCTION: [instr] * b}
    if goal:
        data[keys.GOAL_IMAGE] = torch.randint(0, 256, (b, 3, h, w), dtype=torch.uint8, generator=g)
    return TensorDict(data, batch_size=[b])


# ---- parameter counts, written from the architecture -------------------------------------------

def _linear(i, o):
    return i * o + o


def _mlp(d, r):
    return _linear(d, int(d * r)) + _linear(int(d * r), d)


def _encoder(c):
    d = c.width
    block = 2 * d + _linear(d, 3 * d) + _linear(d, d) + 2 * d + _mlp(d, c.mlp_ratio)  # LN, qkv, proj, LN, MLP
    return _linear(3 * c.patch_size ** 2, d) + d + c.depth * block + 2 * d  # patch conv, cls, blocks, norm


def _fusion(c, t):
    d = c.width
    image = 2 * d + 2 * t + _linear(d, d) + 2 * _linear(t, d) + _linear(d, d) + d  # LNs, q, k, v, out, gamma
    text_update = _linear(d, d) + _linear(d, t) + t  # value, out, gamma of the text direction
    mlp = 2 * d + _mlp(d, c.fusion_mlp_ratio) if c.fusion_mlp_ratio else 0
    return c.fusion_depth * (image + mlp) + (c.fusion_depth - 1) * text_update  # last block: no text update


def _decoder_head(c):
    d, e = c.width, c.decoder_width
    block = 2 * e + _linear(e, 3 * e) + _linear(e, e)  # LN + self-attention
    block += 2 * e + 2 * e + 4 * _linear(e, e)  # goal LN, start LN, cross-attention q, k, v, proj
    block += 2 * e + _mlp(e, c.mlp_ratio)
    head = _linear(e, 3 * c.patch_size ** 2)
    return _linear(d, e) + e + c.decoder_depth * block + 2 * e + head  # shared embed, mask token, norm


def _never_used(c, t):
    """What the reference builds on top and never trains: per decoder block a language cross-attention
    (q, k, v, proj) and its LayerNorm; the last fusion block's text-update path."""
    e, d = c.decoder_width, c.width
    return c.decoder_depth * (4 * _linear(e, e) + 2 * e) + _linear(d, d) + _linear(d, t) + t


def _count(model, part=None):
    mods = [getattr(model, p) for p in part] if part else [model]
    return sum(p.numel() for m in mods for p in m.parameters() if p.requires_grad)


def test_ref_trainable_count_equals_the_reference_trained_count():
    with torch.device("meta"):
        model = make_lavaman("ref", text_encoder=FixedText(512))
    c = model.config
    formula = _encoder(c) + _fusion(c, 512) + _decoder_head(c)
    assert _count(model) == formula == REFERENCE_TRAINED == 77_488_640
    assert formula + _never_used(c, 512) == REFERENCE_TRAINABLE
    assert _never_used(c, 512) == REFERENCE_NEVER_USED
    assert _count(model, ["encoder"]) == _encoder(c) and _count(model, ["fusion"]) == _fusion(c, 512)
    print(f"ref: encoder + fusion {_count(model, ['encoder', 'fusion']):,}, total {formula:,} (512-d text)")


def test_b16_encoder_and_fusion_are_vit_base_sized():
    with torch.device("meta"):
        model = make_lavaman("b16", text_encoder=FixedText(512))
    c = model.config
    assert (c.width, c.depth, c.fusion_depth, c.decoder_width, c.decoder_depth) == (768, 6, 6, 512, 8)
    enc_fusion = _count(model, ["encoder", "fusion"])
    assert enc_fusion == _encoder(c) + _fusion(c, 512)
    assert _count(model) == enc_fusion + _decoder_head(c)
    vit_base = 12 * (12 * 768 ** 2 + 13 * 768) + _linear(3 * 256, 768) + 768 + 2 * 768  # 12 blocks + patch, cls, norm
    assert abs(enc_fusion / vit_base - 1) < 0.05, (enc_fusion, vit_base)
    print(f"b16: encoder + fusion {enc_fusion:,} (ViT-B/16 {vit_base:,}), total {_count(model):,} (512-d text)")


# ---- the model runs, every trainable parameter is trained -------------------------------------

def test_ref_forward_and_every_parameter_gets_a_gradient():
    torch.manual_seed(0)
    model = make_lavaman("ref", text_encoder=FixedText(512), image_size=(64, 64))
    td = model(batch(1, 64, 64))
    n, d = 16, model.config.width
    assert td.get(keys.START_CLS).shape == (1, 1, d) and td.get(keys.FUSED_CLS).shape == (1, 1, d)
    assert td.get(keys.FUSED).shape == (1, n, d) and td.get(keys.FUSED_TEXT).shape == (1, 77, 512)
    assert td.get(keys.DECODED).shape == (1, n, 512) and td.get(keys.GOAL_PRED).shape == (1, 3, 64, 64)
    assert td.get(keys.GOAL_HIDDEN).sum() == 16  # the reference keeps int(16 * 0.05) = 0 goal patches visible
    model.train()
    model.loss(batch(1, 64, 64)).backward()
    idle = [name for name, p in model.named_parameters() if p.requires_grad and (p.grad is None or not p.grad.any())]
    assert idle == []
    # inference: the goal is fully hidden, its cls token is still encoded
    model.eval()
    with torch.no_grad():
        out = model(batch(1, 64, 64, goal=False))
    assert out.get(keys.GOAL_HIDDEN).all() and out.get(keys.GOAL_CLS).abs().sum() > 0


def test_ref_start_order_is_shuffled_like_the_reference():
    torch.manual_seed(0)
    model = make_lavaman("ref", text_encoder=FixedText(32), image_size=(64, 64), width=64, heads=4, depth=1,
                         fusion_depth=1, decoder_width=32, decoder_depth=1, decoder_heads=4).eval()

    def run(seed):
        model.decoder.generator = torch.Generator().manual_seed(seed)
        return model(batch(1, 64, 64, goal=False)).get(keys.GOAL_PRED)

    with torch.no_grad():
        assert torch.equal(run(1), run(1)) and not torch.allclose(run(1), run(2))
        model.decoder.shuffle_start = False
        model.decoder.generator = None
        assert torch.equal(model(batch(1, 64, 64, goal=False)).get(keys.GOAL_PRED),
                           model(batch(1, 64, 64, goal=False)).get(keys.GOAL_PRED))


def test_bi_attention_block():
    torch.manual_seed(0)
    blk = BiAttentionBlock(16, 8, heads=2)
    assert torch.equal(blk.gamma_img, torch.full((16,), 1e-4)) and torch.equal(blk.gamma_txt, torch.full((8,), 1e-4))
    img, txt = torch.randn(2, 5, 16), torch.randn(2, 3, 8)
    with torch.no_grad():
        blk.gamma_img.fill_(0.0)
        blk.gamma_txt.fill_(0.0)
        i, t = blk(img, txt)  # zero layer-scale: the outputs are the layer-normed inputs
        assert torch.allclose(i, blk.norm_img(img)) and torch.allclose(t, blk.norm_txt(txt))
        blk.gamma_img.fill_(1.0)
        blk.gamma_txt.fill_(1.0)
        i, t = blk(img, txt)
        # one map A = q kᵀ/√dh per head, softmax over the text for the image, over the image for the text
        ni, nt = blk.norm_img(img), blk.norm_txt(txt)
        heads = lambda x: x.view(2, x.shape[1], 2, 8).transpose(1, 2)  # noqa: E731
        a = heads(blk.q_img(ni)) @ heads(blk.k_txt(nt)).transpose(-1, -2) / 8 ** 0.5
        merge = lambda x: x.transpose(1, 2).reshape(2, x.shape[2], 16)  # noqa: E731
        di = blk.out_img(merge(a.softmax(-1) @ heads(blk.v_txt(nt))))
        dt = blk.out_txt(merge(a.transpose(-1, -2).softmax(-1) @ heads(blk.v_img(ni))))
        assert torch.allclose(i, ni + di, atol=1e-5) and torch.allclose(t, nt + dt, atol=1e-5)
    last = BiAttentionBlock(16, 8, heads=2, update_text=False)
    assert not hasattr(last, "out_txt") and torch.equal(last(img, txt)[1], last.norm_txt(txt))


def test_start_stream_block_updates_only_the_start_stream():
    torch.manual_seed(0)
    blk = StartStreamBlock(16, heads=2)
    start, goal = torch.randn(2, 5, 16), torch.randn(2, 5, 16)
    s, g = blk(start, goal)
    assert torch.allclose(g, blk.norm_goal(goal))  # the goal stream is only layer-normed
    with torch.no_grad():  # the goal queries the start stream; the answer lands on the start stream
        expect = start + blk.attn(blk.norm1(start))
        expect = expect + blk.cross(blk.norm_goal(goal), blk.norm_start(expect))
        expect = expect + blk.mlp(blk.norm_mlp(expect))
    assert torch.allclose(s, expect, atol=1e-6)


def test_no_text_padding_mask_and_padding_features():
    torch.manual_seed(0)
    model = make_lavaman("ref", text_encoder=FixedText(32), image_size=(64, 64), width=64, heads=4, depth=1,
                         fusion_depth=2, decoder_width=32, decoder_depth=1, decoder_heads=4).eval()
    with torch.no_grad():
        td = model.fusion(model.encoder(model.masker(model.text(batch(1, 64, 64, instr="pick it", goal=False)))))
        tok, mask = td.get(keys.TEXT_TOKENS), td.get(keys.TEXT_VALID)
        assert tok.shape == (1, 77, 32) and mask.sum() == 2 and tok[0, 2:].abs().sum() > 0  # padding features kept
        fused = td.get(keys.FUSED).clone()
        td.set(keys.TEXT_TOKENS, torch.cat([tok[:, :2], torch.randn(1, 75, 32)], 1))
        assert not torch.allclose(model.fusion(td).get(keys.FUSED), fused)  # padding rows are attended
    zero = FixedText(32, pad_features=False)
    tok, mask = zero.encode(["pick it"])
    assert tok.shape == (1, 77, 32) and tok[0, 2:].abs().sum() == 0
    cached = FixedText(32)
    first = cached.encode(["a b", "c"])[0]
    assert torch.equal(cached.encode(["c", "a b"])[0], first.flip(0)) and len(cached._cache) == 2


def test_clip_pixel_space_round_trip():
    img = torch.randint(0, 256, (2, 3, 8, 8), dtype=torch.uint8)
    x = normalize(img, "clip")
    mean = torch.tensor([0.48145466, 0.4578275, 0.40821073]).view(3, 1, 1)
    std = torch.tensor([0.26862954, 0.26130258, 0.27577711]).view(3, 1, 1)
    assert torch.allclose(x, (img / 255.0 - mean) / std) and torch.equal(denormalize(x, "clip"), img)


def test_reference_preset_switches():
    with torch.device("meta"):
        ref = make_lavaman("ref", text_encoder=FixedText(512))
    c = ref.config
    assert (c.fusion_block, c.decoder_block, c.cls_token, c.pixel_norm) == ("biattn", "start", True, "clip")
    assert (c.fusion_mlp_ratio, c.fusion_text_mask, c.text_pad_features, c.shuffle_start) == (0.0, False, True, True)
    assert len(ref.fusion.blocks) == 6 and len(ref.decoder.blocks) == 4 and ref.decoder.blocks[0].attn.heads == 8
    with pytest.raises(ValueError, match="cls_token"):
        make_lavaman("tiny", text_encoder=FixedText(32), cls_token=True)
    with pytest.raises(ValueError, match="shuffle_start"):
        make_lavaman("tiny", text_encoder=FixedText(32), shuffle_start=True)


# ---- reference checkpoints ----------------------------------------------------------------------

# a few keys of the reference mae_fuse state dict at 224x224, read off its model code
REFERENCE_SPOT_CHECKS = {
    "cls_token": (1, 1, 768),
    "pos_embed": (1, 197, 768),
    "patch_embed.proj.weight": (768, 3, 16, 16),
    "blocks.5.mlp.fc2.weight": (768, 3072),
    "fuse_blocks.0.attn.l_proj.weight": (768, 512),
    "fuse_blocks.5.attn.out_l_proj.weight": (512, 768),
    "fuse_blocks.5.gamma_l": (512,),
    "decoder_embed.weight": (512, 768),
    "decoder_pos_embed": (1, 197, 512),
    "decoder_blocks.3.cross_attn_img.projk.weight": (512, 512),
    "decoder_blocks.3.cross_attn_lang.proj.bias": (512,),
    "decoder_blocks.0.norm_y.weight": (512,),
    "decoder_pred.weight": (768, 512),
}


def test_reference_manifest_matches_the_reference_sizes():
    with torch.device("meta"):
        model = make_lavaman("ref", text_encoder=FixedText(512))
    m = reference_manifest(model.config)
    assert len(m) == 330  # 283 loaded + 45 never used + 2 fixed sin-cos tables
    for key, shape in REFERENCE_SPOT_CHECKS.items():
        assert m[key].shape == shape, key
    numel = lambda role: sum(torch.Size(e.shape).numel() for e in m.values() if e.role == role)  # noqa: E731
    assert numel("param") + numel("unused") == REFERENCE_TRAINABLE
    assert numel("unused") == REFERENCE_NEVER_USED and numel("param") == REFERENCE_TRAINED
    assert {k.split(".")[0] for k, e in m.items() if e.role == "fixed"} == {"pos_embed", "decoder_pos_embed"}


SMALL = dict(width=64, heads=4, depth=2, fusion_depth=2, decoder_width=32, decoder_depth=2, decoder_heads=4)


def _reference_state(model, seed=0):
    """A state dict in the reference layout for ``model``'s sizes, from the manifest."""
    g = torch.Generator().manual_seed(seed)
    c = model.config
    state = {}
    for key, entry in reference_manifest(c).items():
        if entry.role == "fixed":
            table = sincos_pos_embed(entry.shape[-1], c.grid, c.grid, c.pos_col_first)
            state[key] = torch.cat([torch.zeros(1, entry.shape[-1]), table])[None]
        else:
            state[key] = torch.randn(entry.shape, generator=g)
    state["clip_text.text_model.final_layer_norm.weight"] = torch.ones(32)
    return state


class TowerText(FixedText):
    """FixedText with a stand-in CLIP tower holding the one text tensor ``_reference_state`` writes."""

    def __init__(self, dim: int):
        super().__init__(dim)
        self.tower = torch.nn.Module()
        self.tower.text_model = torch.nn.Module()
        self.tower.text_model.final_layer_norm = torch.nn.LayerNorm(dim)  # weight: ones, as in the checkpoint


def _small_ref(text=None):
    torch.manual_seed(0)
    return make_lavaman("ref", text_encoder=text or TowerText(32), image_size=(64, 32), **SMALL)


def test_ref_hides_the_reference_count_of_goal_patches():
    """The reference keeps int(N (1 - r)) goal patches visible: 187 of 196 hidden at 0.95 (224 x 224),
    where the project's own rule (the tiny presets, the shipped weights) hides round(r N) = 186."""
    from lavaman_rl.modules import hidden_count

    assert hidden_count(0.95, 196, "reference") == 187 and hidden_count(0.95, 196) == 186
    assert hidden_count(0.95, 200, "reference") == hidden_count(0.95, 200) == 190
    assert [hidden_count(r, 196, "reference") for r in (0.75, 0.9)] == [196 - int(196 * 0.25), 196 - int(196 * (1 - 0.9))]
    m = make_lavaman("ref", text_encoder=FixedText(32), image_size=(224, 224), width=32, depth=1, heads=2,
                     fusion_depth=1, decoder_width=32, decoder_depth=1, decoder_heads=2)
    td = m.module[1](batch(2, 224, 224))  # the masker alone
    assert td.get(keys.GOAL_HIDDEN).sum(1).tolist() == [187, 187]
    assert make_lavaman("tiny", text_encoder=FixedText(32), image_size=(224, 224)).masker.mask_rule == "round"


def test_text_tower_of_the_checkpoint_is_checked(tmp_path):
    model = _small_ref()
    state = _reference_state(model)
    torch.save(state, tmp_path / "c.pth")
    load_reference_checkpoint(tmp_path / "c.pth", model=model)  # the same tower: loads
    other = dict(state)
    other["clip_text.text_model.final_layer_norm.weight"] = torch.full((32,), 2.0)
    torch.save(other, tmp_path / "o.pth")
    with pytest.raises(ValueError, match=r"clip_text\.text_model\.final_layer_norm\.weight differs from the loaded tower"):
        load_reference_checkpoint(tmp_path / "o.pth", model=model)
    load_reference_checkpoint(tmp_path / "o.pth", model=model, check_text_tower=False)  # opted out
    with pytest.raises(ValueError, match="has no tower to compare"):
        load_reference_checkpoint(tmp_path / "c.pth", model=_small_ref(FixedText(32)))


@pytest.mark.parametrize("wrapped", [True, False])
def test_load_reference_checkpoint(tmp_path, wrapped):
    model = _small_ref()
    state = _reference_state(model)
    path = tmp_path / "checkpoint-399.pth"
    blob = {"model": state, "epoch": 399, "args": argparse.Namespace(model="mae_fuse")} if wrapped else state
    torch.save(blob, path)
    loaded, report = load_reference_checkpoint(path, model=model)
    assert loaded is model
    ours = dict(model.named_parameters())
    assert torch.equal(ours["module.2.vit.blocks.1.mlp.2.weight"], state["blocks.1.mlp.fc2.weight"])
    assert torch.equal(ours["module.3.blocks.0.k_txt.weight"], state["fuse_blocks.0.attn.l_proj.weight"])
    assert torch.equal(ours["module.3.blocks.1.gamma_img"], state["fuse_blocks.1.gamma_v"])
    kv = ours["module.4.blocks.1.cross.kv.weight"]
    assert torch.equal(kv[:32], state["decoder_blocks.1.cross_attn_img.projk.weight"])
    assert torch.equal(kv[32:], state["decoder_blocks.1.cross_attn_img.projv.weight"])
    assert torch.equal(ours["module.4.blocks.0.norm_goal.bias"], state["decoder_blocks.0.norm_y.bias"])
    assert torch.equal(ours["module.5.proj.weight"], state["decoder_pred.weight"])
    assert torch.equal(ours["module.2.vit.cls_token"], state["cls_token"])
    assert sorted(report.unused) == sorted(
        [f"decoder_blocks.{i}.{m}.{p}" for i in range(2) for m in ("cross_attn_lang.projq", "cross_attn_lang.projk",
                                                                     "cross_attn_lang.projv", "cross_attn_lang.proj", "norm3")
         for p in ("weight", "bias")]
        + [f"fuse_blocks.1.attn.{m}.{p}" for m in ("values_v_proj", "out_l_proj") for p in ("weight", "bias")]
        + ["fuse_blocks.1.gamma_l"])
    assert report.fixed == ["pos_embed", "decoder_pos_embed"] and report.text_tower == ["clip_text.text_model.final_layer_norm.weight"]
    assert len(report.loaded) + len(report.unused) + len(report.fixed) + 1 == len(state)
    model.eval()
    with torch.no_grad():
        assert torch.isfinite(model(batch(1, 64, 32, goal=False)).get(keys.GOAL_PRED)).all()


def test_load_reference_checkpoint_errors(tmp_path):
    model = _small_ref()
    good = _reference_state(model)

    def load(state, m=model):
        torch.save({"model": state}, tmp_path / "c.pth")
        return load_reference_checkpoint(tmp_path / "c.pth", model=m)

    with pytest.raises(ValueError, match=r"unknown keys: blocks\.0\.attn\.q_bias"):
        load({**good, "blocks.0.attn.q_bias": torch.zeros(64)})
    bad = dict(good)
    bad["decoder_blocks.1.mlp.fc1.weight"] = torch.zeros(100, 32)
    with pytest.raises(ValueError, match=r"shape mismatches: decoder_blocks\.1\.mlp\.fc1\.weight \(100, 32\)"):
        load(bad)
    with pytest.raises(ValueError, match=r"missing keys: fuse_blocks\.0\.gamma_v"):
        load({k: v for k, v in good.items() if k != "fuse_blocks.0.gamma_v"})
    with pytest.raises(ValueError, match="pos_embed differs"):
        load({**good, "pos_embed": good["pos_embed"].flip(1)})
    torch.manual_seed(0)
    b16 = make_lavaman("b16", text_encoder=FixedText(32), image_size=(64, 32), **SMALL)
    with pytest.raises(ValueError, match="leaves these parameters of the model unset: .*mlp"):
        load(good, b16)
    (tmp_path / "junk.pth").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="junk.pth"):
        read_reference_state(tmp_path / "junk.pth")
    with pytest.raises(FileNotFoundError, match="nothing.pth"):
        read_reference_state(tmp_path / "nothing.pth")


@pytest.mark.parametrize("ablation", [dict(fusion=False), dict(mask_start_ratio=0.5)])
def test_ablations_with_reference_blocks(ablation):
    torch.manual_seed(0)
    model = make_lavaman("ref", text_encoder=FixedText(32), image_size=(64, 64), **SMALL, **ablation)
    td = model(batch(2, 64, 64))
    if "fusion" in ablation:  # no fusion: the start stream attends to the text in every decoder block
        assert len(model.fusion.blocks) == 0 and hasattr(model.decoder.blocks[0], "cross_text")
        assert torch.equal(td.get(keys.FUSED), td.get(keys.START_TOKENS))
    else:
        assert td.get(keys.START_HIDDEN).sum(1).tolist() == [8, 8]
    model.loss(batch(2, 64, 64)).backward()

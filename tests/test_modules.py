"""LaVA-Man network: shapes, masking, text, gradients, overfitting, checkpoints, CLIP loading."""

import json
import os

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from lavaman_rl import keys
from lavaman_rl.modules import (
    CLIPTextEncoder,
    LavaManConfig,
    TextEncoder,
    TextEncoderNotFoundError,
    encoder_fusion,
    hidden_count,
    load_lavaman,
    make_config,
    make_lavaman,
    sample_mask,
    save_lavaman,
    sincos_pos_embed,
)
from lavaman_rl.modules.vit import gather_visible, scatter_visible

os.environ.setdefault("HF_HUB_OFFLINE", "1")


pytestmark = pytest.mark.usefixtures("one_thread")


class HashText(TextEncoder):
    """Frozen word-embedding text encoder (words hashed into a fixed table) for fast tests."""

    def __init__(self, dim: int = 32, vocab: int = 97):
        super().__init__()
        self.dim, self.spec = dim, "custom:HashText"
        self.table = nn.Embedding(vocab, dim)
        self.calls = 0
        self.freeze()

    def _embed(self, texts):
        self.calls += 1
        ids = [[sum(map(ord, w)) % self.table.num_embeddings for w in t.split()] or [0] for t in texts]
        n = max(map(len, ids))
        idx = torch.zeros(len(texts), n, dtype=torch.long)
        mask = torch.zeros(len(texts), n, dtype=torch.bool)
        for i, row in enumerate(ids):
            idx[i, : len(row)] = torch.tensor(row)
            mask[i, : len(row)] = True
        return self.table(idx), mask


def batch(b, h, w, instr="put the red block in the green bowl", goal=True, seed=0):
    g = torch.Generator().manual_seed(seed)
    data = {keys.OBS_IMAGE: torch.randint(0, 256, (b, 3, h, w), dtype=torch.uint8, generator=g),
            keys.INSTRUCTION: [instr] * b if isinstance(instr, str) else list(instr)}
    if goal:
        data[keys.GOAL_IMAGE] = torch.randint(0, 256, (b, 3, h, w), dtype=torch.uint8, generator=g)
    return TensorDict(data, batch_size=[b])


@pytest.fixture(scope="module")
def tiny():
    torch.manual_seed(0)
    return make_lavaman("tiny", text_encoder="minilm", image_size=(224, 224))


@pytest.mark.parametrize("size", [(224, 224), (320, 160)])
@pytest.mark.parametrize("b", [1, 4])
def test_shapes(tiny, size, b):
    h, w = size
    n, cfg = (h // 16) * (w // 16), tiny.config
    td = tiny(batch(b, h, w))
    expect = {keys.START_TOKENS: (b, n, cfg.width), keys.GOAL_TOKENS: (b, n, cfg.width), keys.GOAL_HIDDEN: (b, n),
              keys.FUSED: (b, n, cfg.width), keys.DECODED: (b, n, cfg.decoder_width),
              keys.GOAL_PATCH_PRED: (b, n, 16 * 16 * 3), keys.GOAL_PRED: (b, 3, h, w)}
    for k, shape in expect.items():
        assert tuple(td.get(k).shape) == shape, k
    assert td.get(keys.TEXT_TOKENS).shape[::2] == (b, 384) and td.get(keys.TEXT_VALID).dtype == torch.bool
    assert td.get(keys.GOAL_HIDDEN).sum(1).tolist() == [hidden_count(0.95, n)] * b
    assert keys.START_HIDDEN not in td.keys(include_nested=True)  # the start image is never masked
    # inference: no goal image -> fully masked goal, still a prediction
    inf = tiny(batch(b, h, w, goal=False))
    assert bool(inf.get(keys.GOAL_HIDDEN).all()) and inf.get(keys.GOAL_PRED).shape == (b, 3, h, w)
    assert tiny.head.to_uint8(inf.get(keys.GOAL_PRED)).dtype == torch.uint8
    feats = encoder_fusion(tiny)(batch(b, h, w, goal=False))
    assert feats.get(keys.FUSED).shape == (b, n, cfg.width)


def test_bad_inputs(tiny):
    with pytest.raises(ValueError, match="divisible by the patch size"):
        tiny(batch(1, 100, 96))
    td = batch(1, 64, 64)
    td.set(keys.OBS_IMAGE, td.get(keys.OBS_IMAGE).float())
    with pytest.raises(ValueError, match="uint8"):
        tiny(td)
    with pytest.raises(KeyError, match="goal"):
        tiny.loss(batch(1, 64, 64, goal=False))
    td = batch(1, 64, 64, goal=False)
    td.set(keys.GOAL_HIDDEN, torch.zeros(1, 16, dtype=torch.bool))
    with pytest.raises(ValueError, match="no GOAL_IMAGE"):
        tiny(td)
    with pytest.raises(ValueError, match="unknown preset"):
        make_lavaman("huge")
    with pytest.raises(TypeError, match="unknown LavaManConfig fields"):
        make_config("tiny", widht=3)


def test_masking_exact_order_reproducible():
    for ratio, n in [(0.95, 196), (0.75, 200), (0.5, 7), (1.0, 196), (0.0, 196)]:
        m = sample_mask(8, n, ratio, torch.Generator().manual_seed(1))
        assert m.dtype == torch.bool and m.sum(1).tolist() == [round(ratio * n + 1e-9)] * 8
    a = sample_mask(4, 196, 0.95, torch.Generator().manual_seed(3))
    assert torch.equal(a, sample_mask(4, 196, 0.95, torch.Generator().manual_seed(3)))
    assert not torch.equal(a, sample_mask(4, 196, 0.95, torch.Generator().manual_seed(4)))
    assert len({tuple(r.tolist()) for r in a}) == 4  # rows differ
    with pytest.raises(ValueError, match="mask ratio"):
        sample_mask(1, 10, 1.5)
    # gather keeps visible tokens in their original order; scatter inverts it; unequal rows are padded
    x = torch.arange(2 * 6, dtype=torch.float).view(2, 6, 1)
    hidden = torch.tensor([[1, 0, 1, 0, 0, 1], [0, 1, 1, 1, 0, 1]], dtype=torch.bool)
    xv, valid = gather_visible(x, hidden)
    assert xv[0, :, 0].tolist() == [1, 3, 4] and xv[1, :2, 0].tolist() == [6, 10]
    assert valid.tolist() == [[True] * 3, [True, True, False]]
    assert torch.equal(scatter_visible(xv, hidden, valid), x * (~hidden)[..., None])


def test_masker_in_model(tiny):
    tiny.masker.generator = torch.Generator().manual_seed(0)
    m1 = tiny(batch(2, 64, 64)).get(keys.GOAL_HIDDEN)
    tiny.masker.generator = torch.Generator().manual_seed(0)
    assert torch.equal(m1, tiny(batch(2, 64, 64)).get(keys.GOAL_HIDDEN))
    tiny.masker.mask_ratio = 0.5
    assert tiny(batch(2, 64, 64)).get(keys.GOAL_HIDDEN).sum().item() == 2 * 8
    tiny.masker.mask_ratio, tiny.masker.generator = 0.95, None
    given = torch.zeros(2, 16, dtype=torch.bool)
    given[:, :3] = True
    td = batch(2, 64, 64)
    td.set(keys.GOAL_HIDDEN, given)
    assert torch.equal(tiny(td).get(keys.GOAL_HIDDEN), given)


def test_goal_encoder_sees_only_visible_patches(tiny):
    tiny.eval()
    td = batch(2, 64, 64)
    mask = sample_mask(2, 16, 0.75, torch.Generator().manual_seed(0))
    td.set(keys.GOAL_HIDDEN, mask)
    out = tiny(td.clone())
    goal = td.get(keys.GOAL_IMAGE).clone()
    patches = goal.view(2, 3, 4, 16, 4, 16).permute(0, 2, 4, 1, 3, 5).reshape(2, 16, -1)
    patches[mask] = 255 - patches[mask]  # change every hidden goal pixel
    td.set(keys.GOAL_IMAGE, patches.view(2, 4, 4, 3, 16, 16).permute(0, 3, 1, 4, 2, 5).reshape(2, 3, 64, 64))
    out2 = tiny(td.clone())
    assert torch.allclose(out.get(keys.DECODED), out2.get(keys.DECODED), atol=1e-5)
    assert not torch.allclose(out.get(keys.GOAL_TOKENS), tiny(batch(2, 64, 64, seed=5)).get(keys.GOAL_TOKENS))


def test_text_padding_invariance_and_cache(tiny):
    tiny.eval()
    short, long = "pick the cube", "pack the small yellow plastic toy into the brown box on the left side"
    alone = tiny(batch(1, 64, 64, instr=[short], goal=False))
    both = tiny(TensorDict({keys.OBS_IMAGE: alone.get(keys.OBS_IMAGE).expand(2, -1, -1, -1).clone(),
                            keys.INSTRUCTION: [short, long]}, batch_size=[2]))
    assert both.get(keys.TEXT_VALID)[0].sum() < both.get(keys.TEXT_VALID).shape[1]  # row 0 is padded
    assert torch.allclose(alone.get(keys.FUSED)[0], both.get(keys.FUSED)[0], atol=1e-5)
    assert torch.allclose(alone.get(keys.GOAL_PRED)[0], both.get(keys.GOAL_PRED)[0], atol=1e-5)
    # padded rows with arbitrary values and a longer L change nothing in the fusion output
    td = alone.clone()
    tok, msk = td.get(keys.TEXT_TOKENS), td.get(keys.TEXT_VALID)
    td.set(keys.TEXT_TOKENS, torch.cat([tok, torch.randn(1, 5, tok.shape[-1])], 1))
    td.set(keys.TEXT_VALID, torch.cat([msk, torch.zeros(1, 5, dtype=torch.bool)], 1))
    assert torch.allclose(tiny.fusion(td).get(keys.FUSED), alone.get(keys.FUSED), atol=1e-5)
    # the per-instruction cache answers repeated strings without running the tower
    text = HashText()
    text.encode(["a b", "c"])
    text.encode(["c", "a b", "a b"])
    assert text.calls == 1 and len(text._cache) == 2


def test_gradients_reach_trainable_parts_not_text(tiny):
    tiny.train()
    tiny.zero_grad()
    tiny.loss(batch(2, 64, 64)).backward()
    last = tiny.fusion.blocks[-1]  # its text-stream update only feeds FUSED_TEXT, not the goal loss
    text_only = {id(p) for m in (last.txt_from_img, last.norm_txt2, last.mlp_txt) for p in m.parameters()}
    for part in ("encoder", "fusion", "decoder", "head"):
        grads = [p.grad for p in getattr(tiny, part).parameters() if id(p) not in text_only]
        assert all(g is not None for g in grads), part
        assert sum(float(g.abs().sum()) for g in grads) > 0, part
    assert all(not p.requires_grad and p.grad is None for p in tiny.text.parameters())
    assert not tiny.text.training  # frozen tower stays in eval mode
    tiny.eval()


def _block(d, r=4):
    return 4 * d * d + 4 * d + 4 * d + 2 * r * d * d + r * d + d  # attn + 2 LN + MLP


def _param_formula(c: LavaManConfig, dt: int) -> int:
    d, dd, p, r = c.width, c.decoder_width, c.patch_size, int(c.mlp_ratio)
    mlp = lambda x: 2 * r * x * x + r * x + x  # noqa: E731
    enc = 3 * p * p * d + d + c.depth * _block(d, r) + 2 * d
    fr = int(c.fusion_mlp_ratio)
    fus_mlp = 2 * 2 * d + 2 * (2 * fr * d * d + fr * d + d) if fr else 0  # 2 LN + 2 MLP per block
    fus = dt * d + d + c.fusion_depth * (2 * (4 * d * d + 4 * d) + 2 * 2 * d + fus_mlp) + 2 * d
    dec = 2 * (d * dd + dd) + dd + c.decoder_depth * (2 * (4 * dd * dd + 4 * dd) + 4 * 2 * dd + mlp(dd)) + 2 * dd
    head = dd * p * p * 3 + p * p * 3
    return enc + fus + dec + head


@pytest.mark.parametrize("preset", ["tiny", "small"])
def test_param_count_matches_architecture(preset):
    """The default ("cross" fusion, "goal" decoder) blocks; b16 and ref: tests/test_reference_model.py."""
    with torch.device("meta"):
        model = make_lavaman(preset, text_encoder=HashText(dim=512))
    n = sum(p.numel() for p in model.trainable_parameters())
    assert n == _param_formula(model.config, 512)


def test_ablation_switches():
    text = HashText()
    nofuse = make_lavaman("tiny", text_encoder=text, fusion=False)
    td = nofuse(batch(2, 64, 64))
    assert len(nofuse.fusion.blocks) == 0 and nofuse.decoder.text_embed is not None
    assert torch.equal(td.get(keys.FUSED), td.get(keys.START_TOKENS))
    sym = make_lavaman("tiny", text_encoder=text, mask_start_ratio=0.5)
    td = sym(batch(2, 64, 64))
    assert td.get(keys.START_HIDDEN).sum(1).tolist() == [8, 8]
    assert float(td.get(keys.START_TOKENS)[td.get(keys.START_HIDDEN)].detach().abs().sum()) == 0
    assert keys.START_HIDDEN not in sym(batch(2, 64, 64, goal=False)).keys(include_nested=True)
    sym.loss(batch(2, 64, 64)).backward()


def test_tiny_overfits_one_pair():
    torch.manual_seed(0)
    model = make_lavaman("tiny", text_encoder=HashText(), image_size=(64, 64))
    model.masker.generator = torch.Generator().manual_seed(0)
    g = torch.Generator().manual_seed(0)
    start = torch.randint(0, 256, (1, 3, 64, 64), dtype=torch.uint8, generator=g)
    goal = start.clone()
    goal[:, :, 16:40, 8:32] = torch.tensor([200, 30, 30], dtype=torch.uint8).view(1, 3, 1, 1)
    opt = torch.optim.AdamW(model.trainable_parameters(), lr=1e-3, weight_decay=0.0)
    make = lambda: TensorDict({keys.OBS_IMAGE: start, keys.GOAL_IMAGE: goal,  # noqa: E731
                               keys.INSTRUCTION: ["put the red block at the top"]}, batch_size=[1])
    losses = []
    for _ in range(200):
        loss = model.loss(make())
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    first, last = sum(losses[:5]) / 5, sum(losses[-10:]) / 10
    print(f"overfit: initial {first:.3f} final {last:.4f} ({last / first:.1%})")
    assert last < 0.2 * first


def test_save_load_identical(tmp_path, tiny):
    tiny.eval()
    td = batch(2, 320, 160)
    td.set(keys.GOAL_HIDDEN, sample_mask(2, 200, 0.95, torch.Generator().manual_seed(0)))
    ref = tiny(td.clone())
    save_lavaman(tiny, tmp_path / "ckpt")
    cfg = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert cfg["text_encoder"] == "minilm" and cfg["text_dim"] == 384
    from safetensors.torch import load_file

    assert not any(k.startswith("module.0.") for k in load_file(str(tmp_path / "ckpt" / "model.safetensors")))
    loaded = load_lavaman(tmp_path / "ckpt").eval()
    out = loaded(td.clone())
    for k in (keys.FUSED, keys.DECODED, keys.GOAL_PRED):
        assert torch.equal(out.get(k), ref.get(k)), k
    with pytest.raises(FileNotFoundError, match="config"):
        load_lavaman(tmp_path / "nothing")


def _write_tiny_clip(d):
    """A random 2-layer CLIP text model and a small CLIP BPE vocabulary in the standard layout."""
    from transformers import CLIPTextConfig, CLIPTextModel
    from transformers.models.clip.tokenization_clip import bytes_to_unicode

    chars = list(bytes_to_unicode().values())
    merges = [("p", "u"), ("pu", "t</w>"), ("t", "h"), ("th", "e</w>"), ("b", "l"), ("bl", "o"),
              ("blo", "c"), ("bloc", "k</w>"), ("i", "n</w>")]
    vocab = chars + [c + "</w>" for c in chars] + ["".join(m) for m in merges] + ["<|startoftext|>", "<|endoftext|>"]
    d.mkdir(parents=True, exist_ok=True)
    (d / "vocab.json").write_text(json.dumps({t: i for i, t in enumerate(vocab)}))
    (d / "merges.txt").write_text("#version: 0.2\n" + "\n".join(" ".join(m) for m in merges) + "\n")
    cfg = CLIPTextConfig(vocab_size=len(vocab), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                         num_attention_heads=2, max_position_embeddings=77, bos_token_id=len(vocab) - 2,
                         eos_token_id=len(vocab) - 1, pad_token_id=len(vocab) - 1)
    CLIPTextModel(cfg).save_pretrained(str(d))
    return len(vocab)


def test_clip_text_path(tmp_path):
    n_vocab = _write_tiny_clip(tmp_path / "clip")
    enc = CLIPTextEncoder(tmp_path / "clip")
    assert len(enc.tokenizer) == n_vocab and enc.dim == 32
    tok, mask = enc.encode(["put the block in", "put the block in the bowl on the left"])
    assert tok.shape == (2, 77, 32) and mask[0].sum() == 6 and mask[1].sum() > mask[0].sum()
    assert float(tok[0, ~mask[0]].abs().sum()) == 0
    model = make_lavaman("tiny", text_encoder=f"clip:{tmp_path / 'clip'}")
    td = model(batch(2, 64, 64, instr="put the block in"))
    assert td.get(keys.TEXT_TOKENS).shape == (2, 77, 32)
    save_lavaman(model, tmp_path / "ckpt")
    assert load_lavaman(tmp_path / "ckpt").text.spec == f"clip:{tmp_path / 'clip'}"


def test_clip_missing_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "empty_cache"))
    monkeypatch.setattr("huggingface_hub.constants.HF_HUB_CACHE", str(tmp_path / "empty_cache"))
    with pytest.raises(TextEncoderNotFoundError, match="openai/clip-vit-base-patch32.*minilm"):
        make_lavaman("b16", text_encoder="clip")
    with pytest.raises(TextEncoderNotFoundError, match="vocab.json"):
        CLIPTextEncoder(tmp_path)
    # a vocabulary far too small for CLIP (what an empty offline tokenizer looks like) is refused
    _write_tiny_clip(tmp_path / "small")
    (tmp_path / "small" / "vocab.json").write_text(json.dumps({"<|startoftext|>": 0, "<|endoftext|>": 1}))
    (tmp_path / "small" / "merges.txt").write_text("#version: 0.2\n")
    with pytest.raises(TextEncoderNotFoundError, match="only 2 tokens"):
        CLIPTextEncoder(tmp_path / "small")


def test_b16_with_minilm_builds():
    with torch.device("meta"):
        model = make_lavaman("b16", text_encoder="minilm")
    assert model.config.text_dim == 384 and model.config.text_encoder == "minilm"


def test_sincos_interpolation():
    base = sincos_pos_embed(64, (14, 14))
    assert base.shape == (196, 64)
    assert torch.allclose(sincos_pos_embed(64, (14, 14), (14, 14)), base)
    tall = sincos_pos_embed(64, (20, 10), (14, 14))
    assert tall.shape == (200, 64)
    # interpolated coordinates stay inside the base grid's range
    assert torch.all(tall.abs() <= 1)


def test_pixel_spaces_and_norm_pix_targets():
    from lavaman_rl.modules import GoalImageHead, denormalize, normalize, patchify, unpatchify

    img = torch.randint(0, 256, (2, 3, 32, 48), dtype=torch.uint8)
    for kind in ("imagenet", "centered"):
        assert torch.equal(denormalize(normalize(img, kind), kind), img)
    assert torch.equal(unpatchify(patchify(img, 16), 16, (2, 3)), img)
    head = GoalImageHead(8, 16, "centered", norm_pix_loss=True)
    t = head.target(img)
    assert t.shape == (2, 6, 768) and torch.allclose(t.mean(-1), torch.zeros(2, 6), atol=1e-4)
    with pytest.raises(ValueError, match="pixel_norm"):
        normalize(img, "bad")


def test_goal_residual_starts_at_copy_start(tmp_path):
    from lavaman_rl.modules import normalize, patchify

    torch.manual_seed(0)
    model = make_lavaman("tiny", text_encoder=HashText(), image_size=(64, 32), goal_residual=True)
    assert model.config.goal_residual and not make_config("tiny").goal_residual  # paper presets: off
    td = batch(2, 64, 32, seed=1)
    mask = sample_mask(2, 8, 0.75, torch.Generator().manual_seed(0))
    td.set(keys.GOAL_HIDDEN, mask)
    out = model(td.clone())
    start = normalize(td.get(keys.OBS_IMAGE), model.config.pixel_norm)
    assert torch.equal(out.get(keys.GOAL_PRED), start)  # untrained model == copy the start image
    err = (patchify(start, 16) - patchify(normalize(td.get(keys.GOAL_IMAGE), "imagenet"), 16)).pow(2).mean(-1)
    copy_mse = (err * mask).sum() / mask.sum()
    assert torch.allclose(model.loss(td.clone()), copy_mse, rtol=1e-6, atol=0)
    # gradients reach the zero-initialised head; a trained head round-trips through save/load
    model.loss(td.clone()).backward()
    assert model.head.proj.weight.grad.abs().sum() > 0
    with torch.no_grad():
        model.head.proj.weight.normal_(0, 0.02)
        model.head.proj.bias.normal_(0, 0.02)
    model.eval()
    ref = model(td.clone())
    assert not torch.equal(ref.get(keys.GOAL_PRED), start)
    save_lavaman(model, tmp_path / "ckpt")
    assert json.loads((tmp_path / "ckpt" / "config.json").read_text())["goal_residual"] is True
    loaded = load_lavaman(tmp_path / "ckpt", text_encoder=model.text).eval()
    assert loaded.config.goal_residual and loaded.head.residual
    assert torch.equal(loaded(td.clone()).get(keys.GOAL_PRED), ref.get(keys.GOAL_PRED))


def test_goal_residual_rejects_norm_pix_loss():
    from lavaman_rl.modules import GoalImageHead

    with pytest.raises(ValueError, match="goal_residual.*norm_pix_loss"):
        make_lavaman("tiny", text_encoder=HashText(), image_size=(64, 32), goal_residual=True, norm_pix_loss=True)
    with pytest.raises(ValueError, match="norm_pix_loss"):
        GoalImageHead(8, 16, residual=True, norm_pix_loss=True)

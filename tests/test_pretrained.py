"""One model I/O idiom (``modules.pretrained``): ``save_pretrained`` / ``from_pretrained`` round trips for
the backbone, the affordance network, the BC MLP and its codec, and the box head; the layouts written
before it still load; wrong or broken directories are refused with the file named."""

import json

import pytest
import torch
from safetensors.torch import load_file, save_file
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.modules.heads.affordance import (LavaManAffordance, is_affordance_checkpoint, load_affordance,
                                                 save_affordance)
from lavaman_rl.modules.heads.grounding import BoxHead, load_box_head, make_box_head, save_box_head
from lavaman_rl.modules.heads.mlp_policy import ActionCodec, MLPPolicy
from lavaman_rl.modules.lavaman import LavaMan, make_lavaman
from lavaman_rl.train.affordance import build_model

INSTR = ["put the red block in the green bowl"]


def _obs(seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict({keys.OBS_IMAGE: torch.randint(0, 256, (1, 3, 320, 160), dtype=torch.uint8, generator=g),
                       keys.OBS_HEIGHT: torch.rand(1, 1, 320, 160, generator=g), keys.INSTRUCTION: INSTR}, [1])


def _same_state(a: torch.nn.Module, b: torch.nn.Module):
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_backbone_round_trip_and_config_names_its_type(tmp_path):
    torch.manual_seed(0)
    model = make_lavaman("tiny", "minilm", (64, 32)).eval()
    model.save_pretrained(tmp_path / "bb")
    assert json.loads((tmp_path / "bb" / "config.json").read_text())["model_type"] == "LavaMan"
    again = LavaMan.from_pretrained(tmp_path / "bb").eval()
    _same_state(model, again)
    td = TensorDict({keys.OBS_IMAGE: torch.randint(0, 256, (1, 3, 64, 32), dtype=torch.uint8),
                     keys.INSTRUCTION: INSTR}, [1])
    torch.manual_seed(1)
    a = model(td.clone()).get(keys.GOAL_PRED)
    torch.manual_seed(1)
    b = again(td.clone()).get(keys.GOAL_PRED)
    assert torch.equal(a, b)


def test_shipped_weights_load_by_name():
    model = LavaMan.from_pretrained("tiny-tabletop")
    assert isinstance(model, LavaMan) and model.config.preset == "tiny"
    with pytest.raises(FileNotFoundError, match="neither a directory nor a shipped model name"):
        LavaMan.from_pretrained("tiny-nowhere")


def test_affordance_round_trip_gives_the_same_maps(tmp_path):
    torch.manual_seed(0)
    model = build_model(None, "tiny", image_size=(160, 80), model_overrides={"goal_residual": True}, map_stride=2).eval()
    save_affordance(model, tmp_path / "ckpt")
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["backbone", "config.json", "model.safetensors"]
    assert is_affordance_checkpoint(tmp_path / "ckpt") and not is_affordance_checkpoint(tmp_path / "ckpt" / "backbone")
    again = load_affordance(tmp_path / "ckpt").eval()
    _same_state(model, again)
    with torch.no_grad():
        a, b = model(_obs()), again(_obs())
    assert torch.equal(a.get(keys.AFFORD_PLACE), b.get(keys.AFFORD_PLACE))


def test_affordance_checkpoints_of_the_earlier_layout_still_load(tmp_path):
    torch.manual_seed(0)
    model = build_model(None, "tiny", image_size=(160, 80), model_overrides={"goal_residual": True}).eval()
    d = model.save_pretrained(tmp_path / "old")
    cfg = json.loads((d / "config.json").read_text())  # rewrite as head.json + head.safetensors
    (d / "head.json").write_text(json.dumps({**cfg["head"], "freeze_backbone": cfg["freeze_backbone"],
                                             "backbone_size": cfg["backbone_size"]}))
    save_file(load_file(str(d / "model.safetensors")), str(d / "head.safetensors"))
    (d / "config.json").unlink()
    (d / "model.safetensors").unlink()
    assert is_affordance_checkpoint(d)
    again = LavaManAffordance.from_pretrained(d).eval()
    _same_state(model, again)


def test_a_directory_of_another_model_type_is_refused(tmp_path):
    make_lavaman("tiny", "minilm", (64, 32)).save_pretrained(tmp_path / "bb")
    with pytest.raises(ValueError, match="holds a 'LavaMan', not a 'BoxHead'"):
        BoxHead.from_pretrained(tmp_path / "bb")
    with pytest.raises(FileNotFoundError, match="no affordance checkpoint"):
        load_affordance(tmp_path / "nowhere")


def test_box_head_round_trip_and_earlier_layout(tmp_path):
    torch.manual_seed(0)
    head = make_box_head(32, hidden=16, heads=4, text_width=24)
    save_box_head(head, tmp_path / "new")
    again = load_box_head(tmp_path / "new")
    _same_state(head, again)
    # the layout before save_pretrained
    old = tmp_path / "old"
    old.mkdir()
    (old / "box_head.json").write_text(json.dumps({"width": 32, "hidden": 16, "heads": 4, "text_width": 24}))
    save_file({k: v.contiguous() for k, v in head.module.state_dict().items()}, str(old / "box_head.safetensors"))
    _same_state(head, load_box_head(old))
    td = TensorDict({keys.FUSED: torch.randn(2, 5, 32), keys.FUSED_TEXT: torch.randn(2, 3, 24),
                     keys.TEXT_VALID: torch.ones(2, 3, dtype=torch.bool)}, [2])
    assert torch.equal(head(td.clone()).get(keys.GROUNDING_PRED), again(td.clone()).get(keys.GROUNDING_PRED))


def test_bc_policy_and_codec_round_trip(tmp_path):
    torch.manual_seed(0)
    mlp = MLPPolicy(16, state_dim=3, action_dim=4, hidden=(8, 8), state_index=[0, 2, 4]).eval()
    codec = ActionCodec(4, residual_dims=2).fit(torch.randn(50, 4), torch.randn(50, 5))
    mlp.save_pretrained(tmp_path / "mlp")
    codec.save_pretrained(tmp_path / "codec")
    mlp2, codec2 = MLPPolicy.from_pretrained(tmp_path / "mlp").eval(), ActionCodec.from_pretrained(tmp_path / "codec")
    _same_state(mlp, mlp2)
    _same_state(codec, codec2)
    emb, state = torch.randn(2, 16), torch.randn(2, 5)
    assert torch.equal(codec(mlp(emb, state), state), codec2(mlp2(emb, state), state))
    assert not torch.equal(codec2.scale, torch.ones(4))  # the fitted statistics came back


def test_corrupt_weights_name_the_file(tmp_path):
    d = make_box_head(32).module.save_pretrained(tmp_path / "box")
    (d / "model.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ValueError, match="box/model.safetensors.*corrupt"):
        BoxHead.from_pretrained(d)


def test_a_model_class_must_say_how_to_rebuild_itself():
    from lavaman_rl.modules.pretrained import Pretrained

    class NoConfig(Pretrained, torch.nn.Module):
        pass

    with pytest.raises(TypeError, match="from_config.*pretrained_config"):
        NoConfig()


def test_weights_missing_a_saved_tensor_are_refused_but_the_text_tower_is_not_expected(tmp_path):
    d = make_lavaman("tiny", "minilm", (64, 32)).save_pretrained(tmp_path / "bb")
    state = load_file(str(d / "model.safetensors"))
    assert not any(k.startswith("module.0.") for k in state)  # the frozen text tower is not saved...
    LavaMan.from_pretrained(d)  # ...and not expected back
    dropped = sorted(state)[0]
    save_file({k: v for k, v in state.items() if k != dropped}, str(d / "model.safetensors"))
    with pytest.raises(ValueError, match=f"do not match its config: missing \\['{dropped}'\\]"):
        LavaMan.from_pretrained(d)

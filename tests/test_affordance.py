"""Affordance head, labels and augmentation, pixel ↔ pose, fine-tuning + evaluation end to end, results."""

import json
import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.envs.tabletop.camera import HEIGHT_PX, WIDTH_PX, pix_to_xyz, xyz_to_pix
from lavaman_rl.modules.heads.affordance_policy import AffordancePolicy, pose_labels
from lavaman_rl.workspace import pixels_to_xyz, xy_to_pixels
from scenes import blocks
from lavaman_rl.evaluate.tables import markdown_tables, plot_results, summarise, validate_results
from lavaman_rl.modules.heads.affordance import (
    AffordanceHead,
    AffordanceHeadConfig,
    bin_yaw,
    rotation_bin,
    upsample_factors,
)
from lavaman_rl.train.augment import augment_batch, transform_pixels, warp

torch.set_num_threads(2)
H, W = HEIGHT_PX, WIDTH_PX


def _blob_batch(b: int, seed: int = 0):
    """Images with a red square at the pick label and a green one at the place label, and the generator
    they were drawn from (``tests/scenes.blocks``)."""
    g = torch.Generator().manual_seed(seed)
    return (*blocks(b, H, W, margin=10, pick_half=3, place_half=3, pick_height=0.05, generator=g), g)


def test_augmented_labels_point_at_the_same_object_pixel():
    img, hgt, pick, place, g = _blob_batch(24)
    a_img, a_hgt, (p1, p2), angle = augment_batch(img, hgt, [pick, place], generator=g)
    assert a_img.dtype == torch.uint8 and a_img.shape == img.shape and a_hgt.shape == hgt.shape
    assert (angle.abs() > 1e-3).sum() >= 20  # almost every sample was really transformed
    for i in range(len(img)):
        assert a_img[i, :, p1[i, 0], p1[i, 1]].tolist() == [255, 0, 0]
        assert a_hgt[i, 0, p1[i, 0], p1[i, 1]] == pytest.approx(0.05)
        assert a_img[i, :, p2[i, 0], p2[i, 1]].tolist() == [0, 255, 0]
        for p in (p1[i], p2[i]):
            assert 0 <= p[0] < H and 0 <= p[1] < W


def test_warp_rotation_matches_the_label_transform():
    from lavaman_rl.train.augment import se2_matrix

    img, hgt, pick, _, _ = _blob_batch(1, seed=3)
    m = se2_matrix(torch.tensor([math.pi / 2]), torch.tensor([[W / 2, H / 2]]), torch.zeros(1, 2))
    moved = transform_pixels(pick, m).round().long()
    out = warp(img, m)
    if 0 <= moved[0, 0] < H and 0 <= moved[0, 1] < W:
        assert out[0, 0, moved[0, 0], moved[0, 1]] == 255
    ident = se2_matrix(torch.zeros(1), torch.zeros(1, 2), torch.zeros(1, 2))
    assert torch.equal(warp(img, ident), img)


def test_head_maps_shapes_and_normalisation():
    assert upsample_factors(16) == [2, 2, 2, 2] and upsample_factors(8) == [2, 2, 2, 1]
    cfg = AffordanceHeadConfig(decoder_width=32, cell_size=16, channels=(16, 16, 8, 8))
    head = AffordanceHead(cfg)
    b = 3
    td = TensorDict(
        {
            keys.DECODED: torch.randn(b, (H // 16) * (W // 16), 32),
            keys.OBS_IMAGE: torch.randint(0, 256, (b, 3, H, W), dtype=torch.uint8),
            keys.OBS_HEIGHT: torch.rand(b, 1, H, W) * 0.1,
            keys.GOAL_PRED: torch.randn(b, 3, H // 2, W // 2),  # any size: resized to the map
        },
        [b],
    )
    with torch.no_grad():
        head(td)
    pick, place = td[keys.AFFORD_PICK], td[keys.AFFORD_PLACE]
    assert pick.shape == (b, H, W) and place.shape == (b, 36, H, W)
    assert torch.allclose(torch.softmax(pick.reshape(b, -1), -1).sum(-1), torch.ones(b))
    assert torch.allclose(torch.softmax(place.reshape(b, -1), -1).sum(-1), torch.ones(b))
    # the place map follows the pick it is conditioned on
    td2 = td.clone()
    td2[keys.AFFORD_PICK_PIX] = (td[keys.AFFORD_PICK_PIX] + 40) % torch.tensor([H, W])
    with torch.no_grad():
        head(td2)
    assert not torch.allclose(td2[keys.AFFORD_PLACE], place)
    k_rc = AffordanceHead.argmax_place(place)
    flat = place.reshape(b, -1).argmax(-1)
    assert torch.equal(k_rc[:, 0] * H * W + k_rc[:, 1] * W + k_rc[:, 2], flat)
    with pytest.raises(ValueError, match="decoded"):
        head(TensorDict({**td.select(keys.OBS_IMAGE, keys.OBS_HEIGHT).to_dict(), keys.DECODED: torch.randn(b, 7, 32)}, [b]))


def test_pixel_pose_round_trip_and_rotation_bins():
    g = torch.Generator().manual_seed(0)
    pix = torch.stack([torch.randint(0, H, (50,), generator=g), torch.randint(0, W, (50,), generator=g)], -1)
    height = torch.rand(50, 1, H, W) * 0.2
    xyz = pixels_to_xyz(pix, height)
    assert torch.equal(xy_to_pixels(xyz), pix)
    for i in range(5):  # agrees with the env camera helpers
        ref = pix_to_xyz(pix[i].tolist(), height[i].numpy())
        assert np.allclose(xyz[i].numpy(), ref, atol=1e-6)
        assert xyz_to_pix(ref) == tuple(pix[i].tolist())
    k = torch.arange(36)
    assert torch.equal(rotation_bin(bin_yaw(k)), k)
    assert rotation_bin(torch.tensor([-math.radians(10)])).item() == 35
    pick = torch.tensor([[0.5, 0.0, 0.3]])
    place = torch.tensor([[0.4, 0.2, 0.3 + math.radians(40)]])
    pp, qp, rot = pose_labels(pick, place)
    assert rot.item() == 4 and torch.equal(qp, xy_to_pixels(place))
    with pytest.raises(ValueError, match="pick"):
        pose_labels(torch.zeros(2, 2), place)


def test_results_schema_tables_and_png(tmp_path):
    res = summarise({"put-block-in-bowl": [1.0, 0.5], "packing-objects-seq": [0.0, 1.0]},
                    {"put-block-in-bowl": [True, False], "packing-objects-seq": [False, True]})
    validate_results(res)
    assert res["put-block-in-bowl"] == {"score": 75.0, "success_rate": 0.5, "n_episodes": 2}
    assert res["average"]["score"] == pytest.approx(62.5) and res["average"]["n_tasks"] == 2
    scratch = summarise({"put-block-in-bowl": [0.0, 0.5]}, {"put-block-in-bowl": [False, False]})
    md = markdown_tables({"LaVA-Man": res, "No pre-training": scratch})
    assert "Put block in bowl" in md and "Packing obj-seq" in md and "| No pre-training | 25.0 |" in md
    assert "paper Table 1" in md and "paper Table 2" in md
    bad = json.loads(json.dumps(res))
    bad["put-block-in-bowl"]["success_rate"] = 3.0
    with pytest.raises(ValueError, match="success_rate"):
        validate_results(bad)
    del bad["average"]
    with pytest.raises(ValueError, match="average"):
        validate_results(bad)
    plot_results({"a": res, "b": scratch}, tmp_path / "r.png", curves={"a": [(1, 3.0), (2, 2.0)]})
    assert (tmp_path / "r.png").stat().st_size > 1000


def test_bootstrap_interval_covers_the_mean_and_separates_good_from_bad():
    from lavaman_rl.evaluate.tables import bootstrap_interval

    assert bootstrap_interval([100.0] * 20) == (100.0, 100.0)
    g = np.random.default_rng(0)
    good, bad = (100.0 * g.binomial(1, 0.8, 50)).tolist(), (100.0 * g.binomial(1, 0.3, 50)).tolist()
    lo_g, hi_g = bootstrap_interval(good)
    lo_b, hi_b = bootstrap_interval(bad)
    assert lo_g <= np.mean(good) <= hi_g and lo_b <= np.mean(bad) <= hi_b
    assert hi_b < lo_g  # 50 episodes tell an 80 % policy from a 30 % one
    # the width shrinks like 1/sqrt(n): about 2 · 1.96 · sd / sqrt(n)
    many = (100.0 * g.binomial(1, 0.5, 400)).tolist()
    lo, hi = bootstrap_interval(many)
    assert hi - lo == pytest.approx(2 * 1.96 * np.std(many) / np.sqrt(400), rel=0.15)
    few = bootstrap_interval(many[:25])
    assert few[1] - few[0] > 3 * (hi - lo)
    with pytest.raises(ValueError, match="non-empty"):
        bootstrap_interval([])


def test_finetune_then_evaluate_one_episode(tmp_path):
    from lavaman_rl.data.collect import collect_oracle_demos
    from lavaman_rl.train.finetune_eval import finetune_and_evaluate
    from lavaman_rl.modules import make_lavaman, save_lavaman
    from lavaman_rl.core.checkpoint import list_checkpoints
    from lavaman_rl.core.metrics_log import read_metrics
    from lavaman_rl.data.affordance_samples import AffordanceDemos
    from lavaman_rl.train.affordance import FinetuneConfig

    store = collect_oracle_demos("put-block-in-bowl", "train", 2, tmp_path / "demos", progress=False)
    assert len(store) == 2 and store.seeds() <= {0, 2, 4, 6}
    data = AffordanceDemos([store])
    assert len(data) >= 2 and data.rot.min() >= 0 and data.rot.max() < 36
    # a "pretraining checkpoint" in the save_lavaman format, as the pretraining recipe writes it
    # (patch 8 on 160x80 maps, as the main job pretrains; the backbone then sees the half-size image)
    save_lavaman(make_lavaman("tiny", image_size=(160, 80), patch_size=8), tmp_path / "pretrained")
    cfg = FinetuneConfig(steps=2, batch_size=2, save_every=1, log_every=1, warmup_steps=1)
    res = finetune_and_evaluate("lavaman", ["put-block-in-bowl"], [store], tmp_path / "run", cfg,
                                init=str(tmp_path / "pretrained"), n_val=1, n_test=1, rrd_path=tmp_path / "eval.rrd",
                                progress=False)
    validate_results(res)
    assert res["put-block-in-bowl"]["n_episodes"] == 1 and res["checkpoint"].startswith("step_")
    lo, hi = res["put-block-in-bowl"]["score_interval"]  # one episode: the interval is its score
    assert lo == hi == res["put-block-in-bowl"]["score"]
    assert [c.name for c in list_checkpoints(tmp_path / "run" / "checkpoints")] == ["step_000001", "step_000002"]
    m = read_metrics(tmp_path / "run")
    assert [r["step"] for r in m] == [1, 2] and all(math.isfinite(r["loss"]) for r in m)
    assert json.loads((tmp_path / "run" / "results.json").read_text())["average"]["n_tasks"] == 1
    assert set(json.loads((tmp_path / "run" / "val.json").read_text())) == {"step_000001", "step_000002"}
    from lavaman_rl.core.precision import cpu_has_bf16

    # amp=auto records the precision it ran: bf16 only where the CPU has native bf16 matmuls
    assert json.loads((tmp_path / "run" / "finetune_config.json").read_text())["autocast"] == (
        "bf16" if cpu_has_bf16() else "fp32")
    from lavaman_rl.viz.rerun_log import entities

    logged = entities(tmp_path / "eval.rrd")
    for e in ("image", "instruction", "pick_heatmap", "place_heatmap", "goal_pred", "image/actions",
              "world/actions", "world/points", "reward", "success", "episode_reward", "episode_success"):
        assert f"/lavaman/{e}" in logged, e
    # resume: a finished run trains no further and reuses its results
    again = finetune_and_evaluate("lavaman", ["put-block-in-bowl"], [store], tmp_path / "run", cfg,
                                  init=str(tmp_path / "pretrained"), n_val=1, n_test=1, progress=False)
    assert again == json.loads((tmp_path / "run" / "results.json").read_text())
    assert len(read_metrics(tmp_path / "run")) == 2


def test_policy_is_deterministic_and_accepts_env_observations():
    from lavaman_rl.envs.tabletop import TabletopEnv
    from lavaman_rl.train.affordance import build_model

    policy = AffordancePolicy(build_model(None, "tiny"))
    env = TabletopEnv("put-block-in-bowl", split="test")
    env.set_seed(10001)
    obs = env.reset()
    a = policy(obs.clone())
    b = policy(obs.clone())
    env.close()
    assert a[keys.ACTION_PICK].shape == (3,) and a[keys.ACTION_PLACE].dtype == torch.float32
    assert torch.equal(a[keys.ACTION_PICK], b[keys.ACTION_PICK]) and torch.equal(a[keys.ACTION_PLACE], b[keys.ACTION_PLACE])
    assert a[keys.AFFORD_PLACE].shape == (36, H, W)

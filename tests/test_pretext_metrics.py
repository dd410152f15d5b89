"""Pretext metrics tell imagining from copying: an oracle that moves the right patch beats
copy-start on the changed patches and localises the change; a copier does not; the changed-patch
loss weighting and the shipped-weights loader."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.data.pairs import PairDataset, PairWriter
from lavaman_rl.instructions import instructions_of
from lavaman_rl.evaluate import pretext_metrics as pretext
from lavaman_rl.modules import GoalImageHead, changed_patches, normalize, patchify
from lavaman_rl.modules.masking import GoalMasker

H, W, P = 64, 32, 16  # 4 x 2 patches


def _scene(rng, block_xy):
    img = np.full((H, W, 3), 90, np.uint8)
    img += rng.integers(0, 8, size=img.shape, dtype=np.uint8)  # a textured table
    y, x = block_xy
    img[y:y + 10, x:x + 10] = (220, 40, 40)
    return img


@pytest.fixture(scope="module")
def moved_pairs(tmp_path_factory):
    """Pairs where a red block moves from one patch to another; the instruction names the target."""
    root = tmp_path_factory.mktemp("moved")
    rng = np.random.default_rng(0)
    spots = {"top": (3, 3), "bottom": (51, 19)}
    with PairWriter(root) as w:
        for i in range(12):
            src, dst = ("top", "bottom") if i % 2 else ("bottom", "top")
            bg = rng.integers(0, 2**31)
            start = _scene(np.random.default_rng(bg), spots[src])
            goal = _scene(np.random.default_rng(bg), spots[dst])
            w.add(start, goal, f"move the red block to the {dst}", source="synthetic")
    return root


class OracleModel(torch.nn.Module):
    """Predicts the true goal when given the pair's own instruction (the side where the red block
    ends up), and copies the start image otherwise."""

    def __init__(self):
        super().__init__()
        self.head = GoalImageHead(8, P, residual=True)
        self.masker = GoalMasker(P, 0.5)
        self.config = type("C", (), {"patch_size": P})()

    def forward(self, td):
        start, goal = td.get(keys.OBS_IMAGE), td.get(keys.GOAL_IMAGE)
        red = (goal[:, 0].float() > 200) & (goal[:, 1].float() < 80)
        want = ["top" if t else "bottom" for t in red[:, :H // 2].flatten(1).any(1).tolist()]
        ok = torch.tensor([t.endswith(w_) for t, w_ in zip(instructions_of(td), want)])
        img = normalize(torch.where(ok[:, None, None, None], goal, start))
        td.set(keys.GOAL_PATCH_PRED, patchify(img, P))
        td.set(keys.GOAL_PRED, img)
        return td


def test_changed_patches_marks_the_moved_block(moved_pairs):
    ds = PairDataset(moved_pairs)
    x = ds[0]
    ch = changed_patches(x[keys.OBS_IMAGE][None], x[keys.GOAL_IMAGE][None], P)
    assert ch.shape == (1, 8)
    assert ch.sum() == 2  # the block's old and new patch, nothing of the textured table


def test_oracle_beats_copy_start_and_localises(moved_pairs, tmp_path):
    ds = PairDataset(moved_pairs)
    res = pretext.evaluate_pretext(OracleModel(), ds, tmp_path / "oracle", batch_size=4, seed=0)
    assert res["changed_model_mse"] == pytest.approx(0.0, abs=1e-9)
    assert res["changed_copy_start_mse"] > 0.1
    assert res["changed_gain_vs_copy_start"] == pytest.approx(1.0)
    lo, hi = res["changed_gain_vs_copy_start_ci95"]
    assert lo == pytest.approx(1.0) and hi == pytest.approx(1.0)
    # a wrong instruction (shuffled: the other target) or none makes the oracle copy
    assert res["changed_shuffled_instruction_mse"] > 0.1 and res["changed_empty_instruction_mse"] > 0.1
    assert res["loc_model"] == pytest.approx(1.0)
    assert res["loc_chance"] < 0.9
    assert (tmp_path / "oracle" / "grid.png").is_file() and (tmp_path / "oracle" / "pretext.rrd").is_file()


def test_negative_controls_fail_the_target_the_oracle_meets(moved_pairs):
    """Blurring, averaging or shifting the start cannot imagine where the block goes: on the same pairs
    and masks every control misses the changed-patch targets that the oracle meets."""
    ds = PairDataset(moved_pairs)
    res = pretext.evaluate_pretext(OracleModel(), ds, None, batch_size=4, seed=0)
    assert res["targets"]["model"]
    assert res["targets"]["controls_fail"] == {n: True for n in pretext.CONTROLS}
    for n in pretext.CONTROLS:  # scored like the model: on every hidden patch and on the changed ones
        assert res[f"changed_{n}_mse"] > res["changed_model_mse"] and res[f"{n}_mse"] > 0
    assert res["targets"]["whole_hidden_no_worse_than_copy_start"]
    rows = {ln.split("|")[1].strip(): ln.split("|")[-2].strip() for ln in pretext.summary_table(res).splitlines()[2:]}
    assert rows["model"] == "yes" and all(rows[n] == "no" for n in pretext.CONTROLS)


def test_control_images_do_what_they_say():
    img = torch.zeros(1, 3, 16, 16, dtype=torch.uint8)
    img[..., 8:, 8:] = 200
    c = pretext.control_images(img)
    assert torch.all(c["mean_colour"] == 50)  # a quarter of the image at 200
    assert c["shifted_start"][0, 0, 8 + pretext.SHIFT_PX, 8 + pretext.SHIFT_PX] == 200
    assert c["shifted_start"][0, 0, 8, 8] == 0  # the bright corner moved right and down
    assert 0 < int(c["blurred_start"][0, 0, 8, 8]) < 200  # the edge is smeared


def test_precision_at_k_against_hand_count():
    score = torch.tensor([[0.9, 0.1, 0.8, 0.0], [0.0, 0.5, 0.4, 0.3]])
    truth = torch.tensor([[True, False, False, True], [False, False, False, False]])
    valid = torch.tensor([[True, True, True, True], [True, True, True, True]])
    prec, k = pretext.precision_at_k(score, truth, valid)
    assert k.tolist() == [2, 0]
    assert prec[0] == pytest.approx(0.5) and torch.isnan(prec[1])  # top-2 = {0, 2}: one hit


def test_changed_weight_upweights_changed_patches(moved_pairs):
    ds = PairDataset(moved_pairs)
    x = ds[0]
    start, goal = x[keys.OBS_IMAGE][None], x[keys.GOAL_IMAGE][None]
    copy = patchify(normalize(start), P)
    td = TensorDict({keys.OBS_IMAGE: start, keys.GOAL_IMAGE: goal, keys.GOAL_PATCH_PRED: copy,
                     keys.GOAL_HIDDEN: torch.ones(1, 8, dtype=torch.bool)}, batch_size=[1])
    plain = GoalImageHead(8, P).loss(td)
    weighted = GoalImageHead(8, P, changed_weight=9.0).loss(td)
    # copy-start errs only on the 2 changed of 8 patches: weights 10 vs 1 raise the mean error
    err = (copy - GoalImageHead(8, P).target(goal)).pow(2).mean(-1)[0]
    assert float(plain) == pytest.approx(float(err.mean()), rel=1e-5)
    assert float(weighted) == pytest.approx(float(err.sum() * 10 / (2 * 10 + 6)), rel=1e-5)


@pytest.mark.parametrize("name", ["tiny-tabletop", "tiny-tabletop-no-language"])
def test_shipped_weights_load_by_name_and_imagine(tmp_path, name):
    """``load_lavaman(name)`` returns the committed weights, and on freshly generated val-split
    put-block-in-bowl pairs they beat copying the start image on the changed patches."""
    from safetensors.torch import load_file

    from lavaman_rl.modules import load_lavaman
    from lavaman_rl.modules.zoo import shipped_dir
    from lavaman_rl.data.sim_pairs import generate_sim_pairs

    model = load_lavaman(name).eval()
    stored = load_file(str(shipped_dir(name) / "model.safetensors"))
    state = model.state_dict()
    assert all(torch.equal(state[k], v) for k, v in stored.items())
    with pytest.raises(FileNotFoundError, match="shipped model name"):
        load_lavaman("no-such-model")
    generate_sim_pairs(tmp_path / "pairs", tmp_path / "demos", {"put-block-in-bowl": 12}, seed=100000, split="val",
                       purpose="pretext_heldout")
    ds = PairDataset(tmp_path / "pairs", image_size=tuple(model.config.image_size))
    res = pretext.evaluate_pretext(model, ds, None, batch_size=8, seed=0)
    assert res["n_pairs_with_change"] >= 10
    assert res["changed_model_mse"] < res["changed_copy_start_mse"]
    assert res["loc_model"] > res["loc_chance"]


def test_shipped_mae_weights_rebuild_hidden_patches(tmp_path):
    """``tiny-tabletop-mae`` (the plain single-image MAE row) rebuilds the hidden 75 % of held-out
    start images from their visible patches better than filling every hidden patch with the mean
    visible patch, and the metric separates it from the same network randomly initialised."""
    from lavaman_rl.data.sim_pairs import generate_sim_pairs
    from lavaman_rl.modules import load_lavaman, random_like

    generate_sim_pairs(tmp_path / "pairs", tmp_path / "demos", {"put-block-in-bowl": 6}, seed=100000, split="val",
                       purpose="pretext_heldout")
    mae = load_lavaman("tiny-tabletop-mae").eval()
    ds = PairDataset(tmp_path / "pairs", image_size=tuple(mae.config.image_size))
    res = pretext.mae_reconstruction(mae, ds)
    assert res["n_images"] == len(ds) >= 6 and res["gain"] > 0.2, res
    assert pretext.mae_reconstruction(random_like(mae, 0), ds)["gain"] < res["gain"] - 0.2

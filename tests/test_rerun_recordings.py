"""Rerun recordings read back: each file carries its blueprint, whose views all point at logged entities;
instructions are plain strings; a tabletop episode ends with its final observation and totals at its
last step; pretext metrics are scalars; kitchen episodes sit at ``backbone/task/seed/episode``."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from tensordict import NonTensorData, NonTensorStack, TensorDict

rr = pytest.importorskip("rerun")
import rerun.blueprint as rrb  # noqa: E402

from lavaman_rl import keys  # noqa: E402
from lavaman_rl.data.pairs import PairDataset, PairWriter, collate_pairs  # noqa: E402
from lavaman_rl.instructions import instructions_of  # noqa: E402
from lavaman_rl.modules import GoalImageHead, normalize, patchify  # noqa: E402
from lavaman_rl.modules.masking import GoalMasker  # noqa: E402
from lavaman_rl.instructions import plain_text, plain_texts  # noqa: E402
from lavaman_rl.viz import blueprints  # noqa: E402
from lavaman_rl.viz.rerun_log import RerunLog, entities  # noqa: E402

INSTRUCTION = "put the red block in the bowl"


# -- readers ---------------------------------------------------------------------------------------
def blueprint_view_count(path: Path) -> int:
    """Views in the blueprint stores of an ``.rrd`` (``rerun rrd print``); fails without an active blueprint."""
    import rerun_cli

    out = subprocess.run([str(Path(rerun_cli.__file__).parent / "rerun"), "rrd", "print", str(path)],
                         capture_output=True, text=True, check=True).stdout
    assert "kind: Blueprint" in out and re.search(r"BlueprintActivationCommand\(.*make_active: true", out), out[:2000]
    return len(re.findall(r" - /view/[0-9a-f-]+ - columns: \[[^\]]*ViewClass", out))


def rows(path: Path, index: str = "step") -> list[dict]:
    """Every row of a recording on ``index``: ``{timeline: value, "<entity>:<Component>": [values] | None}``."""
    table = rr.dataframe.load_recording(str(path)).view(index=index, contents="/**").select().read_all()
    return table.drop_columns([n for n in table.column_names if n.startswith("log_")]).to_pylist()


def texts(table: list[dict]) -> list[str]:
    return [t for r in table for k, v in r.items() if k.endswith(":Text") and v for t in v]


def views(part) -> list:
    if isinstance(part, rrb.Blueprint):
        part = part.root_container
    return [part] if isinstance(part, rrb.View) else [v for c in part.contents for v in views(c)]


def check_layout(path: Path, blueprint: rrb.Blueprint) -> None:
    """The file holds ``blueprint`` (as many views), whose views have unique names and show logged entities."""
    names = blueprints.view_names(blueprint)
    assert len(set(names)) == len(names) and all(names)
    assert blueprint_view_count(path) == len(names)
    logged = entities(path)
    for v in views(blueprint):
        origin = "/" + str(v.origin).strip("/")
        assert any(e == origin or e.startswith(origin.rstrip("/") + "/") for e in logged), (v.name, origin)
        if isinstance(v.contents, list):
            for c in v.contents:
                assert "/" + c.replace("$origin", origin).strip("/") in logged, (v.name, c)


# -- plain text ------------------------------------------------------------------------------------
def test_plain_text_of_every_tensordict_form():
    td = TensorDict({keys.INSTRUCTION: INSTRUCTION}, [])
    assert isinstance(td.get(keys.INSTRUCTION), NonTensorData)
    assert plain_text(td.get(keys.INSTRUCTION)) == INSTRUCTION and type(plain_text(np.str_(INSTRUCTION))) is str
    one = TensorDict({keys.INSTRUCTION: NonTensorStack(NonTensorData(INSTRUCTION))}, [1])
    assert plain_text(one.get(keys.INSTRUCTION)) == INSTRUCTION and instructions_of(one) == [INSTRUCTION]
    assert plain_text(NonTensorData(INSTRUCTION, batch_size=[3])) == INSTRUCTION  # broadcast over a rollout
    batch = NonTensorStack(NonTensorStack("a", "b"), NonTensorStack("c", "d"))
    assert plain_texts(batch) == ["a", "b", "c", "d"] and plain_texts(["a", ("b",)]) == ["a", "b"]
    for bad in (3, None, torch.zeros(2), ["a", 1], b"bytes"):
        with pytest.raises(TypeError, match="expected text"):
            plain_texts(bad)
    with pytest.raises(ValueError, match="one string"):
        plain_text(["a", "b"])
    with pytest.raises(ValueError, match="one string"):
        plain_text([])


def test_blueprint_names_are_explicit_and_unique():
    two = blueprints.tabletop_blueprint(["lavaman", "scratch"])
    names = blueprints.view_names(two)
    assert len(names) == 2 * 9 and len(set(names)) == len(names)
    assert "goal image predicted by scratch" in names
    assert names == blueprints.view_names(blueprints.tabletop_blueprint(["lavaman", "scratch"]))  # stable
    eps = [blueprints.KitchenEpisode(t, b, f"{b}/{t}/seed0/ep0", f"{b}, seed 0, ep0") for t in ("slide_door", "turn_knob")
           for b in ("pretrained", "random")]
    kitchen = blueprints.view_names(blueprints.kitchen_blueprint(eps))
    assert len(kitchen) == 4 * 3 + 2 * 2 and len(set(kitchen)) == len(kitchen)
    with pytest.raises(ValueError, match="unique names"):
        blueprints.kitchen_blueprint(eps + eps[:1])


# -- tabletop evaluation ---------------------------------------------------------------------------
class OracleMaps:
    """The env's oracle as an ``AffordancePolicy`` stand-in: one-hot maps at its pick and place pixels,
    the observation as the predicted goal image; ``stride`` > 1 writes maps of one cell per stride ×
    stride pixels (a ``map_stride`` head's)."""

    def __init__(self, env, stride: int = 1):
        self.env = env
        self.stride = stride
        self.model = SimpleNamespace(backbone=SimpleNamespace(head=SimpleNamespace(to_uint8=lambda x: x.to(torch.uint8))))

    def __call__(self, td):
        from lavaman_rl.workspace import xy_to_pixels

        td.update(self.env.oracle())
        s = self.stride
        h, w = td.get(keys.OBS_IMAGE).shape[-2:]
        pick, place = (xy_to_pixels(td.get(k)[None])[0] for k in (keys.ACTION_PICK, keys.ACTION_PLACE))
        pick_map, place_map = torch.zeros(h // s, w // s), torch.zeros(2, h // s, w // s)
        pick_map[pick[0] // s, pick[1] // s] = place_map[0, place[0] // s, place[1] // s] = 10.0
        td.update({keys.AFFORD_PICK: pick_map, keys.AFFORD_PLACE: place_map, keys.AFFORD_PICK_PIX: pick,
                   keys.AFFORD_PLACE_PIX: place, keys.GOAL_PRED: td.get(keys.OBS_IMAGE).float()})
        return td


@pytest.mark.parametrize("stride", [1, 2])
def test_tabletop_episodes_end_with_final_observation_and_totals(tmp_path, one_thread, stride):
    """Also with half-resolution maps (stride 2): the recorder draws them over the full-size image."""
    from lavaman_rl.envs.tabletop import TabletopEnv
    from lavaman_rl.evaluate.tabletop import run_episode
    from lavaman_rl.viz.rerun_tabletop import TabletopRecorder

    env = TabletopEnv("put-block-in-bowl", split="test")
    rec = TabletopRecorder(tmp_path / "eval.rrd")
    policy = OracleMaps(env, stride)
    results = [run_episode(env, policy, 10001, rec, "lavaman", "put-block-in-bowl"),
               run_episode(env, policy, 10003, rec, "lavaman", "put-block-in-bowl", max_steps=1)]
    env.close()
    rec.close()
    path = tmp_path / "eval.rrd"
    check_layout(path, blueprints.tabletop_blueprint(["lavaman"]))
    table = rows(path)
    timelines = sorted(k for k in table[0] if ":" not in k)
    assert timelines == ["step", "step_in_episode", "trial"]  # the 0.23 viewer opens the first: step

    said = texts(table)  # instructions, episode log lines, marker labels
    assert said and all(isinstance(t, str) and "NonTensor" not in t and "batch_size" not in t for t in said)
    instructions = {t for r in table for t in r["/lavaman/instruction:Text"] or []}
    starts = [t for t in said if t.startswith("start: ")]
    assert len(starts) == 2 and all(any(t.endswith(": " + i) for i in instructions) for t in starts)
    for trial, res in enumerate(results):
        mine = [r for r in table if r["trial"] == trial]
        assert [r["step_in_episode"] for r in mine] == list(range(res["steps"] + 1))  # T actions, then the end
        last = mine[-1]
        assert last["/lavaman/image:Blob"] is not None and last["/lavaman/reward:Scalar"] is None  # final observation
        assert last["/lavaman/episode_reward:Scalar"] == [pytest.approx(res["total_reward"])]
        assert last["/lavaman/episode_success:Scalar"] == [float(res["success"])]
        assert all(r["/lavaman/episode_reward:Scalar"] is None for r in mine[:-1])
        assert all(r["/lavaman/image:Blob"] is not None and r["/lavaman/reward:Scalar"] is not None for r in mine[:-1])
    assert results[0]["success"] and results[1]["steps"] == 1


# -- pretraining and pretext evaluation ------------------------------------------------------------
H, W, P = 32, 16, 8


class CopyModel(torch.nn.Module):
    """Predicts the start image: the copy-start baseline as a model."""

    def __init__(self):
        super().__init__()
        self.head = GoalImageHead(8, P, residual=True)
        self.masker = GoalMasker(P, 0.5)
        self.config = SimpleNamespace(patch_size=P)

    def forward(self, td):
        img = normalize(td.get(keys.OBS_IMAGE))
        td.set(keys.GOAL_PATCH_PRED, patchify(img, P))
        td.set(keys.GOAL_PRED, img)
        return td


@pytest.fixture(scope="module")
def pairs(tmp_path_factory):
    root = tmp_path_factory.mktemp("pairs")
    g = torch.Generator().manual_seed(0)
    with PairWriter(root) as w:
        for i in range(4):
            start = torch.randint(0, 256, (3, H, W), dtype=torch.uint8, generator=g)
            goal = start.clone()
            goal[:, : H // 2] = 255 - goal[:, : H // 2]  # the top half changes
            w.add(start, goal, f"move block {i} to the left", source="synthetic")
    return PairDataset(root)


def test_pretext_recording_has_scalar_metrics_beside_baselines(pairs, tmp_path):
    from lavaman_rl.evaluate.pretext_metrics import PREDICTIONS, evaluate_pretext

    res = evaluate_pretext(CopyModel(), pairs, tmp_path, batch_size=2, seed=0, grid_rows=3)
    path = tmp_path / "pretext.rrd"
    check_layout(path, blueprints.pairs_blueprint(3, training=False))
    (row,) = rows(path)  # one evaluation: everything at step 0
    assert row["step"] == 0
    for fam, key in (("mse", "{}_mse"), ("changed_mse", "changed_{}_mse"), ("loc", "loc_{}")):
        for name in PREDICTIONS:
            assert row[f"/pretext/{fam}/{name}:Scalar"] == [pytest.approx(res[key.format(name)], nan_ok=True)]
    assert row["/pretext/changed_mse/model:Scalar"] == row["/pretext/changed_mse/copy_start:Scalar"]  # it copies
    assert row["/pretext/loc/chance:Scalar"] == [pytest.approx(res["loc_chance"])]
    assert not [k for k in row if k.startswith("/pretext/") and k.endswith(":Text")]  # no bare text metrics
    assert texts([row]) == [pairs.instruction(i) for i in (0, 2, 3)]  # grid rows spread over the set


def test_pretraining_log_layout_and_plain_instructions(pairs, tmp_path):
    from lavaman_rl.evaluate.pretext_metrics import PREDICTIONS, log_metrics
    from lavaman_rl.train.pretrain import _log_images

    model, batch = CopyModel(), collate_pairs([pairs[i] for i in range(2)])
    res = {"loc_chance": 0.3}
    for i, p in enumerate(PREDICTIONS):
        res.update({f"{p}_mse": 0.1 + i, f"changed_{p}_mse": 0.2 + i, f"loc_{p}": 0.5})
    path = tmp_path / "pretrain.rrd"
    with RerunLog(path, app_id="lavaman_pretrain") as log:  # the calls pretrain() makes, in its order
        log.send(blueprints.pairs_blueprint(2, training=True), blueprints.pairs_series(training=True))
        for step in (1, 2):
            log.step(step)
            for entity in ("loss/train", "lr", "loss/heldout", "heldout/changed_mse/model", "heldout/changed_mse/copy_start"):
                log.scalar(entity, 1.0 / step)
            _log_images(log, model, batch, step, torch.device("cpu"), None)
        log.step(2)
        log_metrics(log, res)
    check_layout(path, blueprints.pairs_blueprint(2, training=True))
    table = rows(path)
    assert sorted(set(texts(table))) == sorted(instructions_of(batch))
    final = table[-1]
    assert final["step"] == 2 and final["/pretext/mse/shuffled_instruction:Scalar"] == [pytest.approx(2.1)]
    assert final["/pretext/loc/model:Name"] == ["model"] and final["/loss/heldout:Name"] == ["held-out"]


# -- Franka Kitchen --------------------------------------------------------------------------------
def test_kitchen_rollout_paths_timelines_and_layout(tmp_path):
    from lavaman_rl.evaluate.kitchen import log_rollout

    T, views_ = 3, ("left_cap", "right_cap")
    td = TensorDict({("observation", "image"): torch.zeros(T, 3, 8, 8, dtype=torch.uint8),
                     ("observation", "image_right_cap"): torch.full((T, 3, 8, 8), 200, dtype=torch.uint8),
                     keys.ACTION: torch.zeros(T, 9), ("next", keys.SUCCESS): torch.tensor([[0], [0], [1]]).bool(),
                     keys.INSTRUCTION: NonTensorData("slide the right door", batch_size=[T])}, [T])
    eps = [blueprints.KitchenEpisode("slide_door", b, f"{b}/slide_door/seed0/ep{k}", f"{b}, seed 0, ep{k}")
           for b in ("pretrained", "random_init") for k in (0, 1)]
    path = tmp_path / "rollouts.rrd"
    with RerunLog(path) as log:
        for trial, e in enumerate(eps):
            log_rollout(log, td, e.path, trial, views_, e.name)
        log.send(blueprints.kitchen_blueprint(eps, titles={"slide_door": "Slide door"}))
    check_layout(path, blueprints.kitchen_blueprint(eps, titles={"slide_door": "Slide door"}))
    logged = entities(path)
    assert {"/random_init/slide_door/seed0/ep1/left_cap", "/random_init/slide_door/seed0/ep1/right_cap",
            "/pretrained/slide_door/seed0/ep0/success", "/pretrained/slide_door/seed0/ep0/action/8"} <= logged
    assert not [e for e in logged if e.count("left_cap") > 1]
    table = rows(path)
    assert sorted({r["step"] for r in table}) == list(range(T))  # the step within the episode: episodes line up
    by_trial = rows(path, "trial")
    assert sorted({r["trial"] for r in by_trial}) == [0, 1, 2, 3]
    assert set(texts(table)) == {"slide the right door"}
    success = [r["/random_init/slide_door/seed0/ep1/success:Scalar"] for r in table]
    assert success == [[0.0], [0.0], [1.0]]
    assert table[0]["/random_init/slide_door/seed0/ep1/success:Name"] == ["random_init, seed 0, ep1"]

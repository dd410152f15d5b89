"""DemoStore → LeRobotDataset v3.0 → DemoStore: exact round trips for the tabletop (real oracle episodes),
Franka Kitchen and ManiSkill step layouts, the metadata LeRobot reads, and bad inputs."""

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from PIL import Image
from tensordict import NonTensorData, NonTensorStack, TensorDict, TensorDictBase

from lavaman_rl import keys
from lavaman_rl.data.demos import DemoStore, episode_instructions
from lavaman_rl.data.importers import import_lerobot
from lavaman_rl.data.lerobot_export import export_lerobot, import_lerobot_store
from lavaman_rl.data.pairs import PairDataset, PairWriter
from lavaman_rl.instructions import plain_texts


# -- stores of each domain's layout -----------------------------------------------------------
@pytest.fixture(scope="module")
def tabletop(tmp_path_factory):
    """Two real oracle episodes of put-block-in-bowl (the TorchRL rollout layout of the collector)."""
    from lavaman_rl.data.collect import collect_oracle_demos

    return collect_oracle_demos("put-block-in-bowl", "train", 2, tmp_path_factory.mktemp("tabletop"), progress=False)


def _kitchen_episode(g, t, task, seed, size=24):
    """``kitchen_demos.record_demo``'s layout: two views, joint state, one instruction for all steps."""
    td = TensorDict({
        ("observation", "image_left_cap"): torch.randint(0, 256, (t, 3, size, size), dtype=torch.uint8, generator=g),
        ("observation", "image_right_cap"): torch.randint(0, 256, (t, 3, size, size), dtype=torch.uint8, generator=g),
        ("observation", "state"): torch.randn(t, 9, generator=g),
        keys.SUCCESS: torch.zeros(t, 1, dtype=torch.bool),
        keys.ACTION: torch.randn(t, 9, generator=g),
        ("next", keys.REWARD): torch.rand(t, 1, generator=g),
        ("next", keys.SUCCESS): torch.arange(t).reshape(t, 1) == t - 1,
        ("next", keys.DONE): torch.arange(t).reshape(t, 1) == t - 1,
        ("next", keys.TERMINATED): torch.zeros(t, 1, dtype=torch.bool),
        ("next", keys.TRUNCATED): torch.zeros(t, 1, dtype=torch.bool),
        ("next", "observation", "state"): torch.randn(t, 9, generator=g),
    }, batch_size=[t])
    td.set_non_tensor(keys.INSTRUCTION, f"{task} please")  # one NonTensorData for all steps
    meta = {"task": task, "seed": seed, "instruction": f"{task} please", "views": ["left_cap", "right_cap"],
            "success": True, "length": t, "total_reward": float(td.get(("next", keys.REWARD)).sum()),
            "source": "scripted_expert"}
    return td, meta


def _maniskill_episode(g, t, seed):
    """``envs/maniskill.py`` ``plan_demo``'s layout: no instruction in the steps (it is in the meta)."""
    td = TensorDict({
        ("observation", "state"): torch.randn(t, 12, generator=g),
        ("observation", "image"): torch.randint(0, 256, (t, 3, 48, 40), dtype=torch.uint8, generator=g),
        keys.ACTION: torch.randn(t, 8, generator=g),
        keys.REWARD: torch.rand(t, 1, generator=g),
        keys.SUCCESS: torch.arange(t).reshape(t, 1) >= t - 2,
    }, batch_size=[t])
    return td, {"seed": seed, "task": "PickCube-v1", "instruction": "pick up the red cube", "steps": t}


@pytest.fixture
def kitchen(tmp_path):
    g = torch.Generator().manual_seed(1)
    store = DemoStore(tmp_path / "kitchen")
    for i, (t, task) in enumerate([(4, "microwave"), (3, "slide_cabinet"), (5, "microwave")]):
        store.append(*_kitchen_episode(g, t, task, 10_000 * i + 3))
    return store


@pytest.fixture
def maniskill(tmp_path):
    g = torch.Generator().manual_seed(2)
    store = DemoStore(tmp_path / "maniskill")
    for seed, t in [(0, 6), (3, 2)]:
        store.append(*_maniskill_episode(g, t, seed))
    return store


# -- helpers -------------------------------------------------------------------------------------
def _texts_of(td, prefix=()):
    """{key: value} of every text leaf."""
    out = {}
    for k, v in td.items():
        if isinstance(v, (NonTensorData, NonTensorStack)):
            out[prefix + (k,)] = v
        elif isinstance(v, TensorDictBase):
            out.update(_texts_of(v, prefix + (k,)))
    return out


def _key(k):
    return k if isinstance(k, tuple) else (k,)


def _assert_same_store(a: DemoStore, b: DemoStore):
    assert len(a) == len(b) > 0
    for i, ((ta, ma), (tb, mb)) in enumerate(zip(a, b)):
        assert ma == mb, f"episode {i} meta"
        assert ta.batch_size == tb.batch_size
        ka, kb = {_key(k) for k in ta.keys(True, True)}, {_key(k) for k in tb.keys(True, True)}
        assert ka == kb, f"episode {i}: tensor keys {ka ^ kb}"
        for k in ka:
            x, y = ta.get(k), tb.get(k)
            assert x.dtype == y.dtype and x.shape == y.shape, (i, k, x.dtype, y.dtype, x.shape, y.shape)
            assert torch.equal(x, y), (i, k)
        sa, sb = _texts_of(ta), _texts_of(tb)
        assert set(sa) == set(sb), f"episode {i}: text keys"
        for k in sa:
            assert type(sa[k]) is type(sb[k]) and plain_texts(sa[k]) == plain_texts(sb[k]), (i, k)
        assert episode_instructions(ta, ma) == episode_instructions(tb, mb)


def _round_trip(store, tmp_path, **kw):
    summary = export_lerobot(store, tmp_path / "lerobot", **kw)
    back = DemoStore(tmp_path / "back")
    assert import_lerobot_store(tmp_path / "lerobot", back) == len(store)
    _assert_same_store(store, back)
    return summary


def _data(root):
    """All data files concatenated, and {(chunk, file): table}."""
    files = {}
    for p in sorted((root / "data").glob("chunk-*/file-*.parquet")):
        files[(int(p.parent.name[6:]), int(p.stem[5:]))] = pq.read_table(p)
    return pa.concat_tables(files.values()), files


def _check_lerobot_layout(root, store, fps):
    """What LeRobot's LeRobotDatasetMetadata / LeRobotDataset read, against the store."""
    info = json.loads((root / "meta" / "info.json").read_text())
    lengths = [td.batch_size[0] for td, _ in store]
    n_eps, n_frames = len(lengths), sum(lengths)
    assert info["codebase_version"] == "v3.0" and info["fps"] == fps and isinstance(info["fps"], int)
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] is None and info["chunks_size"] > 0 and info["data_files_size_in_mb"] > 0
    assert (info["total_episodes"], info["total_frames"]) == (n_eps, n_frames)
    assert info["splits"] == {"train": f"0:{n_eps}"}
    feats = info["features"]
    for name in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert feats[name]["shape"] == [1] and feats[name]["dtype"] == ("float32" if name == "timestamp" else "int64")
    assert all({"dtype", "shape", "names"} <= set(f) for f in feats.values())
    # data frames: contiguous index, per-episode frame_index, timestamps, every feature column
    data, files = _data(root)
    assert data.column_names == list(feats)
    assert data.num_rows == n_frames
    assert data.column("index").to_pylist() == list(range(n_frames))
    assert data.column("episode_index").to_pylist() == [e for e, n in enumerate(lengths) for _ in range(n)]
    assert data.column("frame_index").to_pylist() == [t for n in lengths for t in range(n)]
    np.testing.assert_allclose(data.column("timestamp").to_numpy(), [t / fps for n in lengths for t in range(n)], rtol=1e-6)
    # tasks: indexed by task string (pandas index "task"), rows in task_index order, every index used is there
    tasks = pd.read_parquet(root / "meta" / "tasks.parquet")
    assert tasks.index.name == "task" and tasks["task_index"].tolist() == list(range(len(tasks)))
    assert info["total_tasks"] == len(tasks) == tasks.index.nunique()
    used = set(data.column("task_index").to_pylist())
    assert used == set(range(len(tasks)))
    frame_tasks = [tasks.iloc[i].name for i in data.column("task_index").to_pylist()]  # as LeRobotDataset does
    assert frame_tasks == [s for td, m in store for s in episode_instructions(td, m)]
    # episodes: from/to indices consistent with lengths and with the data file each row names
    eps = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in eps] == list(range(n_eps))
    start = 0
    for e, (ep, n) in enumerate(zip(eps, lengths)):
        assert ep["length"] == n and ep["dataset_from_index"] == start and ep["dataset_to_index"] == start + n
        rows = files[(ep["data/chunk_index"], ep["data/file_index"])]
        idx = rows.column("index").to_pylist()
        assert set(range(start, start + n)) <= set(idx)
        mine = [r for r, i in enumerate(idx) if start <= i < start + n]
        assert {rows.column("episode_index")[r].as_py() for r in mine} == {e}
        assert ep["tasks"] == list(dict.fromkeys(frame_tasks[start:start + n]))
        assert ep["stats/frame_index/max"] == [n - 1] and ep["stats/index/min"] == [start]
        start += n
    return info, data, eps


# -- round trips ---------------------------------------------------------------------------------
def test_tabletop_round_trip_and_metadata(tabletop, tmp_path):
    summary = _round_trip(tabletop, tmp_path, fps=5, robot_type="ur5e")
    root = tmp_path / "lerobot"
    info, data, eps = _check_lerobot_layout(root, tabletop, fps=5)
    assert info["robot_type"] == "ur5e"
    assert summary["episodes"] == 2 and summary["frames"] == info["total_frames"]
    feats = info["features"]
    td0, meta0 = tabletop[0]
    _, h, w = td0.get(keys.OBS_IMAGE).shape[1:]
    assert feats["observation.image"] == {"dtype": "image", "shape": [h, w, 3], "names": ["height", "width", "channels"]}
    assert feats["next.observation.image"]["dtype"] == "image"
    assert feats["observation.height"] == {"dtype": "float32", "shape": [1, h, w], "names": None}
    assert feats["action.pick"] == {"dtype": "float32", "shape": [3], "names": None}
    assert feats["reward"]["shape"] == [1] and feats["seed"] == {"dtype": "int64", "shape": [1], "names": None}
    assert feats["next.language_instruction"]["dtype"] == "string"
    assert "action" not in feats and "observation.state" not in feats  # not invented
    assert keys.INSTRUCTION not in feats  # it is the frame's task
    # images are lossless PNGs in HF Image structs
    cell = data.column("observation.image")[0].as_py()
    assert set(cell) == {"bytes", "path"} and cell["path"] is None and cell["bytes"][:8] == b"\x89PNG\r\n\x1a\n"
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(cell["bytes"]))), td0.get(keys.OBS_IMAGE)[0].permute(1, 2, 0).numpy())
    # the store's meta.json is in the episodes table
    assert json.loads(eps[0]["lavaman_meta"]) == meta0
    # stats: images per channel in [0, 1], height map per channel, vectors per element, over all frames
    stats = json.loads((root / "meta" / "stats.json").read_text())
    imgs = torch.cat([td.get(keys.OBS_IMAGE) for td, _ in tabletop]).double() / 255
    np.testing.assert_allclose(np.array(stats["observation.image"]["mean"]).reshape(3), imgs.mean((0, 2, 3)).numpy(), rtol=1e-9)
    np.testing.assert_allclose(np.array(stats["observation.image"]["std"]).reshape(3), imgs.std((0, 2, 3), correction=0).numpy(), rtol=1e-9)
    assert np.array(stats["observation.image"]["min"]).shape == (3, 1, 1)
    assert stats["observation.image"]["count"] == [info["total_frames"]]
    picks = torch.cat([td.get(keys.ACTION_PICK) for td, _ in tabletop]).double()
    np.testing.assert_allclose(stats["action.pick"]["max"], picks.max(0).values.numpy(), rtol=1e-6)
    np.testing.assert_allclose(stats["action.pick"]["mean"], picks.mean(0).numpy(), rtol=1e-9)
    np.testing.assert_allclose(stats["action.pick"]["std"], picks.std(0, correction=0).numpy(), rtol=1e-7, atol=1e-12)
    heights = torch.cat([td.get(keys.OBS_HEIGHT) for td, _ in tabletop]).double()
    np.testing.assert_allclose(np.array(stats["observation.height"]["max"]).reshape(1), [heights.max().item()], rtol=1e-6)
    assert "next.language_instruction" not in stats
    # per-episode stats in the episodes table
    place = tabletop[1][0].get(keys.ACTION_PLACE)
    np.testing.assert_allclose(eps[1]["stats/action.place/min"], place.min(0).values.numpy(), rtol=1e-6)


def test_oopp_subgoal_instructions_round_trip(tabletop, tmp_path):
    """OOPP episodes change instruction at each sub-goal: one task per frame, the episode's tasks in order."""
    store = DemoStore(tmp_path / "oopp")
    td, meta = tabletop[0]
    td = td.clone()
    subgoals = ["stack the zebra block", "put the stack in the amber bowl"]
    td.set(keys.INSTRUCTION, NonTensorStack.from_list(subgoals))
    td.set(("next", keys.INSTRUCTION), NonTensorStack.from_list(subgoals[1:] + subgoals[-1:]))
    store.append(td, {**meta, "instructions": subgoals, "subgoals": [[0, 0, subgoals[0]], [1, 1, subgoals[1]]]})
    store.append(*tabletop[1])
    _round_trip(store, tmp_path)
    _, data, eps = _check_lerobot_layout(tmp_path / "lerobot", store, fps=10)
    assert eps[0]["tasks"] == subgoals and data.column("task_index").to_pylist() == [0, 1, 2]


def test_kitchen_round_trip_over_several_files_and_chunks(tmp_path):
    """Real-size kitchen images (224 x 224 noise): each episode passes 1 MB, so each gets a data file;
    two files a chunk."""
    big = DemoStore(tmp_path / "big")
    g = torch.Generator().manual_seed(5)
    for i, t in enumerate((4, 3, 5)):
        big.append(*_kitchen_episode(g, t, "microwave" if i != 1 else "hinge_cabinet", i, size=224))
    summary = _round_trip(big, tmp_path, fps=12, data_files_size_in_mb=1, chunks_size=2)
    root = tmp_path / "lerobot"
    info, _, eps = _check_lerobot_layout(root, big, fps=12)
    assert summary["data_files"] == 3
    assert [(e["data/chunk_index"], e["data/file_index"]) for e in eps] == [(0, 0), (0, 1), (1, 0)]
    assert info["features"]["action"] == {"dtype": "float32", "shape": [9], "names": None}
    assert info["features"]["observation.state"]["shape"] == [9]
    assert info["features"]["observation.image_left_cap"]["shape"] == [224, 224, 3]
    # the project's own LeRobot reader takes first/last frames from the export
    with PairWriter(tmp_path / "pairs") as w:
        rep = import_lerobot(root, w, camera="observation.image_right_cap")
    assert rep.imported == 3
    pairs = PairDataset(tmp_path / "pairs")
    firsts = {bytes(big[i][0].get(("observation", "image_right_cap"))[0].numpy()) for i in range(3)}
    assert {bytes(pairs[i][keys.OBS_IMAGE].numpy()) for i in range(3)} == firsts
    assert {pairs.instruction(i) for i in range(3)} == {"microwave please", "hinge_cabinet please"}


def test_kitchen_small_round_trip(kitchen, tmp_path):
    _round_trip(kitchen, tmp_path)
    _check_lerobot_layout(tmp_path / "lerobot", kitchen, fps=10)
    back = DemoStore(tmp_path / "back")
    assert isinstance(back[0][0].get(keys.INSTRUCTION), NonTensorData)  # one string, as the store had it


def test_maniskill_round_trip_keeps_the_instruction_in_the_meta(maniskill, tmp_path):
    _round_trip(maniskill, tmp_path, fps=20, robot_type="panda", image_keys=[("observation", "image")])
    info, data, _ = _check_lerobot_layout(tmp_path / "lerobot", maniskill, fps=20)
    assert info["features"]["observation.image"]["shape"] == [48, 40, 3]
    tasks = pd.read_parquet(tmp_path / "lerobot" / "meta" / "tasks.parquet")
    assert tasks.index.tolist() == ["pick up the red cube"]
    td, _ = DemoStore(tmp_path / "back")[0]
    assert keys.INSTRUCTION not in td.keys()  # the store had it only in the meta


def test_image_keys_choose_which_uint8_leaves_are_pngs(maniskill, tmp_path):
    summary = export_lerobot(maniskill, tmp_path / "a", image_keys=[])
    info = json.loads((tmp_path / "a" / "meta" / "info.json").read_text())
    assert info["features"]["observation.image"] == {"dtype": "uint8", "shape": [3, 48, 40], "names": None}
    assert set(summary["features"]) == {"observation.state", "observation.image", "action", "reward", "success",
                                        "timestamp", "frame_index", "episode_index", "index", "task_index"}
    assert import_lerobot_store(tmp_path / "a", tmp_path / "b") == 2
    _assert_same_store(maniskill, DemoStore(tmp_path / "b"))
    with pytest.raises(ValueError, match="not uint8"):
        export_lerobot(maniskill, tmp_path / "c", image_keys=["observation.state"])
    with pytest.raises(KeyError, match="not in the steps"):
        export_lerobot(maniskill, tmp_path / "d", image_keys=["observation.depth"])


def test_a_dataset_without_the_lavaman_layout_imports_from_its_dotted_names(tabletop, tmp_path):
    """As a dataset LeRobot wrote: no meta/lavaman.json, no lavaman_meta column."""
    root = tmp_path / "lerobot"
    export_lerobot(tabletop, root)
    (root / "meta" / "lavaman.json").unlink()
    ep_path = root / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    pq.write_table(pq.read_table(ep_path).drop_columns(["lavaman_meta"]), ep_path)
    assert import_lerobot_store(root, tmp_path / "back") == 2
    back = DemoStore(tmp_path / "back")
    for e, ((ta, ma), (tb, mb)) in enumerate(zip(tabletop, back)):
        instr = episode_instructions(ta, ma)
        assert mb == {"seed": e, "task": instr[0], "source": "lerobot:lerobot", "length": ta.batch_size[0]}
        assert plain_texts(tb.get(keys.INSTRUCTION)) == instr
        assert torch.equal(tb.get(keys.OBS_IMAGE), ta.get(keys.OBS_IMAGE))
        assert torch.equal(tb.get(keys.OBS_HEIGHT), ta.get(keys.OBS_HEIGHT))
        assert torch.equal(tb.get(("next", "observation", "image")), ta.get(("next", "observation", "image")))
        assert torch.equal(tb.get(keys.ACTION_PLACE), ta.get(keys.ACTION_PLACE))
        assert torch.equal(tb.get("seed"), ta.get("seed").reshape(-1, 1))  # LeRobot's shape [1] per frame
        assert tb.get(("next", "done")).dtype == torch.bool and torch.equal(tb.get(("next", "done")), ta.get(("next", "done")))
        assert plain_texts(tb.get(("next", keys.INSTRUCTION))) == plain_texts(ta.get(("next", keys.INSTRUCTION)))


# -- bad inputs ---------------------------------------------------------------------------------
def test_export_refuses_a_non_empty_root_and_leaves_nothing_on_failure(maniskill, tmp_path):
    root = tmp_path / "out"
    root.mkdir()
    (root / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not empty"):
        export_lerobot(maniskill, root)
    assert [p.name for p in root.iterdir()] == ["keep.txt"]
    (root / "keep.txt").unlink()
    export_lerobot(maniskill, root)  # an empty directory is fine
    assert (root / "meta" / "info.json").is_file()
    with pytest.raises(ValueError, match="fps"):
        export_lerobot(maniskill, tmp_path / "f", fps=12.5)
    with pytest.raises(ValueError, match="no episodes"):
        export_lerobot(DemoStore(tmp_path / "empty"), tmp_path / "e")
    # episodes of two schemas: a clear error naming the episode, no dataset and no temporary left
    mixed = DemoStore(tmp_path / "mixed")
    g = torch.Generator().manual_seed(0)
    mixed.append(*_maniskill_episode(g, 3, 0))
    td, meta = _maniskill_episode(g, 3, 1)
    mixed.append(td.exclude(keys.SUCCESS), meta)
    before = set(tmp_path.iterdir())
    with pytest.raises(ValueError, match=r"episode 1 \(seed 1\).*'success'"):
        export_lerobot(mixed, tmp_path / "m")
    assert set(tmp_path.iterdir()) == before


def test_export_needs_a_task_per_frame(tmp_path):
    store = DemoStore(tmp_path / "s")
    store.append(TensorDict({"x": torch.zeros(2, 1)}, batch_size=[2]), {"seed": 0})
    with pytest.raises(ValueError, match="no instruction"):
        export_lerobot(store, tmp_path / "out")


@pytest.fixture
def exported(maniskill, tmp_path):
    export_lerobot(maniskill, tmp_path / "lerobot")
    return tmp_path / "lerobot"


def test_import_missing_or_corrupt_files(exported, tmp_path):
    back = tmp_path / "back"
    info = exported / "meta" / "info.json"
    text = info.read_text()
    info.unlink()
    with pytest.raises(FileNotFoundError, match=r"meta/info\.json"):
        import_lerobot_store(exported, back)
    info.write_text(text[:40])
    with pytest.raises(ValueError, match=r"meta/info\.json.*not valid JSON"):
        import_lerobot_store(exported, back)
    info.write_text(json.dumps({**json.loads(text), "codebase_version": "v2.1"}))
    with pytest.raises(ValueError, match=r"meta/info\.json.*v2\.1"):
        import_lerobot_store(exported, back)
    info.write_text(text)
    data = exported / "data" / "chunk-000" / "file-000.parquet"
    good = data.read_bytes()
    data.write_bytes(b"not a parquet file" * 10)
    with pytest.raises(ValueError, match=r"cannot read data file data/chunk-000/file-000\.parquet"):
        import_lerobot_store(exported, back)
    assert len(DemoStore(back)) == 0  # nothing written
    data.unlink()
    with pytest.raises(FileNotFoundError, match=r"missing data file data/chunk-000/file-000\.parquet"):
        import_lerobot_store(exported, back)
    data.write_bytes(good)
    eps = exported / "meta" / "episodes" / "chunk-000" / "file-000.parquet"
    eps_good = eps.read_bytes()
    eps.write_bytes(eps_good[: len(eps_good) // 2])
    with pytest.raises(ValueError, match=r"cannot read meta/episodes/chunk-000/file-000\.parquet"):
        import_lerobot_store(exported, back)
    eps.write_bytes(eps_good)
    tasks = exported / "meta" / "tasks.parquet"
    tasks.rename(tmp_path / "tasks.parquet")
    with pytest.raises(FileNotFoundError, match=r"missing meta/tasks\.parquet"):
        import_lerobot_store(exported, back)
    (tmp_path / "tasks.parquet").rename(tasks)
    assert len(DemoStore(back)) == 0
    assert import_lerobot_store(exported, back) == 2  # all restored: it imports again


def test_import_bad_columns_and_cells(exported, tmp_path):
    data = exported / "data" / "chunk-000" / "file-000.parquet"
    table = pq.read_table(data)
    pq.write_table(table.drop_columns(["action"]), data)
    with pytest.raises(ValueError, match=r"file-000\.parquet: missing columns \['action'\]"):
        import_lerobot_store(exported, tmp_path / "a")
    col = table.column_names.index("observation.image")
    cells = table.column("observation.image").to_pylist()
    cells[1] = {"bytes": b"\x89PNG broken", "path": None}
    pq.write_table(table.set_column(col, "observation.image", pa.array(cells, type=table.schema.field(col).type)), data)
    with pytest.raises(ValueError, match=r"column 'observation.image' \(episode 0\): frame 1"):
        import_lerobot_store(exported, tmp_path / "b")
    bad = table.set_column(table.column_names.index("task_index"), "task_index", pa.array([7] * table.num_rows))
    pq.write_table(bad, data)
    with pytest.raises(ValueError, match=r"task_index \[7\] not in meta/tasks\.parquet"):
        import_lerobot_store(exported, tmp_path / "c")
    pq.write_table(table.slice(0, table.num_rows - 1), data)
    with pytest.raises(ValueError, match=r"file-000\.parquet: 7 frames, its episodes' lengths .* add up to 8"):
        import_lerobot_store(exported, tmp_path / "d")
    rows = table.column("frame_index").to_pylist()
    rows[-1] = 0  # two frame 0 in episode 1
    pq.write_table(table.set_column(table.column_names.index("frame_index"), "frame_index", pa.array(rows)), data)
    with pytest.raises(ValueError, match=r"episode 1 has 2 frames with frame_index \[0, 0\]"):
        import_lerobot_store(exported, tmp_path / "e")
    assert [m["seed"] for m in DemoStore(tmp_path / "e").metas()] == [0]  # episodes before the bad one stay


def test_recipe_exports_and_imports_a_store(tabletop, tmp_path):
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    run = lambda *args: subprocess.run([sys.executable, str(root / "recipes" / "lerobot_dataset.py"), *args],  # noqa: E731
                                       capture_output=True, text=True, cwd=root, timeout=300)
    out = run(f"store={tabletop.root}", f"out={tmp_path / 'ds'}", "robot_type=ur5e")
    assert out.returncode == 0, out.stderr
    assert json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())["robot_type"] == "ur5e"
    back = run("action=import", f"dataset={tmp_path / 'ds'}", f"store={tmp_path / 'back'}")
    assert back.returncode == 0, back.stderr
    _assert_same_store(tabletop, DemoStore(tmp_path / "back"))
    bad = run("action=export", f"store={tabletop.root}")
    assert bad.returncode != 0 and "needs out=" in bad.stderr

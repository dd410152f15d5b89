"""Pair dataset: writer/reader round trip, resizing, mixing, DDP sharding, atomic shards."""

import os

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from lavaman_rl import keys
from lavaman_rl.data.pairs import (
    MixtureSampler,
    PairDataset,
    PairWriter,
    collate_pairs,
    remove_partial_shards,
    resize_uint8,
)
from lavaman_rl.instructions import instructions_of


def _img(h, w, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (3, h, w), dtype=torch.uint8, generator=g)


def _write(root, n_a=5, n_b=3, shard_size=2):
    with PairWriter(root, shard_size=shard_size) as w:
        for i in range(n_a):
            w.add(_img(32, 16, i), _img(32, 16, 100 + i), f"put block {i} in bowl", "tabletop", pick=[0.1 * i, 0.2, 0.0])
        for i in range(n_b):  # HWC numpy input, another resolution
            w.add(_img(24, 24, 50 + i).permute(1, 2, 0).numpy(), _img(24, 24, 150 + i).permute(1, 2, 0).numpy(),
                  f"open drawer {i}", "bridge")
    return w


def test_round_trip_native_size(tmp_path):
    w = _write(tmp_path)
    assert w.count == 8
    ds = PairDataset(tmp_path)
    assert len(ds) == 8 and ds.summary() == {"tabletop": 5, "bridge": 3}
    by_instr = {ds.instruction(i): i for i in range(len(ds))}
    x = ds[by_instr["put block 3 in bowl"]]
    assert x[keys.OBS_IMAGE].dtype == torch.uint8 and x[keys.OBS_IMAGE].shape == (3, 32, 16)
    assert torch.equal(x[keys.OBS_IMAGE], _img(32, 16, 3)) and torch.equal(x[keys.GOAL_IMAGE], _img(32, 16, 103))
    assert torch.allclose(x[keys.ACTION_PICK], torch.tensor([0.3, 0.2, 0.0])) and bool(x["has_pick"])
    y = ds[by_instr["open drawer 1"]]
    assert torch.equal(y[keys.OBS_IMAGE], _img(24, 24, 51)) and not bool(y["has_pick"])
    assert torch.isnan(y[keys.ACTION_PLACE]).all()
    assert y.get_non_tensor("source") == "bridge"


def test_resize_and_loader_batches(tmp_path):
    _write(tmp_path)
    ds = PairDataset(tmp_path, image_size=(16, 16))
    dl = DataLoader(ds, batch_size=4, collate_fn=collate_pairs, shuffle=True, num_workers=0)
    batches = list(dl)
    assert sum(b.batch_size[0] for b in batches) == 8
    b = batches[0]
    assert b[keys.OBS_IMAGE].shape == (4, 3, 16, 16) and b[keys.GOAL_IMAGE].dtype == torch.uint8
    assert len(instructions_of(b)) == 4 and all(isinstance(s, str) for s in instructions_of(b))
    # resizing a constant image keeps it constant; identity size is a no-op
    c = torch.full((3, 20, 10), 77, dtype=torch.uint8)
    assert (resize_uint8(c, (8, 8)) == 77).all() and resize_uint8(c, (20, 10)) is c


def test_worker_loading(tmp_path):
    _write(tmp_path)
    ds = PairDataset(tmp_path, image_size=(8, 8))
    dl = DataLoader(ds, batch_size=8, collate_fn=collate_pairs, num_workers=1)
    (b,) = list(dl)
    assert sorted(instructions_of(b)) == sorted(ds.instruction(i) for i in range(8))


def test_mixture_weights_and_rank_sharding(tmp_path):
    _write(tmp_path, n_a=6, n_b=2)
    ds = PairDataset(tmp_path, image_size=(8, 8))
    s = MixtureSampler(ds, {"tabletop": 1.0, "bridge": 3.0}, num_samples=4000, seed=1)
    labels = ds.source_labels()
    frac_bridge = np.mean([labels[i] == "bridge" for i in s])
    assert abs(frac_bridge - 0.75) < 0.04
    r0 = list(MixtureSampler(ds, {"tabletop": 1, "bridge": 1}, num_samples=10, rank=0, world_size=2, seed=3))
    r1 = list(MixtureSampler(ds, {"tabletop": 1, "bridge": 1}, num_samples=10, rank=1, world_size=2, seed=3))
    full = list(MixtureSampler(ds, {"tabletop": 1, "bridge": 1}, num_samples=10, seed=3))
    assert len(r0) == len(r1) == 5 and full[0::2] == r0 and full[1::2] == r1
    s.set_epoch(1)
    assert list(s)[:20] != list(MixtureSampler(ds, {"tabletop": 1.0, "bridge": 3.0}, num_samples=4000, seed=1))[:20]
    with pytest.raises(ValueError, match="missing"):
        MixtureSampler(ds, {"tabletop": 1.0})
    with pytest.raises(ValueError, match="not in the dataset"):
        MixtureSampler(ds, {"tabletop": 1.0, "bridge": 1.0, "droid": 1.0})


def test_split_subset_and_sources(tmp_path):
    _write(tmp_path)
    ds = PairDataset(tmp_path)
    tr, va = ds.split(0.25, seed=0)
    assert len(tr) == 6 and len(va) == 2
    got = sorted([tr.instruction(i) for i in range(len(tr))] + [va.instruction(i) for i in range(len(va))])
    assert got == sorted(ds.instruction(i) for i in range(len(ds)))
    assert PairDataset(tmp_path, sources=["bridge"]).summary() == {"bridge": 3}
    with pytest.raises(ValueError, match="unknown sources"):
        PairDataset(tmp_path, sources=["droid"])


def test_bad_inputs_named(tmp_path):
    w = PairWriter(tmp_path)
    with pytest.raises(ValueError, match="instruction"):
        w.add(_img(8, 8, 0), _img(8, 8, 1), "  ", "s")
    with pytest.raises(ValueError, match="same shape"):
        w.add(_img(8, 8, 0), _img(8, 4, 1), "x", "s")
    with pytest.raises(ValueError, match="uint8"):
        w.add(_img(8, 8, 0).float(), _img(8, 8, 1), "x", "s")
    with pytest.raises(ValueError, match="colour channels"):
        w.add(torch.zeros(4, 8, 8, dtype=torch.uint8), torch.zeros(4, 8, 8, dtype=torch.uint8), "x", "s")
    with pytest.raises(ValueError, match="pick"):
        w.add(_img(8, 8, 0), _img(8, 8, 1), "x", "s", pick=[1, 2])
    with pytest.raises(FileNotFoundError, match="shards"):
        PairDataset(tmp_path / "nope")


def test_partial_shards_invisible_and_concurrent_writers(tmp_path):
    a, b = PairWriter(tmp_path, shard_size=1), PairWriter(tmp_path, shard_size=1)
    a.add(_img(8, 8, 0), _img(8, 8, 1), "a0", "s")
    b.add(_img(8, 8, 2), _img(8, 8, 3), "b0", "s")
    os.makedirs(tmp_path / "shards" / ".tmp-s-8x8-dead")  # an interrupted writer's leftover
    ds = PairDataset(tmp_path)
    assert sorted(ds.instruction(i) for i in range(len(ds))) == ["a0", "b0"]
    assert remove_partial_shards(tmp_path) == 1
    # an exception inside the context drops only the unflushed buffer
    with pytest.raises(RuntimeError):
        with PairWriter(tmp_path, shard_size=10) as w:
            w.add(_img(8, 8, 0), _img(8, 8, 1), "lost", "s")
            raise RuntimeError("boom")
    assert len(PairDataset(tmp_path)) == 2


def test_instructions_of_one_step_episode():
    """A one-step rollout stores its instruction as a NonTensorStack of one: the string, not its repr."""
    from tensordict import NonTensorData, NonTensorStack, TensorDict

    td = TensorDict({keys.INSTRUCTION: NonTensorStack(NonTensorData("put the red block in the bowl"))}, [1])
    assert instructions_of(td) == ["put the red block in the bowl"]


def test_batched_gather_equals_per_item_collate(tmp_path):
    """``PairDataset.__getitems__`` (one gather per shard) gives exactly ``collate_pairs`` of the items,
    across shards of different native resolutions, and ``resized_copy`` stores the same images."""
    from lavaman_rl.data.pairs import resized_copy

    _write(tmp_path / "pairs")
    ds = PairDataset(tmp_path / "pairs", image_size=(16, 16))
    idx = [7, 0, 3, 5, 1]
    a, b = collate_pairs([ds[i] for i in idx]), ds.__getitems__(idx)
    assert torch.equal(a[keys.OBS_IMAGE], b[keys.OBS_IMAGE]) and torch.equal(a[keys.GOAL_IMAGE], b[keys.GOAL_IMAGE])
    assert torch.equal(a["has_pick"], b["has_pick"]) and instructions_of(a) == instructions_of(b)
    copy = PairDataset(resized_copy(tmp_path / "pairs", tmp_path / "small", (16, 16)))
    assert len(copy) == len(ds) and [copy.instruction(i) for i in idx] == instructions_of(a)
    assert torch.equal(copy.__getitems__(idx)[keys.OBS_IMAGE], a[keys.OBS_IMAGE])
    with pytest.raises(ValueError, match="different resolutions"):
        PairDataset(tmp_path / "pairs").__getitems__(idx)

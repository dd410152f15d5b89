"""On-disk pair dataset for goal-image pretraining: (start, goal, instruction, source, pick, place).

Layout of a pair root::

    root/
      shards/<source>-<H>x<W>-<id>/     one TensorDict memmap per shard, written atomically
          start  uint8 [n, 3, H, W]       (tmp dir + rename; a crash never leaves half a shard)
          goal   uint8 [n, 3, H, W]
          pick   float32 [n, 3]          (NaN where absent)
          place  float32 [n, 3]
          pairs.json                      {"source", "height", "width", "count", "instructions": [...],
                                           "origin": the writer's origin dict, when it has one}

Each shard holds one source at one resolution, so sources of any resolution live side by side.
Several writers (different processes) may add shards to the same root at the same time: shard names
are unique and the reader only sees complete (renamed) shards. A writer's ``origin`` (e.g. the
episodes it converted) is stored in each of its shards, so a generator can tell from the shards
alone which of its work is on disk (``shard_origins``).

``PairDataset`` reads all shards, resizes images to a preset's size on access and returns
``TensorDict`` samples keyed with ``lavaman_rl.keys``; ``collate_pairs`` batches them for
``torch.utils.data.DataLoader``; ``MixtureSampler`` mixes sources with weights and shards the draw
across DDP ranks like ``DistributedSampler``.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import time
import uuid
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch
from tensordict import NonTensorStack, TensorDict, TensorDictBase
from torch.utils.data import Dataset, Sampler

from lavaman_rl import keys
from lavaman_rl.atomic import read_json
from lavaman_rl.images import resize_uint8
from lavaman_rl.instructions import instructions_of, plain_texts

SOURCE = "source"
HAS_PICK = "has_pick"
META_FILE = "pairs.json"
_SOURCE_RE = re.compile(r"^[A-Za-z0-9_.]+$")


def _as_image(x, name: str) -> torch.Tensor:
    """Check and convert an image to uint8 ``[3, H, W]`` (accepts HWC numpy/tensor with 3 channels)."""
    t = torch.as_tensor(np.asarray(x)) if not isinstance(x, torch.Tensor) else x
    if t.dtype != torch.uint8:
        raise ValueError(f"{name}: expected uint8 image, got dtype {t.dtype}")
    if t.ndim != 3:
        raise ValueError(f"{name}: expected [3, H, W] image, got shape {tuple(t.shape)}")
    if t.shape[0] != 3 and t.shape[-1] == 3:
        t = t.permute(2, 0, 1)
    if t.shape[0] != 3:
        raise ValueError(f"{name}: expected 3 colour channels ([3, H, W] or [H, W, 3]), got shape {tuple(t.shape)}")
    return t.contiguous()


def _as_pose(x, name: str) -> torch.Tensor:
    """Pose ``[3]`` float32, NaN-filled when ``x`` is None."""
    if x is None:
        return torch.full((3,), float("nan"))
    t = torch.as_tensor(np.asarray(x, dtype=np.float32)).reshape(-1)
    if t.numel() != 3:
        raise ValueError(f"{name}: expected 3 values (x, y, yaw), got shape {tuple(np.shape(x))}")
    return t.float()


class PairWriter:
    """Append pairs to a pair root; buffers per (source, resolution) and flushes shards atomically.

    Usage::

        with PairWriter("data/pairs") as w:
            w.add(start, goal, "put the red block in the bowl", source="tabletop")
    """

    def __init__(self, root: str | os.PathLike, shard_size: int = 512, origin: dict | None = None):
        if shard_size < 1:
            raise ValueError(f"shard_size must be >= 1, got {shard_size}")
        if origin is not None:
            try:
                json.dumps(origin)
            except TypeError as err:
                raise TypeError(f"origin: expected a JSON-serialisable dict ({err})") from err
        self.root = Path(root)
        (self.root / "shards").mkdir(parents=True, exist_ok=True)
        self.shard_size = shard_size
        self.origin = origin
        self._buf: dict[tuple[str, int, int], list] = {}
        self.count = 0
        self.shards_written: list[Path] = []

    def add(self, start, goal, instruction: str, source: str, pick=None, place=None) -> None:
        """Add one pair. ``start``/``goal``: uint8 ``[3, H, W]`` (or ``[H, W, 3]``), same size."""
        s = _as_image(start, "start")
        g = _as_image(goal, "goal")
        if s.shape != g.shape:
            raise ValueError(f"start and goal must have the same shape, got {tuple(s.shape)} and {tuple(g.shape)}")
        if not isinstance(instruction, str) or not instruction.strip():
            raise ValueError(f"instruction must be a non-empty string, got {instruction!r}")
        if not isinstance(source, str) or not _SOURCE_RE.match(source):
            raise ValueError(f"source must match [A-Za-z0-9_.]+, got {source!r}")
        key = (source, int(s.shape[1]), int(s.shape[2]))
        buf = self._buf.setdefault(key, [])
        buf.append((s, g, instruction.strip(), _as_pose(pick, "pick"), _as_pose(place, "place")))
        self.count += 1
        if len(buf) >= self.shard_size:
            self._flush(key)

    def _flush(self, key) -> None:
        buf = self._buf.pop(key, [])
        if not buf:
            return
        source, h, w = key
        td = TensorDict(
            {
                "start": torch.stack([b[0] for b in buf]),
                "goal": torch.stack([b[1] for b in buf]),
                "pick": torch.stack([b[3] for b in buf]),
                "place": torch.stack([b[4] for b in buf]),
            },
            batch_size=[len(buf)],
        )
        name = f"{source}-{h}x{w}-{time.time_ns():x}-{uuid.uuid4().hex[:6]}"  # sorts in write order
        tmp = self.root / "shards" / f".tmp-{name}"
        td.memmap(tmp)
        meta = {"source": source, "height": h, "width": w, "count": len(buf), "instructions": [b[2] for b in buf]}
        if self.origin is not None:
            meta["origin"] = self.origin
        with open(tmp / META_FILE, "w") as f:
            json.dump(meta, f)
        final = self.root / "shards" / name
        os.rename(tmp, final)
        self.shards_written.append(final)

    def flush(self) -> None:
        """Write every buffered pair to disk."""
        for key in list(self._buf):
            self._flush(key)

    def close(self) -> None:
        self.flush()

    def __enter__(self) -> "PairWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:  # keep what was complete before the error, drop the partial buffer
            self._buf.clear()


def resized_copy(src: str | os.PathLike, dst: str | os.PathLike, image_size: Sequence[int],
                 chunk: int = 256) -> Path:
    """Write every shard of the pair root ``src`` into ``dst`` with images resized to ``image_size``
    ``(H, W)`` (the same resize ``PairDataset(src, image_size)`` applies on the fly), keeping shard
    order, instructions and poses; shards already in ``dst`` are skipped, so an interrupted copy
    resumes. Training reads the copy without a resize per sample. Returns ``dst``."""
    src, dst = Path(src), Path(dst)
    h, w = (int(v) for v in image_size)
    (dst / "shards").mkdir(parents=True, exist_ok=True)
    for path in sorted(p for p in (src / "shards").iterdir() if p.is_dir() and not p.name.startswith(".tmp-")):
        sh = _Shard(path)
        source, _, rest = path.name.split("-", 2)
        name = f"{source}-{h}x{w}-{rest}"
        if (dst / "shards" / name).is_dir():
            continue
        td = sh.td
        parts = []
        for i in range(0, sh.count, chunk):
            parts.append(TensorDict({"start": resize_uint8(td["start"][i:i + chunk], (h, w)),
                                     "goal": resize_uint8(td["goal"][i:i + chunk], (h, w)),
                                     "pick": _plain(td["pick"][i:i + chunk]), "place": _plain(td["place"][i:i + chunk])},
                                    batch_size=[min(chunk, sh.count - i)]))
        out = torch.cat(parts)  # a shard holds at least one pair
        tmp = dst / "shards" / f".tmp-{name}"
        if tmp.exists():
            shutil.rmtree(tmp)
        out.memmap(tmp)
        with open(tmp / META_FILE, "w") as f:
            json.dump({"source": sh.source, "height": h, "width": w, "count": sh.count,
                       "instructions": sh.instructions}, f)
        os.rename(tmp, dst / "shards" / name)
    return dst


def shard_origins(root: str | os.PathLike) -> list[dict]:
    """The ``origin`` of every complete shard under ``root`` that has one (``PairWriter(origin=...)``)."""
    shard_dir = Path(root) / "shards"
    if not shard_dir.is_dir():
        return []
    out = []
    for p in sorted(shard_dir.iterdir()):
        if p.is_dir() and not p.name.startswith(".tmp-"):
            origin = read_json(p / META_FILE, "pair shard metadata").get("origin")
            if origin is not None:
                out.append(origin)
    return out


def remove_partial_shards(root: str | os.PathLike) -> int:
    """Delete leftover ``.tmp-*`` shard directories from interrupted writers; returns how many."""
    n = 0
    for p in (Path(root) / "shards").glob(".tmp-*"):
        shutil.rmtree(p, ignore_errors=True)
        n += 1
    return n


def _plain(t: torch.Tensor) -> torch.Tensor:
    """A regular in-memory tensor copy (not a memory-mapped view)."""
    out = torch.empty(t.shape, dtype=t.dtype)
    out.copy_(t)
    return out


class _Shard:
    def __init__(self, path: Path):
        self.path = path
        meta = read_json(path / META_FILE, "pair shard metadata")
        self.source = meta["source"]
        self.count = int(meta["count"])
        self.instructions = meta["instructions"]
        if len(self.instructions) != self.count:
            raise ValueError(f"shard {path}: {len(self.instructions)} instructions for {self.count} pairs")
        self._td = None

    @property
    def td(self) -> TensorDict:
        if self._td is None:  # opened lazily so the dataset pickles cheaply into DataLoader workers
            self._td = TensorDict.load_memmap(self.path)
            if self._td.batch_size[0] != self.count:
                raise ValueError(f"shard {self.path}: {self._td.batch_size[0]} tensors rows, meta says {self.count}")
        return self._td

    def __getstate__(self):
        return {**self.__dict__, "_td": None}


class PairDataset(Dataset):
    """Map-style dataset over every complete shard under ``root``.

    Args:
        root: pair root written by ``PairWriter``.
        image_size: ``(H, W)`` every image is resized to (None keeps native sizes; then batches need
            one resolution).
        sources: keep only these sources (None = all).
        indices: restrict to these global indices (used by ``subset``).

    ``ds[i]`` → TensorDict (batch ``[]``) with ``keys.OBS_IMAGE`` uint8 ``[3, H, W]``,
    ``keys.GOAL_IMAGE`` uint8 ``[3, H, W]``, ``keys.ACTION_PICK``/``keys.ACTION_PLACE`` float32 ``[3]``
    (NaN when absent), ``"has_pick"`` bool, and non-tensor ``keys.INSTRUCTION`` and ``"source"``.
    """

    def __init__(self, root: str | os.PathLike, image_size: Sequence[int] | None = None,
                 sources: Sequence[str] | None = None, indices: Sequence[int] | None = None):
        self.root = Path(root)
        shard_dir = self.root / "shards"
        if not shard_dir.is_dir():
            raise FileNotFoundError(f"pair root {self.root}: no 'shards' directory (write it with PairWriter)")
        paths = sorted(p for p in shard_dir.iterdir() if p.is_dir() and not p.name.startswith(".tmp-"))
        self.shards = [_Shard(p) for p in paths]
        if sources is not None:
            unknown = set(sources) - {s.source for s in self.shards}
            if unknown:
                raise ValueError(f"pair root {self.root}: unknown sources {sorted(unknown)}; have {self.sources_all()}")
            self.shards = [s for s in self.shards if s.source in set(sources)]
        self.image_size = tuple(int(v) for v in image_size) if image_size is not None else None
        counts = [s.count for s in self.shards]
        self._offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        total = int(self._offsets[-1])
        self.indices = np.arange(total) if indices is None else np.asarray(indices, dtype=np.int64)
        if len(self.indices) and (self.indices.min() < 0 or self.indices.max() >= total):
            raise IndexError(f"indices out of range for {total} pairs")

    def sources_all(self) -> list[str]:
        return sorted({s.source for s in self.shards})

    def __len__(self) -> int:
        return len(self.indices)

    def _locate(self, i: int) -> tuple[_Shard, int]:
        g = int(self.indices[i])
        k = int(np.searchsorted(self._offsets, g, side="right") - 1)
        return self.shards[k], g - int(self._offsets[k])

    def source_labels(self) -> list[str]:
        """Source name of every sample, in dataset order."""
        per_shard = np.searchsorted(self._offsets, self.indices, side="right") - 1
        return [self.shards[k].source for k in per_shard]

    def instruction(self, i: int) -> str:
        sh, j = self._locate(i)
        return sh.instructions[j]

    def __getitem__(self, i: int) -> TensorDict:
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(f"pair index {i} out of range for {len(self)} pairs")
        sh, j = self._locate(i)
        row = sh.td[j]
        pick = _plain(row["pick"])
        out = TensorDict(
            {
                keys.OBS_IMAGE: _plain(resize_uint8(row["start"], self.image_size)),
                keys.GOAL_IMAGE: _plain(resize_uint8(row["goal"], self.image_size)),
                keys.ACTION_PICK: pick,
                keys.ACTION_PLACE: _plain(row["place"]),
                HAS_PICK: torch.tensor(bool(torch.isfinite(pick).all())),
            },
            batch_size=[],
        )
        out.set_non_tensor(keys.INSTRUCTION, sh.instructions[j])
        out.set_non_tensor(SOURCE, sh.source)
        return out

    def __getitems__(self, idx: Sequence[int]) -> TensorDict:
        """A batch ``[len(idx)]`` in one gather per shard and one resize (what ``DataLoader`` calls
        with a batch sampler); equal to ``collate_pairs([self[i] for i in idx])``."""
        idx = [int(i) + len(self) if int(i) < 0 else int(i) for i in idx]
        bad = [i for i in idx if not 0 <= i < len(self)]
        if bad:
            raise IndexError(f"pair indices {bad[:5]} out of range for {len(self)} pairs")
        g = self.indices[np.asarray(idx, dtype=np.int64)]
        k = np.searchsorted(self._offsets, g, side="right") - 1
        local = g - self._offsets[k]
        fields = {"start": [], "goal": [], "pick": [], "place": []}
        order = []
        for shard_id in np.unique(k):
            rows = np.flatnonzero(k == shard_id)
            td = self.shards[int(shard_id)].td
            sel = torch.as_tensor(local[rows], dtype=torch.long)
            for name in fields:
                x = td[name][sel]
                fields[name].append(resize_uint8(x, self.image_size) if name in ("start", "goal") else x)
            order.append(rows)
        if len({tuple(x.shape[-2:]) for x in fields["start"]}) > 1:
            raise ValueError("pairs of different resolutions in one batch: give the dataset an image_size")
        inv = torch.as_tensor(np.argsort(np.concatenate(order)), dtype=torch.long)
        cat = {name: torch.cat(v)[inv] for name, v in fields.items()}
        pick = cat["pick"]
        out = TensorDict(
            {
                keys.OBS_IMAGE: cat["start"].contiguous(),
                keys.GOAL_IMAGE: cat["goal"].contiguous(),
                keys.ACTION_PICK: pick,
                keys.ACTION_PLACE: cat["place"],
                HAS_PICK: torch.isfinite(pick).all(-1),
            },
            batch_size=[len(idx)],
        )
        shards = [self.shards[int(j)] for j in k]
        out.set(keys.INSTRUCTION, NonTensorStack(*[sh.instructions[int(j)] for sh, j in zip(shards, local)],
                                                 batch_size=[len(idx)]))
        out.set(SOURCE, NonTensorStack(*[sh.source for sh in shards], batch_size=[len(idx)]))
        return out

    def subset(self, indices: Sequence[int]) -> "PairDataset":
        """A view on the given positions of this dataset (same shards, same image size)."""
        new = object.__new__(PairDataset)
        new.__dict__.update(self.__dict__)
        new.indices = self.indices[np.asarray(indices, dtype=np.int64)]
        return new

    def split(self, val_fraction: float, seed: int = 0) -> tuple["PairDataset", "PairDataset"]:
        """Deterministic random (train, held-out) split; held-out has at least one pair if possible."""
        if not 0.0 <= val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
        perm = torch.randperm(len(self), generator=torch.Generator().manual_seed(seed)).numpy()
        n_val = min(len(self) - 1, max(1, int(round(val_fraction * len(self))))) if val_fraction > 0 else 0
        return self.subset(np.sort(perm[n_val:])), self.subset(np.sort(perm[:n_val]))

    def summary(self) -> dict:
        """``{source: count}`` over the dataset's current indices."""
        out: dict[str, int] = {}
        for s in self.source_labels():
            out[s] = out.get(s, 0) + 1
        return out


def collate_pairs(items: list[TensorDict] | TensorDict) -> TensorDict:
    """Stack samples into a batch TensorDict ``[B]``; instructions/sources become NonTensorStacks.
    A batch already gathered by ``PairDataset.__getitems__`` is returned as is."""
    if isinstance(items, TensorDictBase) and items.batch_dims == 1:
        return items
    tensors = torch.stack([it.exclude(keys.INSTRUCTION, SOURCE) for it in items])
    batch = tensors.to_tensordict() if hasattr(tensors, "to_tensordict") else tensors
    batch.set(keys.INSTRUCTION, NonTensorStack(*[it.get_non_tensor(keys.INSTRUCTION) for it in items], batch_size=[len(items)]))
    batch.set(SOURCE, NonTensorStack(*[it.get_non_tensor(SOURCE) for it in items], batch_size=[len(items)]))
    return batch


class MixtureSampler(Sampler[int]):
    """Weighted source mixing, sharded over DDP ranks (``DistributedSampler``-style).

    Each epoch draws ``num_samples`` indices (with replacement) so that source ``s`` is picked with
    probability ``weights[s] / sum(weights)`` and samples within a source uniformly; rank ``r`` of
    ``world_size`` takes every ``world_size``-th draw starting at ``r``. The draw depends only on
    ``seed`` and the epoch (``set_epoch``), so all ranks agree without communication.
    """

    def __init__(self, dataset: PairDataset, weights: dict[str, float], num_samples: int | None = None,
                 rank: int = 0, world_size: int = 1, seed: int = 0):
        labels = dataset.source_labels()
        present = sorted(set(labels))
        unknown = set(weights) - set(present)
        if unknown:
            raise ValueError(f"mixture weights name sources not in the dataset: {sorted(unknown)}; have {present}")
        missing = set(present) - set(weights)
        if missing:
            raise ValueError(f"mixture weights missing for sources {sorted(missing)} (give 0 to drop one)")
        if any(w < 0 for w in weights.values()) or sum(weights.values()) <= 0:
            raise ValueError(f"mixture weights must be >= 0 with a positive sum, got {weights}")
        counts = {s: labels.count(s) for s in present}
        self.per_sample = torch.tensor([weights[s] / counts[s] for s in labels], dtype=torch.double)
        self.num_samples = int(num_samples if num_samples is not None else len(dataset))
        self.rank, self.world_size, self.seed, self.epoch = rank, world_size, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return math.ceil(self.num_samples / self.world_size)

    def __iter__(self) -> Iterator[int]:
        g = torch.Generator().manual_seed(self.seed + 1_000_003 * self.epoch)
        total = len(self) * self.world_size
        draw = torch.multinomial(self.per_sample, total, replacement=True, generator=g)
        return iter(draw[self.rank::self.world_size].tolist())


def make_batch(start: torch.Tensor, goal: torch.Tensor, instructions: list[str],
               goal_mask: torch.Tensor | None = None) -> TensorDict:
    """Model input TensorDict ``[B]`` from uint8 images ``[B,3,H,W]`` and B strings."""
    b = start.shape[0]
    td = TensorDict({keys.OBS_IMAGE: start, keys.GOAL_IMAGE: goal}, batch_size=[b], device=start.device)
    td.set(keys.INSTRUCTION, NonTensorStack(*instructions, batch_size=[b]))
    if goal_mask is not None:
        td.set(keys.GOAL_HIDDEN, goal_mask)
    return td

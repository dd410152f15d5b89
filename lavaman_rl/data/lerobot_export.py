"""A ``DemoStore`` as a LeRobotDataset (codebase v3.0) on local disk, and such a dataset back into a store.

``export_lerobot(store, root)`` writes every episode of the store into one dataset at ``root``::

    meta/info.json                    codebase_version "v3.0", fps, robot_type, features, totals, splits,
                                      data_path / video_path templates, chunks_size, data_files_size_in_mb
    meta/tasks.parquet                one row per task string (the pandas index "task") with its task_index
    meta/episodes/chunk-000/file-000.parquet
                                      one row per episode: episode_index, tasks, length, data/chunk_index,
                                      data/file_index, dataset_from_index, dataset_to_index,
                                      meta/episodes/chunk_index, meta/episodes/file_index,
                                      stats/<feature>/<min|max|mean|std|count>, and ``lavaman_meta``: the
                                      episode's meta.json as JSON text
    meta/stats.json                   {feature: {min, max, mean, std, count}} over every frame
    meta/lavaman.json                 the store's own key, dtype and per-step shape of every feature (for an
                                      exact import; LeRobot does not read it)
    data/chunk-CCC/file-FFF.parquet   one row per step: the features, then timestamp (frame_index / fps),
                                      frame_index, episode_index, index (0 .. total_frames - 1), task_index

What maps to what (step tensors of an episode ``td [T]``):

- a tensor leaf ``("observation", "image")`` is the feature ``"observation.image"`` (nested keys joined with
  dots, LeRobot's convention; ``"action"`` and ``("observation", "state")`` become LeRobot's own
  ``"action"`` and ``"observation.state"``, and only when the store has them);
- uint8 ``[T, 3, H, W]`` images: dtype ``"image"``, shape ``[H, W, 3]``, each frame a PNG in an HF-datasets
  Image struct ``{"bytes", "path": None}`` (lossless; no videos are written);
- other tensors ``[T, *S]``: their dtype (``"float32"``, ``"int64"``, ``"bool"``, ...) and shape ``S``
  (``[1]`` for a scalar per step);
- the step instruction (``keys.INSTRUCTION``, else the meta's ``instructions`` / ``instruction``) is the
  frame's task, through ``task_index``; other text leaves (``("next", "language_instruction")``) are
  ``"string"`` features.

Stats are LeRobot's: images per channel in [0, 1] (shape ``[3, 1, 1]``), features of rank >= 3 (height
maps ``[1, H, W]``) per channel (``[C, 1, 1]``), others per element; no quantiles.

``import_lerobot_store(root, store)`` reads a v3.0 dataset (this exporter's, or one LeRobot wrote, images in
the parquet or in mp4 videos) into a ``DemoStore``: one episode per LeRobot episode, features back to nested
keys with their dtypes and shapes (images uint8 ``[T, 3, H, W]``), the tasks as the steps' instruction and
``meta.json`` from ``lavaman_meta``, else ``{"seed": episode_index, "task": its first task, ...}``.

Needs pyarrow (the project's ``data`` extra); mp4 videos also need OpenCV (same extra).
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import uuid
from pathlib import Path

import numpy as np
import torch
from tensordict import NonTensorStack, TensorDict, TensorDictBase
from tensordict.utils import is_non_tensor

from lavaman_rl import keys
from lavaman_rl.atomic import read_json
from lavaman_rl.data.demos import DemoStore, episode_instructions
from lavaman_rl.data.importers import _decode_image_cell, _read_video_frames
from lavaman_rl.instructions import plain_texts

__all__ = ["export_lerobot", "import_lerobot_store", "CODEBASE_VERSION"]

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
LAYOUT_FILE = "meta/lavaman.json"
META_COLUMN = "lavaman_meta"
# LeRobot's own per-frame columns (its DEFAULT_FEATURES), after the dataset's features
BOOKKEEPING = {name: {"dtype": "float32" if name == "timestamp" else "int64", "shape": [1], "names": None}
               for name in ("timestamp", "frame_index", "episode_index", "index", "task_index")}
_RESERVED = set(BOOKKEEPING) | {"task"}
_IMAGE_NAMES = ["height", "width", "channels"]


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as e:  # pragma: no cover - environment dependent
        raise ImportError("LeRobot datasets need pyarrow, in the project's `data` extra: "
                          "pip install 'lavaman-rl[data]'") from e
    return pa, pq


# ---------------------------------------------------------------------------------------------
# layout of a store's episodes
# ---------------------------------------------------------------------------------------------
def _leaves(td: TensorDictBase, prefix: tuple = ()) -> list[tuple[tuple, object]]:
    """``[(key, value)]`` of every tensor and text leaf of ``td``, nested keys as tuples, in order."""
    out = []
    for k, v in td.items():
        key = prefix + (k,)
        if is_non_tensor(v):
            out.append((key, v))
        elif isinstance(v, TensorDictBase):
            out.extend(_leaves(v, key))
        else:
            out.append((key, v))
    return out


def _as_key(k) -> tuple:
    return tuple(k.split(".")) if isinstance(k, str) else tuple(k)


def _layout(td: TensorDictBase, image_keys) -> dict[str, dict]:
    """``{feature name: spec}`` of an episode ``td [T]``. A spec holds ``key`` (list of str), ``kind``
    (``image`` | ``tensor`` | ``text``), ``dtype`` (numpy name), ``shape`` (per step) and, for text,
    ``container`` (``stack``: one string per step, ``data``: one string for all steps)."""
    out = {}
    for key, v in _leaves(td):
        bad = [p for p in key if not isinstance(p, str) or "." in p or "/" in p or not p]
        if bad:
            raise ValueError(f"key {key!r}: LeRobot feature names join the key's parts with '.', so no part may "
                             f"contain '.' or '/' (or be empty): {bad!r}")
        name = ".".join(key)
        if name in _RESERVED:
            raise ValueError(f"key {key!r}: {name!r} is one of LeRobot's own columns {sorted(_RESERVED)}")
        if is_non_tensor(v):
            out[name] = {"key": list(key), "kind": "text", "dtype": "string", "shape": [],
                         "container": "stack" if isinstance(v, NonTensorStack) else "data"}
            continue
        dtype = str(v.dtype).removeprefix("torch.")
        try:
            np.dtype(dtype)
        except TypeError:
            raise ValueError(f"key {key!r}: dtype {v.dtype} has no LeRobot (numpy) equivalent") from None
        shape = list(v.shape[1:])
        is_image = dtype == "uint8" and len(shape) == 3 and shape[0] == 3
        if image_keys is not None:
            if key in image_keys and not is_image:
                raise ValueError(f"image_keys: {key!r} is {v.dtype} {[v.shape[0], *shape]}, not uint8 [T, 3, H, W]")
            is_image = key in image_keys
        out[name] = {"key": list(key), "kind": "image" if is_image else "tensor", "dtype": dtype, "shape": shape}
    return out


def _feature(spec: dict) -> dict:
    """The LeRobot ``info.json`` feature of a spec."""
    if spec["kind"] == "image":
        c, h, w = spec["shape"]
        return {"dtype": "image", "shape": [h, w, c], "names": list(_IMAGE_NAMES)}
    if spec["kind"] == "text":
        return {"dtype": "string", "shape": [1], "names": None}
    return {"dtype": spec["dtype"], "shape": list(spec["shape"]) or [1], "names": None}


def _arrow_type(pa, spec: dict):
    """The arrow type of a feature column, as HF datasets stores LeRobot's features: Image struct,
    Value (shape [1]), fixed-size list (shape [D], a Sequence) or nested lists (an ArrayND)."""
    if spec["kind"] == "image":
        return pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    if spec["kind"] == "text":
        return pa.string()
    t = pa.from_numpy_dtype(np.dtype(spec["dtype"]))
    shape = spec["shape"]
    if len(shape) <= 1 and math.prod(shape) == 1:
        return t
    if len(shape) == 1:
        return pa.list_(t, shape[0])
    for _ in shape:
        t = pa.list_(t)
    return t


def _png(chw: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(chw.transpose(1, 2, 0))).save(buf, format="PNG")
    return buf.getvalue()


def _column(pa, spec: dict, values, n: int):
    """Arrow array of one feature over ``n`` steps (``values``: numpy ``[n, *shape]`` or ``n`` strings)."""
    t = _arrow_type(pa, spec)
    if spec["kind"] == "image":
        return pa.array([{"bytes": _png(img), "path": None} for img in values], type=t)
    if spec["kind"] == "text":
        return pa.array(values, type=t)
    shape = spec["shape"]
    if len(shape) <= 1 and math.prod(shape) == 1:
        return pa.array(values.reshape(n), type=t)
    flat = pa.array(np.ascontiguousarray(values).reshape(-1))
    if len(shape) == 1:
        return pa.FixedSizeListArray.from_arrays(flat, shape[0])
    for d in reversed(shape):
        flat = pa.ListArray.from_arrays(pa.array(np.arange(0, len(flat) + 1, d, dtype=np.int32)), flat)
    return flat


def _stats(values: np.ndarray, image: bool) -> dict[str, np.ndarray]:
    """LeRobot's stats of one feature over the ``T`` steps of ``values [T, *S]``: per channel for images
    (in [0, 1], shape ``[C, 1, 1]``) and rank >= 3 features, else per element (shape ``S``, ``[1]`` for
    a scalar); ``count`` is ``[T]``."""
    x = np.asarray(values, dtype=np.float64)
    x = x / 255.0 if image else x
    x = x.reshape(len(x), 1) if x.ndim == 1 else x
    axes = (0, *range(2, x.ndim)) if x.ndim >= 4 else 0
    out = {"min": x.min(axis=axes, keepdims=True)[0], "max": x.max(axis=axes, keepdims=True)[0],
           "mean": x.mean(axis=axes, keepdims=True)[0], "std": x.std(axis=axes, keepdims=True)[0]}
    out["count"] = np.array([len(x)], dtype=np.int64)
    return out


def _aggregate(per_episode: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Stats over the union of episodes (count-weighted mean, pooled variance)."""
    counts = np.array([s["count"][0] for s in per_episode], dtype=np.float64)
    means = np.stack([s["mean"] for s in per_episode])
    w = counts.reshape(-1, *([1] * (means.ndim - 1)))
    mean = (means * w).sum(0) / counts.sum()
    var = ((np.stack([s["std"] for s in per_episode]) ** 2 + (means - mean) ** 2) * w).sum(0) / counts.sum()
    return {"min": np.min(np.stack([s["min"] for s in per_episode]), 0),
            "max": np.max(np.stack([s["max"] for s in per_episode]), 0),
            "mean": mean, "std": np.sqrt(var), "count": np.array([int(counts.sum())], dtype=np.int64)}


def _tasks_table(pa, tasks: list[str]):
    """``meta/tasks.parquet`` as LeRobot's ``pd.DataFrame({"task_index": ...}, index=pd.Index(tasks,
    name="task"))`` writes it: the index is the column "task", named in the pandas metadata."""
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                     "numpy_type": "int64", "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
        "creator": {"library": "lavaman_rl"}, "pandas_version": "2.2.3",
    }
    schema = pa.schema([("task_index", pa.int64()), ("task", pa.string())],
                       metadata={b"pandas": json.dumps(pandas_meta).encode()})
    return pa.table({"task_index": list(range(len(tasks))), "task": tasks}, schema=schema)


def _signature(layout: dict[str, dict]) -> dict[str, tuple]:
    return {k: (s["kind"], s["dtype"], tuple(s["shape"])) for k, s in layout.items()}


def _texts(value, n: int, what: str) -> list[str]:
    """``n`` strings of a text leaf (one string is broadcast)."""
    texts = plain_texts(value)
    texts = texts * n if len(texts) == 1 else texts
    if len(texts) != n:
        raise ValueError(f"{what}: {len(texts)} strings for {n} steps")
    return texts


def _step_texts(td: TensorDictBase, meta: dict, i: int) -> list[str]:
    """One task string per step of episode ``i``: its instruction, else its meta's ``task``."""
    n = td.batch_size[0]
    try:
        return _texts(episode_instructions(td, meta), n, f"episode {i} instruction")
    except KeyError:
        if meta.get("task"):
            return [str(meta["task"])] * n
        raise ValueError(f"episode {i} (seed {meta.get('seed')}): no instruction in its steps "
                         f"({keys.INSTRUCTION!r}) or its meta ('instructions', 'instruction', 'task'): "
                         "LeRobot needs a task per frame") from None


# ---------------------------------------------------------------------------------------------
# export
# ---------------------------------------------------------------------------------------------
def export_lerobot(store, root, fps: int = 10, robot_type: str | None = None, image_keys=None,
                   data_files_size_in_mb: int = 100, chunks_size: int = 1000) -> dict:
    """Every episode of ``store`` (a ``DemoStore`` or its directory) as one LeRobot v3.0 dataset at ``root``.

    Args:
        root: a new or empty directory; the dataset is written beside it and renamed into place.
        fps: frames per second (LeRobot's int ``fps``; ``timestamp = frame_index / fps``).
        robot_type: ``info.json``'s ``robot_type`` (e.g. ``"ur5e"``, ``"panda"``), or None.
        image_keys: keys (tuples or dotted names) of the uint8 ``[T, 3, H, W]`` leaves to store as PNG
            images; default: every uint8 leaf with 3 channels first. Other uint8 leaves are arrays.
        data_files_size_in_mb: a new data file is started when the current one would pass this size
            (an episode is never split across files); ``chunks_size`` files per ``chunk-CCC`` folder.

    All episodes must have the same keys, dtypes and per-step shapes (one LeRobot schema).
    Returns ``{"root", "episodes", "frames", "tasks", "features", "data_files"}``.
    """
    pa, pq = _pyarrow()
    store = store if isinstance(store, DemoStore) else DemoStore(store)
    root = Path(root)
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise FileExistsError(f"LeRobot export target {str(root)!r} exists and is not empty: "
                              "export_lerobot writes a new dataset into a new or empty directory")
    if isinstance(fps, bool) or int(fps) != fps or fps <= 0:
        raise ValueError(f"fps: expected a positive int (LeRobot's info.json fps), got {fps!r}")
    if len(store) == 0:
        raise ValueError(f"store {str(store.root)!r} has no episodes to export")
    image_keys = None if image_keys is None else {_as_key(k) for k in image_keys}
    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = root.parent / f".{root.name}.tmp-{uuid.uuid4().hex}"
    (tmp / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    writer = None
    try:
        layout, tasks, ep_rows, ep_stats = None, {}, [], []
        index, chunk, file, file_bytes, n_files = 0, 0, 0, 0, 0
        for e, (td, meta) in enumerate(store):
            lay = _layout(td, image_keys)
            if layout is None:
                layout = lay
                absent = sorted(image_keys - {tuple(s["key"]) for s in lay.values()}) if image_keys else []
                if absent:
                    raise KeyError(f"image_keys: {absent} not in the steps of episode 0")
                specs = {k: s for k, s in layout.items() if not (s["key"] == [keys.INSTRUCTION] and s["kind"] == "text")}
                schema = pa.schema([(k, _arrow_type(pa, s)) for k, s in specs.items()]
                                   + [(k, pa.from_numpy_dtype(np.dtype(f["dtype"]))) for k, f in BOOKKEEPING.items()])
            elif _signature(lay) != _signature(layout):
                a, b = _signature(lay), _signature(layout)
                diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
                raise ValueError(f"episode {e} (seed {meta.get('seed')}) differs from episode 0 in the keys, dtypes or "
                                 f"shapes of {diff}: a LeRobot dataset has one schema for all frames")
            n = td.batch_size[0]
            texts = _step_texts(td, meta, e)
            task_index = np.array([tasks.setdefault(t, len(tasks)) for t in texts], dtype=np.int64)
            cols, stats = [], {}
            for name, spec in specs.items():
                v = td.get(tuple(spec["key"]))
                if spec["kind"] == "text":
                    cols.append(_column(pa, spec, _texts(v, n, f"episode {e} {name!r}"), n))
                    continue
                arr = v.detach().cpu().numpy()
                cols.append(_column(pa, spec, arr, n))
                stats[name] = _stats(arr, spec["kind"] == "image")
            frame = np.arange(n, dtype=np.int64)
            extra = [(frame / fps).astype(np.float32), frame, np.full(n, e, dtype=np.int64),
                     np.arange(index, index + n, dtype=np.int64), task_index]
            for name, a in zip(BOOKKEEPING, extra):
                cols.append(pa.array(a))
                stats[name] = _stats(a, False)
            table = pa.Table.from_arrays(cols, schema=schema)
            if writer is not None and file_bytes + table.nbytes > data_files_size_in_mb * 2**20:
                writer.close()
                writer, file_bytes = None, 0
                chunk, file = (chunk + 1, 0) if file == chunks_size - 1 else (chunk, file + 1)
            if writer is None:
                path = tmp / DATA_PATH.format(chunk_index=chunk, file_index=file)
                path.parent.mkdir(parents=True, exist_ok=True)
                writer, n_files = pq.ParquetWriter(path, schema, compression="snappy"), n_files + 1
            writer.write_table(table)  # one row group per episode
            file_bytes += table.nbytes
            ep_rows.append({
                "episode_index": e, "tasks": list(dict.fromkeys(texts)), "length": n,
                "data/chunk_index": chunk, "data/file_index": file,
                "dataset_from_index": index, "dataset_to_index": index + n,
                "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                **{f"stats/{f}/{s}": v.tolist() for f, st in stats.items() for s, v in st.items()},
                META_COLUMN: json.dumps(meta, sort_keys=True),
            })
            ep_stats.append(stats)
            index += n
        writer.close()
        writer = None
        features = {**{k: _feature(s) for k, s in specs.items()}, **BOOKKEEPING}
        pq.write_table(_tasks_table(pa, list(tasks)), tmp / "meta" / "tasks.parquet")
        pq.write_table(pa.Table.from_pylist(ep_rows), tmp / EPISODES_FILE)
        stats = {f: {s: v.tolist() for s, v in _aggregate([st[f] for st in ep_stats]).items()} for f in ep_stats[0]}
        (tmp / "meta" / "stats.json").write_text(json.dumps(stats, indent=2))
        info = {
            "codebase_version": CODEBASE_VERSION, "robot_type": robot_type,
            "total_episodes": len(ep_rows), "total_frames": index, "total_tasks": len(tasks),
            "chunks_size": int(chunks_size), "data_files_size_in_mb": int(data_files_size_in_mb),
            "video_files_size_in_mb": 200, "fps": int(fps), "splits": {"train": f"0:{len(ep_rows)}"},
            "data_path": DATA_PATH, "video_path": None, "features": features,
        }
        (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4))
        instruction = None if keys.INSTRUCTION in specs else layout.get(keys.INSTRUCTION)
        (tmp / LAYOUT_FILE).write_text(json.dumps({
            "format": "lavaman_rl DemoStore", "version": 1,
            "instruction": None if instruction is None else {"key": instruction["key"],
                                                             "container": instruction["container"]},
            "features": specs}, indent=2))
        os.rename(tmp, root)  # replaces an empty directory; fails if another writer filled it meanwhile
    except BaseException:
        if writer is not None:
            writer.close()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return {"root": str(root), "episodes": len(ep_rows), "frames": index, "tasks": len(tasks),
            "features": list(features), "data_files": n_files}


# ---------------------------------------------------------------------------------------------
# import
# ---------------------------------------------------------------------------------------------
def _read_table(root: Path, rel: str, what: str):
    pa, pq = _pyarrow()
    if not (root / rel).is_file():
        raise FileNotFoundError(f"LeRobot dataset {str(root)!r}: missing {rel} ({what})")
    try:
        return pq.read_table(root / rel)
    except (OSError, ValueError, pa.ArrowException) as e:
        raise ValueError(f"LeRobot dataset {str(root)!r}: cannot read {rel} ({what}): {e}") from e


def _specs_from_features(features: dict, where: str) -> dict[str, dict]:
    """Specs (as :func:`_layout`'s) of a dataset without ``meta/lavaman.json``: keys from the dotted names,
    dtypes and shapes from ``info.json`` (images ``[H, W, C]`` → ``[C, H, W]``, shape ``[1]`` → ``[T, 1]``)."""
    specs = {}
    for name, ft in features.items():
        if name in BOOKKEEPING:
            continue
        if not isinstance(ft, dict) or "dtype" not in ft or not isinstance(ft.get("shape"), (list, tuple)):
            raise ValueError(f"{where}: feature {name!r} needs a 'dtype' and a 'shape', got {ft!r}")
        dtype, shape, key = ft["dtype"], [int(d) for d in ft["shape"]], name.split(".")
        if dtype in ("image", "video"):
            if len(shape) != 3:
                raise ValueError(f"{where}: {dtype} feature {name!r} needs a shape [H, W, C], got {shape}")
            names = ft.get("names") or _IMAGE_NAMES
            c, h, w = shape if names[0] in ("channel", "channels") else (shape[2], shape[0], shape[1])
            specs[name] = {"key": key, "kind": dtype, "dtype": "uint8", "shape": [c, h, w]}
        elif dtype == "string":
            specs[name] = {"key": key, "kind": "text", "dtype": "string", "shape": [], "container": "stack"}
        else:
            try:
                np.dtype(dtype)
            except TypeError:
                raise ValueError(f"{where}: feature {name!r} has an unknown dtype {dtype!r}") from None
            specs[name] = {"key": key, "kind": "tensor", "dtype": dtype, "shape": shape}
    keyset = {tuple(s["key"]) for s in specs.values()}
    clash = sorted(".".join(k) for k in keyset if any(k[:i] in keyset for i in range(1, len(k))))
    if clash:
        raise ValueError(f"{where}: features {clash} would nest under another feature of the same name")
    return specs


def _numeric(pa, column, n: int, shape: list[int], dtype: str, what: str) -> torch.Tensor:
    """``column`` (n rows of scalars, fixed-size or nested lists) as a tensor ``[n, *shape]`` of ``dtype``."""
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    while True:
        if isinstance(arr.type, pa.ExtensionType):
            arr = arr.storage
        if arr.null_count:
            raise ValueError(f"{what}: has missing values")
        if not (pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type) or pa.types.is_fixed_size_list(arr.type)):
            break
        arr = arr.flatten()
    flat = arr.to_numpy(zero_copy_only=False)
    if flat.size != n * math.prod(shape):
        raise ValueError(f"{what}: expected {n} rows of shape {shape} ({n * math.prod(shape)} values), "
                         f"got {flat.size} values")
    out = np.ascontiguousarray(flat.astype(np.dtype(dtype), copy=False).reshape(n, *shape))
    return torch.from_numpy(out if out.flags.writeable else out.copy())


def import_lerobot_store(root, store) -> int:
    """Every episode of the LeRobot v3.0 dataset at ``root`` into ``store`` (a ``DemoStore`` or its
    directory), in episode_index order; returns the number of episodes appended.

    Features become nested keys (``"observation.image"`` → ``("observation", "image")``); images are
    uint8 ``[T, 3, H, W]`` (PNG/JPEG cells, image files, or mp4 frames decoded with OpenCV, which are lossy);
    other features ``[T, *shape]`` of their dtype. With ``meta/lavaman.json`` (this module's exports) the
    store's own keys, dtypes and per-step shapes are restored exactly, and the instruction only where the
    store had it; without it every feature but LeRobot's bookkeeping columns is kept and the frames' tasks
    become ``keys.INSTRUCTION``. ``meta.json`` is the episode's ``lavaman_meta`` when present, else
    ``{"seed": episode_index, "task": its first task, "source": "lerobot:<root name>", "length": T}``.

    Missing or corrupt files and fields raise ``FileNotFoundError`` / ``ValueError`` naming them, before
    any episode is written (a frame that fails to decode raises when its episode is reached).
    """
    pa, pq = _pyarrow()
    root = Path(root)
    store = store if isinstance(store, DemoStore) else DemoStore(store)
    info = read_json(root / "meta" / "info.json", "LeRobot dataset info (meta/info.json)")
    where = f"{root / 'meta' / 'info.json'}"
    if not str(info.get("codebase_version", "")).startswith("v3"):
        raise ValueError(f"{where}: codebase_version {info.get('codebase_version')!r} is not v3.x (convert older "
                         "datasets with LeRobot's convert_dataset_v21_to_v30)")
    missing = [f for f in ("features", "data_path", "fps") if f not in info]
    if missing:
        raise ValueError(f"{where}: missing fields {missing}")
    features = info["features"]
    layout = read_json(root / LAYOUT_FILE, "lavaman layout", missing=None)
    if layout is None:
        specs = _specs_from_features(features, where)
        instruction = {"key": [keys.INSTRUCTION], "container": "stack"}
    else:
        specs, instruction = layout.get("features"), layout.get("instruction")
        unknown = sorted(set(specs or {}) - set(features)) if isinstance(specs, dict) else ["(no features)"]
        if unknown:
            raise ValueError(f"{root / LAYOUT_FILE}: features {unknown} are not in meta/info.json")
        for name, spec in specs.items():
            if features[name].get("dtype") == "video":
                spec["kind"] = "video"
    tasks = {}
    for row in _read_table(root, "meta/tasks.parquet", "task strings").to_pylist():
        text = row.get("task", row.get("__index_level_0__"))
        if "task_index" not in row or not isinstance(text, str):
            raise ValueError(f"{root / 'meta/tasks.parquet'}: expected columns task_index and task, got {sorted(row)}")
        tasks[int(row["task_index"])] = text
    ep_files = sorted(str(p.relative_to(root)) for p in (root / "meta" / "episodes").glob("chunk-*/*.parquet"))
    if not ep_files:
        raise FileNotFoundError(f"LeRobot dataset {str(root)!r}: no meta/episodes/chunk-*/*.parquet (episode table)")
    episodes = []
    for rel in ep_files:
        for ep in _read_table(root, rel, "episode table").to_pylist():
            need = [f for f in ("episode_index", "length", "data/chunk_index", "data/file_index") if ep.get(f) is None]
            if need:
                raise ValueError(f"{root / rel}: episode row without {need}")
            episodes.append((rel, ep))
    episodes.sort(key=lambda x: int(x[1]["episode_index"]))

    def data_rel(ep):
        try:
            return info["data_path"].format(chunk_index=int(ep["data/chunk_index"]), file_index=int(ep["data/file_index"]))
        except (KeyError, IndexError, ValueError) as e:
            raise ValueError(f"{where}: data_path {info['data_path']!r} is not a v3.0 template ({e})") from None

    # check every data file's columns before writing anything
    needed = [n for n, s in specs.items() if s["kind"] != "video"] + ["episode_index", "frame_index", "task_index"]
    frames_in = {}
    for _, ep in episodes:
        frames_in[data_rel(ep)] = frames_in.get(data_rel(ep), 0) + int(ep["length"])
    for rel, n_frames in sorted(frames_in.items()):
        if not (root / rel).is_file():
            raise FileNotFoundError(f"LeRobot dataset {str(root)!r}: missing data file {rel}")
        try:
            file_meta = pq.read_metadata(root / rel)
        except (OSError, ValueError, pa.ArrowException) as e:
            raise ValueError(f"LeRobot dataset {str(root)!r}: cannot read data file {rel}: {e}") from e
        absent = [c for c in needed if c not in file_meta.schema.to_arrow_schema().names]
        if absent:
            raise ValueError(f"{root / rel}: missing columns {absent}")
        if file_meta.num_rows != n_frames:
            raise ValueError(f"{root / rel}: {file_meta.num_rows} frames, its episodes' lengths in meta/episodes "
                             f"add up to {n_frames}")
    fps = float(info["fps"])
    cached, count = (None, None), 0
    for ep_rel, ep in episodes:
        e, n, rel = int(ep["episode_index"]), int(ep["length"]), data_rel(ep)
        if cached[0] != rel:
            cached = (rel, _read_table(root, rel, "frames"))
        table = cached[1]
        rows = np.nonzero(table.column("episode_index").to_numpy() == e)[0]
        frames = table.column("frame_index").to_numpy()[rows]
        rows = rows[np.argsort(frames, kind="stable")]
        if len(rows) != n or not np.array_equal(np.sort(frames), np.arange(n)):
            raise ValueError(f"{root / rel}: episode {e} has {len(rows)} frames with frame_index "
                             f"{np.sort(frames)[:8].tolist()}..., its row in {ep_rel} says length {n}")
        part = table.take(pa.array(rows))
        td = TensorDict({}, batch_size=[n])
        for name, spec in specs.items():
            key, what = tuple(spec["key"]), f"{root / rel} column {name!r} (episode {e})"
            if spec["kind"] in ("image", "video"):
                if spec["kind"] == "video":
                    try:
                        vrel = info["video_path"].format(video_key=name, chunk_index=int(ep[f"videos/{name}/chunk_index"]),
                                                         file_index=int(ep[f"videos/{name}/file_index"]))
                        off = float(ep.get(f"videos/{name}/from_timestamp") or 0.0)
                    except (KeyError, TypeError, AttributeError) as err:
                        raise ValueError(f"{root / ep_rel}: episode {e} lacks the video fields of {name!r} ({err})") from None
                    times = [off + float(t) for t in part.column("timestamp").to_pylist()]
                    images = _read_video_frames(root / vrel, times, fps)
                else:
                    images = []
                    for cell in part.column(name).to_pylist():
                        try:
                            if cell is None:
                                raise ValueError("missing image")
                            images.append(_decode_image_cell(cell, root))
                        except (ValueError, OSError) as err:
                            raise ValueError(f"{what}: frame {len(images)}: {err}") from None
                c, h, w = spec["shape"]
                bad = [i for i, a in enumerate(images) if a.shape != (h, w, c)]
                if bad:
                    raise ValueError(f"{what}: frame {bad[0]} is {images[bad[0]].shape}, info.json says {[h, w, c]}")
                td.set(key, torch.from_numpy(np.stack(images)).permute(0, 3, 1, 2).contiguous())
            elif spec["kind"] == "text":
                texts = part.column(name).to_pylist()
                if any(not isinstance(t, str) for t in texts):
                    raise ValueError(f"{what}: expected a string in every row")
                _set_texts(td, key, texts, spec.get("container"))
            else:
                td.set(key, _numeric(pa, part.column(name), n, spec["shape"], spec["dtype"], what))
        task_idx = part.column("task_index").to_pylist()
        unknown = sorted({t for t in task_idx if t not in tasks})
        if unknown:
            raise ValueError(f"{root / rel}: episode {e} uses task_index {unknown[:5]} not in meta/tasks.parquet")
        texts = [tasks[t] for t in task_idx]
        if instruction is not None:
            _set_texts(td, tuple(instruction["key"]), texts, instruction.get("container"))
        if ep.get(META_COLUMN) is not None:
            try:
                meta = json.loads(ep[META_COLUMN])
            except (TypeError, json.JSONDecodeError) as err:
                raise ValueError(f"{root / ep_rel}: episode {e}: {META_COLUMN} is not JSON ({err})") from None
        else:
            meta = {"seed": e, "task": texts[0], "source": f"lerobot:{root.name}", "length": n}
        store.append(td, meta)
        count += 1
    return count


def _set_texts(td: TensorDictBase, key: tuple, texts: list[str], container: str | None) -> None:
    """One string per step: a ``NonTensorStack``, or one ``NonTensorData`` where the store had one."""
    if container == "data" and len(set(texts)) == 1:
        td.set_non_tensor(key, texts[0])
    else:
        td.set(key, NonTensorStack.from_list(list(texts)))

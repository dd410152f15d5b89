"""Importers that turn existing datasets into (start, goal, instruction) pairs in a ``PairWriter``.

- ``import_hdf5``: the reference LaVA-Man HDF5 layout (``image_s1``, ``image_s2`` uint8
  ``[N, H, W, 3]``, ``language`` strings, optional ``gt_pick``/``gt_place`` ``[N, 3]``, optional
  ``reverse_language``).
- ``import_lerobot``: a LeRobot dataset on local disk (codebase v2.x or v3.0: ``meta/info.json``,
  episode and task tables, ``data/chunk-*/*.parquet``, frames in image columns or mp4 videos); the
  first and last frame of every episode with its task text (paper Setup: Bridge and DROID episodes
  reduced to first and last frames).
- ``import_episode_folder``: ``root/<episode>/`` holding frame images (sorted by name, optionally in
  ``frames/``) and ``instruction.txt``.
- ``pairs_from_demos``: a ``DemoStore`` of simulator demonstrations; every step that completes a
  sub-goal (reward > 0) gives (observation before, observation after, that step's instruction).

Bad records (missing file, wrong shape or dtype, empty instruction, unreadable data) raise
``BadRecord`` naming the record with ``on_error="raise"`` (default), or are skipped and counted in
the returned ``ImportReport`` with ``on_error="skip"``. No record is ever silently altered.
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from lavaman_rl import keys
from lavaman_rl.data.demos import episode_instructions
from lavaman_rl.data.pairs import PairWriter

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp")


class BadRecord(ValueError):
    """A record of an imported dataset is unusable; the message names the record."""


@dataclass
class ImportReport:
    """What an importer did: pairs written, records skipped and why (first 20 reasons kept)."""

    source: str
    imported: int = 0
    skipped: int = 0
    reasons: list[str] = field(default_factory=list)

    def skip(self, record: str, why: str) -> None:
        self.skipped += 1
        if len(self.reasons) < 20:
            self.reasons.append(f"{record}: {why}")

    def summary(self) -> str:
        s = f"{self.source}: imported {self.imported} pairs, skipped {self.skipped} records"
        return s + ("".join(f"\n  {r}" for r in self.reasons) if self.reasons else "")


def _check_on_error(on_error: str) -> None:
    if on_error not in ("raise", "skip"):
        raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")


def _bad(report: ImportReport, on_error: str, record: str, why: str) -> None:
    if on_error == "raise":
        raise BadRecord(f"{record}: {why}")
    report.skip(record, why)


def _hwc_image(a, what: str) -> np.ndarray:
    """Validate a uint8 RGB image ``[H, W, 3]`` (or ``[3, H, W]``); raises ValueError with ``what``."""
    a = np.asarray(a)
    if a.dtype != np.uint8:
        raise ValueError(f"{what}: expected uint8, got {a.dtype}")
    if a.ndim == 3 and a.shape[0] == 3 and a.shape[-1] != 3:
        a = a.transpose(1, 2, 0)
    if a.ndim != 3 or a.shape[-1] != 3 or min(a.shape[:2]) < 1:
        raise ValueError(f"{what}: expected an RGB image [H, W, 3], got shape {a.shape}")
    a = np.ascontiguousarray(a)
    return a if a.flags.writeable else a.copy()


def _text(x) -> str:
    if isinstance(x, bytes):
        x = x.decode("utf-8")
    if isinstance(x, np.ndarray) and x.shape == ():
        return _text(x.item())
    return str(x).strip() if x is not None else ""


def _add(writer: PairWriter, report: ImportReport, on_error: str, record: str, start, goal, instr,
         pick=None, place=None) -> None:
    try:
        s = _hwc_image(start, "start image")
        g = _hwc_image(goal, "goal image")
        if s.shape != g.shape:
            raise ValueError(f"start {s.shape} and goal {g.shape} differ in shape")
        if not instr:
            raise ValueError("empty instruction")
        writer.add(torch.from_numpy(s).permute(2, 0, 1), torch.from_numpy(g).permute(2, 0, 1), instr,
                   source=report.source, pick=pick, place=place)
    except ValueError as e:
        _bad(report, on_error, record, str(e))
        return
    report.imported += 1


# ---------------------------------------------------------------------------------------------
# reference HDF5
# ---------------------------------------------------------------------------------------------
def import_hdf5(path, writer: PairWriter, source: str = "lavaman_hdf5", reverse_language: bool = False,
                on_error: str = "raise", limit: int | None = None) -> ImportReport:
    """Import the reference code's HDF5 pair file.

    ``gt_pick``/``gt_place`` are copied as stored (the reference writes CLIPort pixel
    ``(row, col)`` + yaw). With ``reverse_language=True`` every pair is reversed as the reference
    loader does when the file has ``reverse_language``: start/goal swap and the reversed text is
    the instruction (an error if the file has no ``reverse_language``).
    """
    import h5py

    _check_on_error(on_error)
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"HDF5 pair file {path} does not exist")
    report = ImportReport(source)
    with h5py.File(path, "r") as f:
        for name in ("image_s1", "image_s2", "language"):
            if name not in f:
                raise KeyError(f"{path}: missing dataset {name!r} (have {sorted(f.keys())})")
        if reverse_language and "reverse_language" not in f:
            raise KeyError(f"{path}: reverse_language=True but the file has no 'reverse_language' dataset")
        lang_key = "reverse_language" if reverse_language else "language"
        names = ["image_s1", "image_s2", lang_key] + [k for k in ("gt_pick", "gt_place") if k in f]
        lengths = {k: len(f[k]) for k in names}
        has_pick, has_place = "gt_pick" in lengths, "gt_place" in lengths
        n_all = max(lengths.values())
        n = n_all if limit is None else min(limit, n_all)
        for i in range(n):
            rec = f"{path.name}[{i}]"
            short = [k for k in names if i >= lengths[k]]
            if short:
                _bad(report, on_error, rec, f"datasets {short} have no row {i} (lengths differ)")
                continue
            try:
                s1, s2 = f["image_s1"][i], f["image_s2"][i]
                instr = _text(f[lang_key][i])
                pick = f["gt_pick"][i] if has_pick else None
                place = f["gt_place"][i] if has_place else None
            except (OSError, RuntimeError) as e:  # unreadable chunk
                _bad(report, on_error, rec, f"unreadable ({e})")
                continue
            if reverse_language:
                s1, s2 = s2, s1
            _add(writer, report, on_error, rec, s1, s2, instr, pick, place)
    return report


# ---------------------------------------------------------------------------------------------
# LeRobot format
# ---------------------------------------------------------------------------------------------
def _pq():
    try:
        import pyarrow.parquet as pq
    except ImportError as e:  # pragma: no cover - environment dependent
        raise ImportError("import_lerobot needs pyarrow (pip install 'pyarrow<26')") from e
    return pq


def _read_video_frames(path: Path, times: list[float], fps: float) -> list[np.ndarray]:
    """Decode the frames at ``times`` (seconds) of an mp4 as RGB ``[H, W, 3]`` uint8 (OpenCV)."""
    try:
        import cv2
    except ImportError as e:  # pragma: no cover - environment dependent
        raise ImportError("video frames need OpenCV (pip install opencv-python)") from e
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise ValueError(f"cannot open video {path}")
    out = []
    try:
        n_frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        for t in times:
            idx = int(round(t * fps))
            if n_frames > 0 and not 0 <= idx < n_frames:
                raise ValueError(f"video {path}: frame {idx} (t={t:.3f}s) outside its {n_frames} frames")
            cap.set(cv2.CAP_PROP_POS_FRAMES, idx)
            ok, bgr = cap.read()
            if not ok:
                raise ValueError(f"video {path}: cannot decode frame {idx} (t={t:.3f}s)")
            out.append(np.ascontiguousarray(bgr[..., ::-1]))
    finally:
        cap.release()
    return out


def _decode_image_cell(cell, root: Path) -> np.ndarray:
    """A LeRobot image column cell: ``{"bytes": png/jpeg, "path": ...}`` or a nested array."""
    from PIL import Image

    if isinstance(cell, dict):
        if cell.get("bytes"):
            return np.asarray(Image.open(io.BytesIO(cell["bytes"])).convert("RGB"))
        if cell.get("path"):
            p = Path(cell["path"])
            p = p if p.is_absolute() else root / p
            if not p.is_file():
                raise ValueError(f"image file {p} missing")
            return np.asarray(Image.open(p).convert("RGB"))
        raise ValueError("image cell has neither bytes nor path")
    return np.asarray(cell, dtype=np.uint8)


def _lerobot_tables(root: Path):
    """(episodes: list[dict], tasks: {task_index: str}) for v2.x (jsonl) or v3.0 (parquet) metadata."""
    pq = _pq()
    meta = root / "meta"
    tasks: dict[int, str] = {}
    if (meta / "tasks.jsonl").is_file():
        for line in (meta / "tasks.jsonl").read_text().splitlines():
            if line.strip():
                d = json.loads(line)
                tasks[int(d["task_index"])] = d["task"]
    elif (meta / "tasks.parquet").is_file():
        t = pq.read_table(meta / "tasks.parquet").to_pylist()
        for row in t:
            text = row.get("task", row.get("__index_level_0__"))
            tasks[int(row["task_index"])] = text
    if (meta / "episodes.jsonl").is_file():
        episodes = [json.loads(l) for l in (meta / "episodes.jsonl").read_text().splitlines() if l.strip()]
    elif (meta / "episodes").is_dir():
        episodes = []
        for p in sorted((meta / "episodes").glob("chunk-*/*.parquet")):
            episodes.extend(pq.read_table(p).to_pylist())
    else:
        raise FileNotFoundError(f"LeRobot root {root}: no meta/episodes.jsonl (v2) or meta/episodes/ (v3)")
    episodes.sort(key=lambda e: int(e["episode_index"]))
    return episodes, tasks


def import_lerobot(root, writer: PairWriter, source: str | None = None, camera: str | None = None,
                   on_error: str = "raise", episodes: list[int] | None = None) -> ImportReport:
    """First and last frame of every episode of a local LeRobot dataset, with its task text.

    Args:
        root: dataset root holding ``meta/info.json``.
        source: pair source name (default: the root directory's name, sanitised).
        camera: image feature key, e.g. ``"observation.images.image_0"`` (default: the first feature
            whose dtype is ``image`` or ``video``).
        episodes: episode indices to import (default: all).
    """
    _check_on_error(on_error)
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise FileNotFoundError(f"LeRobot root {root}: missing meta/info.json")
    info = json.loads(info_path.read_text())
    version = str(info.get("codebase_version", "v2.1"))
    feats = info.get("features", {})
    visual = [k for k, v in feats.items() if v.get("dtype") in ("image", "video")]
    if not visual:
        raise ValueError(f"LeRobot root {root}: no image or video feature in meta/info.json")
    camera = camera or visual[0]
    if camera not in visual:
        raise ValueError(f"LeRobot root {root}: camera {camera!r} not among image/video features {visual}")
    is_video = feats[camera]["dtype"] == "video"
    fps = float(info.get("fps", 0) or 0)
    if is_video and fps <= 0:
        raise ValueError(f"LeRobot root {root}: video feature {camera!r} needs a positive 'fps' in info.json")
    source = source or re.sub(r"[^A-Za-z0-9_.]", "_", root.name)
    report = ImportReport(source)
    eps, tasks = _lerobot_tables(root)
    chunks_size = int(info.get("chunks_size", 1000))
    v3 = version.startswith("v3")
    pq = _pq()
    cached = (None, None, None)  # (data file, its table, its episode_index column): one file in memory
    wanted = set(episodes) if episodes is not None else None
    for ep in eps:
        e = int(ep["episode_index"])
        if wanted is not None and e not in wanted:
            continue
        rec = f"{root.name} episode {e}"
        try:
            if v3:
                dpath = root / info["data_path"].format(chunk_index=int(ep["data/chunk_index"]),
                                                        file_index=int(ep["data/file_index"]))
            else:
                dpath = root / info["data_path"].format(episode_chunk=e // chunks_size, episode_index=e)
            if not dpath.is_file():
                raise ValueError(f"data file {dpath.relative_to(root)} missing")
            if cached[0] != dpath:
                table = pq.read_table(dpath)
                cached = (dpath, table, np.asarray(table.column("episode_index").to_numpy()))
            _, table, ep_col = cached
            rows = np.nonzero(ep_col == e)[0]
            if len(rows) < 2:
                raise ValueError(f"needs at least 2 frames, has {len(rows)}")
            first, last = int(rows[0]), int(rows[-1])
            names = table.column_names
            text = ""
            if "task_index" in names:
                text = tasks.get(int(table.column("task_index")[first].as_py()), "")
            if not text and ep.get("tasks"):
                text = ep["tasks"][0]
            text = _text(text)
            if is_video:
                t0 = float(table.column("timestamp")[first].as_py())
                t1 = float(table.column("timestamp")[last].as_py())
                if v3:
                    off = float(ep.get(f"videos/{camera}/from_timestamp", 0.0))
                    vpath = root / info["video_path"].format(
                        video_key=camera, chunk_index=int(ep[f"videos/{camera}/chunk_index"]),
                        file_index=int(ep[f"videos/{camera}/file_index"]))
                else:
                    off = 0.0
                    vpath = root / info["video_path"].format(episode_chunk=e // chunks_size, video_key=camera,
                                                             episode_index=e)
                if not vpath.is_file():
                    raise ValueError(f"video file {vpath.relative_to(root)} missing")
                start, goal = _read_video_frames(vpath, [off + t0, off + t1], fps)
            else:
                if camera not in names:
                    raise ValueError(f"image column {camera!r} missing from {dpath.name}")
                col = table.column(camera)
                start = _decode_image_cell(col[first].as_py(), root)
                goal = _decode_image_cell(col[last].as_py(), root)
        except (ValueError, KeyError, OSError) as err:
            _bad(report, on_error, rec, str(err))
            continue
        _add(writer, report, on_error, rec, start, goal, text)
    return report


# ---------------------------------------------------------------------------------------------
# plain folder of episodes
# ---------------------------------------------------------------------------------------------
def _natural_key(p: Path):
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def import_episode_folder(root, writer: PairWriter, source: str = "folder", on_error: str = "raise",
                          instruction_file: str = "instruction.txt") -> ImportReport:
    """``root/<episode>/{instruction.txt, frame images or frames/*}`` → one pair per episode.

    Frames are ordered by natural sort of their file names; the first and last make the pair.
    """
    from PIL import Image, UnidentifiedImageError

    _check_on_error(on_error)
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"episode folder {root} does not exist")
    report = ImportReport(source)
    for ep in sorted((p for p in root.iterdir() if p.is_dir()), key=_natural_key):
        rec = f"{root.name}/{ep.name}"
        fdir = ep / "frames" if (ep / "frames").is_dir() else ep
        frames = sorted((p for p in fdir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES), key=_natural_key)
        ipath = ep / instruction_file
        try:
            if not ipath.is_file():
                raise ValueError(f"missing {instruction_file}")
            if len(frames) < 2:
                raise ValueError(f"needs at least 2 frame images, found {len(frames)}")
            text = ipath.read_text().strip()
            start = np.asarray(Image.open(frames[0]).convert("RGB"))
            goal = np.asarray(Image.open(frames[-1]).convert("RGB"))
        except (ValueError, OSError, UnidentifiedImageError) as err:
            _bad(report, on_error, rec, str(err))
            continue
        _add(writer, report, on_error, rec, start, goal, text)
    return report


# ---------------------------------------------------------------------------------------------
# simulator demonstrations
# ---------------------------------------------------------------------------------------------
def pairs_from_demos(store, writer: PairWriter, source: str = "tabletop", image_key=keys.OBS_IMAGE,
                     on_error: str = "raise", min_reward: float = 0.0) -> ImportReport:
    """Pairs from a ``DemoStore``: each step whose reward exceeds ``min_reward`` (a completed
    sub-goal) gives (image before the step, image after it, that step's instruction) and the step's
    pick/place action when stored.

    The image after step ``t`` is ``("next", *image_key)[t]`` when the episode has it (TorchRL
    rollout layout), else ``image_key[t + 1]``. Rewards come from ``("next", "reward")`` or
    ``"reward"``.
    """
    _check_on_error(on_error)
    report = ImportReport(source)
    next_key = ("next", *image_key) if isinstance(image_key, tuple) else ("next", image_key)
    for i, (td, meta) in enumerate(store):
        rec = f"demo episode {i} (seed {meta.get('seed')})"
        k = td.keys(include_nested=True)
        if image_key not in k:
            _bad(report, on_error, rec, f"no {image_key} in steps")
            continue
        rkey = ("next", keys.REWARD) if ("next", keys.REWARD) in k else keys.REWARD
        if rkey not in k:
            _bad(report, on_error, rec, "no reward in steps")
            continue
        reward = td.get(rkey).reshape(td.batch_size[0], -1)[:, 0].float()
        imgs = td.get(image_key)
        has_next = next_key in k
        nxt = td.get(next_key) if has_next else None
        picks = td.get(keys.ACTION_PICK) if keys.ACTION_PICK in k else None
        places = td.get(keys.ACTION_PLACE) if keys.ACTION_PLACE in k else None
        try:
            instrs = episode_instructions(td, meta)
        except KeyError as err:
            _bad(report, on_error, rec, str(err))
            continue
        for t in range(td.batch_size[0]):
            if float(reward[t]) <= min_reward:
                continue
            if has_next:
                goal = nxt[t]
            elif t + 1 < td.batch_size[0]:
                goal = imgs[t + 1]
            else:
                _bad(report, on_error, f"{rec} step {t}", "last step has no following observation")
                continue
            _add(writer, report, on_error, f"{rec} step {t}", np.asarray(imgs[t]), np.asarray(goal),
                 instrs[t], None if picks is None else picks[t],
                 None if places is None else places[t])
    return report

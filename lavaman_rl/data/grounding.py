"""Referring-expression grounding data in the OCID-Ref layout (paper Table 3(a)).

OCID-Ref ships one JSON per split, ``OCID-Ref/{split}_expressions.json``, mapping an example id to
``{"scene_path": <image path under the OCID-dataset root>, "sentence": <expression>,
"bbox": "[x1, y1, x2, y2]" (pixels, a JSON string), "take_id": <0-20>, ...}``, with the images under
``OCID-dataset/``. The clutter level follows from the take index (OCID: 0-9 free = "Minimum",
10-16 touching = "Medium", 17-20 stacked = "Maximum"); the metric is accuracy at IoU >= 0.25.

``OCIDRefDataset(root, split)`` reads that layout (the real dataset, or one written by
``write_ocidref`` from simulated scenes) and returns samples keyed with ``lavaman_rl.keys``.
"""

from __future__ import annotations

import json
import os
from bisect import bisect_left
from pathlib import Path

import numpy as np
import torch
from PIL import Image
from tensordict import TensorDict
from torch.utils.data import DataLoader
from tqdm import tqdm

from lavaman_rl import keys
from lavaman_rl.atomic import atomic_write, atomic_write_text
from lavaman_rl.images import resize_uint8

CLUTTER_NAMES = ("Minimum", "Medium", "Maximum")
IMAGES_DIR = "OCID-dataset"
EXPRESSIONS = "OCID-Ref/{split}_expressions.json"


def clutter_of(take_id: int) -> int:
    """OCID take index → clutter level 0 (Minimum, takes 0-9), 1 (Medium, 10-16), 2 (Maximum, 17-20)."""
    if not 0 <= int(take_id) <= 20:
        raise ValueError(f"take_id must be in [0, 20], got {take_id}")
    return bisect_left([9, 16, 20], int(take_id))


def parse_box(raw, width: int, height: int, where: str) -> list[float]:
    """OCID-Ref box (JSON string or list ``[x1, y1, x2, y2]`` in pixels) → normalised xyxy in [0, 1]."""
    box = json.loads(raw) if isinstance(raw, str) else raw
    if not (isinstance(box, list) and len(box) == 4 and all(isinstance(v, (int, float)) for v in box)):
        raise ValueError(f"{where}: bbox must be [x1, y1, x2, y2], got {raw!r}")
    x1, y1, x2, y2 = (float(v) for v in box)
    if not (0 <= x1 < x2 <= width and 0 <= y1 < y2 <= height):
        raise ValueError(f"{where}: bbox {box} is not inside the {width}x{height} image with x1 < x2, y1 < y2")
    return [x1 / width, y1 / height, x2 / width, y2 / height]


class OCIDRefDataset(torch.utils.data.Dataset):
    """Examples of one split: ``OBS_IMAGE`` uint8 ``[3, H, W]`` resized to ``image_size``,
    ``INSTRUCTION``, ``GROUNDING_BOX`` float ``[4]`` normalised xyxy, ``("grounding", "clutter")``.

    ``on_error="raise"`` stops at the first bad example (missing image, bad box, empty sentence)
    naming it; ``"skip"`` drops bad examples and counts them in ``self.skipped``.
    """

    def __init__(self, root: str | os.PathLike, split: str = "val", image_size=(224, 224),
                 on_error: str = "raise"):
        if on_error not in ("raise", "skip"):
            raise ValueError(f"on_error must be 'raise' or 'skip', got {on_error!r}")
        self.root = Path(root)
        path = self.root / EXPRESSIONS.format(split=split)
        if not path.is_file():
            raise FileNotFoundError(f"no OCID-Ref expressions for split {split!r}: {path} does not exist "
                                    f"(expected the layout <root>/{EXPRESSIONS} + <root>/{IMAGES_DIR}/...)")
        try:
            raw = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"{path} is not valid JSON: {e}") from e
        self.image_size = tuple(image_size)
        self.examples, self.skipped = [], {}
        sizes: dict[str, tuple[int, int]] = {}
        for ex_id, ex in raw.items():
            where = f"{path.name} example {ex_id}"
            try:
                img = self.root / IMAGES_DIR / ex["scene_path"]
                if not img.is_file():
                    raise FileNotFoundError(f"{where}: image {img} does not exist")
                if not str(ex.get("sentence", "")).strip():
                    raise ValueError(f"{where}: empty sentence")
                if str(img) not in sizes:
                    try:
                        with Image.open(img) as im:
                            im.verify()
                            sizes[str(img)] = im.size
                    except (OSError, SyntaxError) as e:  # PIL: UnidentifiedImageError, truncated files
                        raise ValueError(f"{where}: image {img} is unreadable ({e})") from e
                w, h = sizes[str(img)]
                box = parse_box(ex["bbox"], w, h, where)
                self.examples.append((int(ex_id), str(img), ex["sentence"].strip(), box, clutter_of(ex["take_id"])))
            except (KeyError, ValueError, FileNotFoundError) as e:
                if on_error == "raise":
                    raise type(e)(str(e) if not isinstance(e, KeyError) else f"{where}: missing field {e}") from e
                kind = type(e).__name__
                self.skipped[kind] = self.skipped.get(kind, 0) + 1
        if not self.examples:
            raise ValueError(f"{path}: no usable examples (skipped: {self.skipped})")

    def __len__(self) -> int:
        return len(self.examples)

    def __getitem__(self, i: int) -> TensorDict:
        ex_id, img, sentence, box, clutter = self.examples[i]
        with Image.open(img) as im:
            x = torch.from_numpy(np.array(im.convert("RGB"))).permute(2, 0, 1)
        return TensorDict({
            keys.OBS_IMAGE: resize_uint8(x, self.image_size),
            keys.INSTRUCTION: sentence,
            keys.GROUNDING_BOX: torch.tensor(box, dtype=torch.float32),
            keys.GROUNDING_CLUTTER: torch.tensor(clutter),
            "example_id": torch.tensor(ex_id),
        }, batch_size=[])


def collate(samples: list[TensorDict]) -> TensorDict:
    """Stacks samples; the instruction becomes a list of str."""
    instr = [s[keys.INSTRUCTION] for s in samples]
    td = torch.stack([s.exclude(keys.INSTRUCTION) for s in samples])
    td[keys.INSTRUCTION] = instr
    return td


def write_ocidref(root: str | os.PathLike, split: str, examples: list[dict], images: dict[str, np.ndarray]) -> Path:
    """Writes ``images`` ({scene_path: uint8 [H, W, 3]}) under ``root/OCID-dataset`` and ``examples``
    (dicts with scene_path, sentence, bbox [x1, y1, x2, y2] pixels, take_id, plus any extra fields)
    as ``root/OCID-Ref/{split}_expressions.json`` (atomically, ids in order)."""
    root = Path(root)
    for rel, img in images.items():
        atomic_write(root / IMAGES_DIR / rel, lambda tmp, img=img: Image.fromarray(np.asarray(img, np.uint8)).save(tmp))
    payload = {str(i): {**ex, "bbox": json.dumps([int(v) for v in ex["bbox"]])} for i, ex in enumerate(examples)}
    return atomic_write_text(root / EXPRESSIONS.format(split=split), json.dumps(payload))


def _scene_job(args):
    from lavaman_rl.envs.oopp import load_library
    from lavaman_rl.envs.oopp.grounding import render_scene, scene_expressions

    library_path, seed, clutter, obj_split, per_scene = args
    scene = render_scene(load_library(library_path), seed, clutter, split=obj_split)
    exprs = scene_expressions(scene, np.random.default_rng(seed + 7919), per_scene=per_scene)
    return scene, exprs


def generate_synthetic(root: str | os.PathLike, split: str, n_scenes: int, seed0: int = 0,
                       object_split: str = "train", per_scene: int = 3, workers: int = 2,
                       library: str | None = None) -> Path:
    """Renders ``n_scenes`` simulated cluttered scenes (clutter levels in turn, seeds ``seed0 + i``)
    and writes them in the OCID-Ref layout under ``root``. Skips the work when the split exists."""
    from lavaman_rl.data.executors import Executor, run_tasks

    out = Path(root) / EXPRESSIONS.format(split=split)
    if out.is_file():
        return out
    from lavaman_rl.envs.oopp import load_library
    from lavaman_rl.envs.oopp.grounding import CLUTTER_LEVELS

    lib_path = str(load_library(library).root / "manifest.json")  # build the library once, before workers
    jobs = [(lib_path, seed0 + i, CLUTTER_LEVELS[i % 3], object_split, per_scene) for i in range(n_scenes)]
    examples, images = [], {}
    scenes = run_tasks(_scene_job, [(job,) for job in jobs], Executor(workers=max(1, workers)),
                       desc=f"grounding scenes ({split})")
    for scene, exprs in scenes:
        rel = f"synthetic/{split}/seq{scene.seed:05d}/rgb/result_{scene.take_id:02d}.png"
        images[rel] = scene.image
        for sentence, obj in exprs:
            examples.append({"scene_path": rel, "sentence": sentence, "bbox": list(obj.box), "take_id": scene.take_id,
                             "class": obj.inst.cls, "instance": obj.inst.instance_id, "clutter": scene.clutter})
    return write_ocidref(root, split, examples, images)


FEATURE_KEYS = (keys.FUSED, keys.FUSED_TEXT, keys.TEXT_VALID)  # what backbone_features keeps of the backbone output


def backbone_features(backbone, dataset, batch: int = 32, desc: str = "features") -> TensorDict:
    """Frozen fused features of every example: TensorDict ``[n]`` with FUSED ``[n,N,D]``,
    FUSED_TEXT ``[n,L,D]``, TEXT_VALID, GROUNDING_BOX and GROUNDING_CLUTTER (text padded to the longest)."""
    parts = []
    loader = DataLoader(dataset, batch_size=batch, shuffle=False, collate_fn=collate)
    dev = next(backbone.parameters()).device  # features come back to the host
    with torch.no_grad():
        for td in tqdm(loader, desc=desc, leave=False):
            out = backbone(td.to(dev))
            parts.append({k: out.get(k).cpu() for k in (*FEATURE_KEYS, keys.GROUNDING_BOX, keys.GROUNDING_CLUTTER)})
    length = max(p[keys.TEXT_VALID].shape[1] for p in parts)
    for p in parts:  # right-pad text to a common length (padding is masked out by the head)
        pad = length - p[keys.TEXT_VALID].shape[1]
        if pad:
            p[keys.FUSED_TEXT] = torch.nn.functional.pad(p[keys.FUSED_TEXT], (0, 0, 0, pad))
            p[keys.TEXT_VALID] = torch.nn.functional.pad(p[keys.TEXT_VALID], (0, pad), value=False)
    return torch.cat([TensorDict(p, batch_size=[p[keys.FUSED].shape[0]]) for p in parts])

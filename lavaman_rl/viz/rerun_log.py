"""Small Rerun helpers (rerun-sdk 0.23; files open in the Rerun viewer 0.23.x): a file-backed logger on
a ``step`` timeline and readers.

Usage::

    log = RerunLog("run/pretrain.rrd", app_id="lavaman_pretrain")
    log.send(pairs_blueprint(4, training=True), pairs_series(training=True))  # lavaman_rl.viz.blueprints
    log.step(10)
    log.scalar("loss/train", 0.42)
    log.image("pairs/start", img_chw_uint8)      # JPEG-compressed
    log.text("pairs/instruction", td.get(keys.INSTRUCTION))  # plain text, also from a NonTensorData
    log.close()

    entities(path)                 # {"/loss/train", "/pairs/start", ...}
    scalars(path, "/loss/train")   # [(step, value), ...]

Each ``RerunLog`` owns its own ``RecordingStream`` (no global state), so several can coexist.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path

import numpy as np
import torch

from lavaman_rl.instructions import plain_text

STEP = "step"


def hwc_uint8(img) -> np.ndarray:
    """uint8 image ``[3, H, W]`` / ``[H, W, 3]`` (tensor or array) → contiguous ``[H, W, 3]``."""
    a = img.detach().cpu().numpy() if isinstance(img, torch.Tensor) else np.asarray(img)
    if a.dtype != np.uint8:
        raise ValueError(f"rerun image: expected uint8, got {a.dtype}")
    if a.ndim == 3 and a.shape[0] in (1, 3) and a.shape[-1] not in (1, 3):
        a = a.transpose(1, 2, 0)
    return np.ascontiguousarray(a)


def masked_image(img: torch.Tensor, hidden: torch.Tensor, patch: int, fill: int = 127) -> torch.Tensor:
    """Grey out hidden patches: ``img`` uint8 ``[3, H, W]``, ``hidden`` bool ``[N]`` (row-major over
    the ``(H/p, W/p)`` grid) → uint8 ``[3, H, W]``, what the model sees of the goal image."""
    gh, gw = img.shape[-2] // patch, img.shape[-1] // patch
    if hidden.numel() != gh * gw:
        raise ValueError(f"mask has {hidden.numel()} entries, image grid {gh}x{gw} has {gh * gw}")
    m = hidden.reshape(gh, gw).repeat_interleave(patch, 0).repeat_interleave(patch, 1)
    out = img.clone()
    out[:, : gh * patch, : gw * patch][:, m] = fill
    return out


class RerunLog:
    """Writes a ``.rrd`` file; all calls log at the current ``step`` (set with :meth:`step`)."""

    def __init__(self, path: str | os.PathLike, app_id: str = "lavaman", recording_id: str | None = None,
                 jpeg_quality: int = 90):
        import rerun as rr

        self._rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.jpeg_quality = jpeg_quality
        self.rec = rr.RecordingStream(app_id, recording_id=recording_id or uuid.uuid4().hex)
        self.rec.save(str(self.path))

    def step(self, i: int) -> None:
        self.rec.set_time(STEP, sequence=int(i))

    def time(self, timeline: str, i: int) -> None:
        """Set another sequence timeline (kept for the following calls, like ``step``)."""
        self.rec.set_time(timeline, sequence=int(i))

    def send(self, blueprint, series: dict | None = None) -> None:
        """Send the recording's layout and its series styles (:func:`lavaman_rl.viz.blueprints.send`)."""
        from lavaman_rl.viz.blueprints import send

        send(self.rec, blueprint, series)

    def static(self, entity: str, archetype) -> None:
        """Log ``archetype`` (e.g. a series style) at ``entity`` for all times."""
        self.rec.log(entity, archetype, static=True)

    def scalar(self, entity: str, value: float) -> None:
        self.rec.log(entity, self._rr.Scalars(float(value)))

    def image(self, entity: str, img, jpeg: bool = True) -> None:
        im = self._rr.Image(hwc_uint8(img))
        self.rec.log(entity, im.compress(jpeg_quality=self.jpeg_quality) if jpeg else im)

    def text(self, entity: str, text) -> None:
        """``text``: a string or a TensorDict's text value (:func:`lavaman_rl.instructions.plain_text`)."""
        self.rec.log(entity, self._rr.TextDocument(plain_text(text)))

    def close(self) -> None:
        """Flush the file and release the stream (now, not at interpreter exit, when Rerun's own
        bindings may already be gone); closing twice is a no-op."""
        if self.rec is not None:
            self.rec.flush(blocking=True)
            self.rec = None

    def __enter__(self) -> "RerunLog":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def entities(path: str | os.PathLike) -> set[str]:
    """Entity paths (e.g. ``"/loss/train"``) that hold data in a ``.rrd`` file."""
    import rerun as rr

    rec = rr.dataframe.load_recording(str(path))
    return {c.entity_path for c in rec.schema().component_columns() if not c.entity_path.startswith("/__")}


def scalars(path: str | os.PathLike, entity: str) -> list[tuple[int, float]]:
    """``[(step, value)]`` of a scalar entity logged on the ``step`` timeline, sorted by step."""
    import rerun as rr

    rec = rr.dataframe.load_recording(str(path))
    col = f"{entity}:Scalar"
    table = rec.view(index=STEP, contents=entity).select(STEP, col).read_all()
    steps = table.column(STEP).to_pylist()
    vals = table.column(col).to_pylist()
    out = []
    for s, v in zip(steps, vals):
        if v is None:
            continue
        v = v[0] if isinstance(v, list) else v
        out.append((int(s), float(v)))
    return sorted(out)

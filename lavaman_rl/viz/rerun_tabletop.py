"""Rerun recording of tabletop evaluation episodes (rerun-sdk 0.23; open with the Rerun viewer 0.23.x).

Entities, per method ``m``: ``m/image`` (observation, JPEG) with ``m/image/actions`` (pick and place
markers), ``m/instruction`` (text), ``m/pick_heatmap`` and ``m/place_heatmap`` (softmax maps over the
observation; the place map is maximised over rotations), ``m/goal_pred`` (the goal image the method's
model predicted), ``m/world/points`` (height-map point cloud) with ``m/world/actions`` (3D pick and place
points), ``m/reward`` and ``m/success`` (per step), ``m/episode_reward`` and ``m/episode_success``
(episode totals) and ``m/episode`` (text log lines at each episode's start: task, seed, instruction;
and end: steps, totals).

Timelines: ``step`` (monotonic over the file, the viewer's default), ``step_in_episode`` and ``trial``
(the episode index). An episode of T actions takes T + 1 consecutive steps: one per action (the
observation the action was chosen on, the maps, markers, reward and success), then its last step with
the final observation (after the last action; the maps and markers there are the last action's) and
the episode totals. The layout (:func:`~lavaman_rl.viz.blueprints.tabletop_blueprint`) is sent again
whenever a new method starts, with every method so far.
"""

from __future__ import annotations

import os

import numpy as np
import torch

from lavaman_rl.instructions import plain_text
from lavaman_rl.viz.rerun_log import RerunLog, hwc_uint8

__all__ = ["TabletopRecorder", "heatmap_overlay"]


def heatmap_overlay(image: np.ndarray, heat: np.ndarray, alpha: float = 0.6) -> np.ndarray:
    """``image`` uint8 ``[H, W, 3]``, ``heat`` float ``[H, W]`` (any range) → uint8 ``[H, W, 3]`` overlay."""
    from matplotlib import colormaps

    h = heat.astype(np.float32)
    h = (h - h.min()) / max(float(h.max() - h.min()), 1e-12)
    colour = (colormaps["inferno"](h)[..., :3] * 255.0).astype(np.float32)
    return ((1 - alpha) * image.astype(np.float32) + alpha * colour).clip(0, 255).astype(np.uint8)


class TabletopRecorder:
    """Writes one ``.rrd`` file: per episode ``start_episode``, ``log_step`` per action, ``end_episode``."""

    def __init__(self, path: str | os.PathLike, app_id: str = "lavaman_tabletop", recording_id: str | None = None):
        import rerun as rr

        self.rr = rr
        self.log = RerunLog(path, app_id=app_id, recording_id=recording_id)  # the project's one file-backed stream
        self.path, self.rec = self.log.path, self.log.rec
        self.global_step = 0
        self.episode = -1
        self.episode_step = 0
        self.method = "policy"
        self.methods: list[str] = []

    def _time(self) -> None:
        from lavaman_rl.viz.blueprints import STEP, STEP_IN_EPISODE, TRIAL

        self.rec.set_time(STEP, sequence=self.global_step)
        self.rec.set_time(STEP_IN_EPISODE, sequence=self.episode_step)
        self.rec.set_time(TRIAL, sequence=max(self.episode, 0))

    def start_episode(self, method: str, task: str, seed: int, instruction) -> None:
        """``instruction``: a string or a TensorDict's instruction value (see :mod:`lavaman_rl.instructions`)."""
        from lavaman_rl.viz import blueprints

        rr = self.rr
        self.method = method
        if method not in self.methods:
            self.methods.append(method)
            blueprints.send(self.rec, blueprints.tabletop_blueprint(self.methods), blueprints.tabletop_series(method))
        self.episode += 1
        self.episode_step = 0
        self._time()
        self.rec.log(f"{method}/episode", rr.TextLog(f"start: task={task} seed={seed}: {plain_text(instruction)}"))

    def log_step(
        self,
        image: torch.Tensor,
        height: torch.Tensor,
        instruction,
        pick_prob: torch.Tensor,
        place_prob: torch.Tensor,
        pick_pix: tuple[int, int],
        place_pix: tuple[int, int],
        pick_xyz: tuple[float, float, float],
        place_xyz: tuple[float, float, float],
        reward: float,
        success: bool,
        goal_pred: torch.Tensor | None = None,
        pixel_to_world=None,
    ) -> None:
        """Log one step: ``image`` uint8 ``[3, H, W]``, ``height`` ``[1, H, W]``, ``pick_prob`` ``[H, W]``,
        ``place_prob`` ``[R, H, W]``, pixels as (row, col), world points in metres; ``instruction`` a string
        or a TensorDict's instruction value; ``goal_pred`` uint8 ``[3, H, W]``;
        ``pixel_to_world(rows, cols, height) -> [K, 3]`` draws the height map in 3D."""
        rr, m = self.rr, self.method
        self._time()
        img = hwc_uint8(image)
        self.rec.log(f"{m}/image", rr.Image(img).compress(jpeg_quality=90))
        self.rec.log(f"{m}/instruction", rr.TextDocument(plain_text(instruction)))
        pick_h = pick_prob.detach().float().cpu().numpy()
        place_h = place_prob.detach().float().amax(0).cpu().numpy()
        self.rec.log(f"{m}/pick_heatmap", rr.Image(heatmap_overlay(img, pick_h)).compress(jpeg_quality=90))
        self.rec.log(f"{m}/place_heatmap", rr.Image(heatmap_overlay(img, place_h)).compress(jpeg_quality=90))
        if goal_pred is not None:
            self.rec.log(f"{m}/goal_pred", rr.Image(hwc_uint8(goal_pred)).compress(jpeg_quality=90))
        # Points2D take (x, y) = (col, row)
        self.rec.log(
            f"{m}/image/actions",
            rr.Points2D(
                [[pick_pix[1], pick_pix[0]], [place_pix[1], place_pix[0]]],
                radii=4.0,
                colors=[[0, 255, 0], [255, 0, 255]],
                labels=["pick", "place"],
            ),
        )
        if pixel_to_world is not None:
            self._points(img, height, pixel_to_world)
        self.rec.log(
            f"{m}/world/actions",
            rr.Points3D([pick_xyz, place_xyz], radii=0.01, colors=[[0, 255, 0], [255, 0, 255]], labels=["pick", "place"]),
        )
        self.rec.log(f"{m}/reward", rr.Scalars(float(reward)))
        self.rec.log(f"{m}/success", rr.Scalars(float(bool(success))))
        self.global_step += 1
        self.episode_step += 1

    def _points(self, img: np.ndarray, height: torch.Tensor, pixel_to_world) -> None:
        """Every 4th pixel of the height map ``[1, H, W]`` as coloured 3D points."""
        hgt = height[0] if height.ndim == 3 else height
        rows, cols = torch.meshgrid(torch.arange(0, hgt.shape[0], 4), torch.arange(0, hgt.shape[1], 4), indexing="ij")
        rows, cols = rows.reshape(-1), cols.reshape(-1)
        pts = pixel_to_world(rows, cols, hgt)
        colours = img[rows.numpy(), cols.numpy()]
        self.rec.log(f"{self.method}/world/points", self.rr.Points3D(np.asarray(pts), colors=colours, radii=0.002))

    def end_episode(self, total_reward: float, success: bool, image: torch.Tensor, height: torch.Tensor | None = None,
                    pixel_to_world=None) -> None:
        """The episode's last step: the final observation ``image`` uint8 ``[3, H, W]`` (after the last
        action; its ``height`` ``[1, H, W]`` as 3D points with ``pixel_to_world``) and the totals."""
        rr, m = self.rr, self.method
        self._time()
        img = hwc_uint8(image)
        self.rec.log(f"{m}/image", rr.Image(img).compress(jpeg_quality=90))
        if height is not None and pixel_to_world is not None:
            self._points(img, height, pixel_to_world)
        self.rec.log(f"{m}/episode_reward", rr.Scalars(float(total_reward)))
        self.rec.log(f"{m}/episode_success", rr.Scalars(float(bool(success))))
        self.rec.log(f"{m}/episode", rr.TextLog(f"end after {self.episode_step} steps: episode reward "
                                                f"{float(total_reward):.3f}, success {bool(success)}"))
        self.global_step += 1

    def close(self) -> None:
        self.log.close()
        self.rec.disconnect()

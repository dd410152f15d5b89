"""Reconstruction of the tabletop maps from perspective RGB-D cameras against the env's own maps, for
the correct calibration and for the mistakes ``tests/test_deploy.py`` must catch, plus the time to
render and to fuse one set of frames.

    python benchmarks/deploy_reconstruction.py                       # put-block-in-bowl test seeds 10001, 10003, 10005
    python benchmarks/deploy_reconstruction.py --seeds 10001 --cameras front left

One row per seed and case: the median / p90 |height error| on the env map's occupied cells (> 5 mm),
the mean over all cells, the colour agreement (occupied cells within 32/255 on every channel) and
the share of cells observed before hole filling (``lavaman_rl.deploy.map_agreement``), and how many
occupied cells miss the colour tolerance, with how many of those lie within two cells of a height step.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from scipy import ndimage

from lavaman_rl.deploy import fuse_frames, map_agreement
from lavaman_rl.deploy.sim import WORKSPACE_POSE, render_rgbd, sim_cameras
from lavaman_rl.envs.tabletop import TabletopEnv
from lavaman_rl.threads import set_threads


def _rotations_transposed(cams):
    out = []
    for c in cams:
        t = c.extrinsics.copy()
        t[:3, :3] = t[:3, :3].T
        out.append(dataclasses.replace(c, extrinsics=t))
    return out


def near_steps(height: np.ndarray, step: float = 0.005) -> np.ndarray:
    """Cells within two cells of a height step larger than ``step`` m: bool ``[H, W]``."""
    jump = np.zeros(height.shape, bool)
    jump[1:] |= np.abs(np.diff(height, axis=0)) > step
    jump[:-1] |= np.abs(np.diff(height, axis=0)) > step
    jump[:, 1:] |= np.abs(np.diff(height, axis=1)) > step
    jump[:, :-1] |= np.abs(np.diff(height, axis=1)) > step
    return ndimage.binary_dilation(jump)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--task", default="put-block-in-bowl")
    ap.add_argument("--seeds", type=int, nargs="+", default=[10001, 10003, 10005])
    ap.add_argument("--cameras", nargs="+", default=["front", "left", "right"])
    args = ap.parse_args()
    set_threads(1)
    env = TabletopEnv(args.task, split="test")
    cams = sim_cameras(tuple(args.cameras))
    print(f"{args.task}, cameras {args.cameras} (480x640, 45 deg)")
    print(f"{'seed':>6s}  {'case':28s} {'median mm':>9s} {'p90 mm':>7s} {'mean mm':>7s} {'colour':>6s} {'observed':>8s}"
          "  colour misses (of them near a height step)")
    t_render, t_fuse = [], []
    for seed in args.seeds:
        env.set_seed(seed)
        env.reset()
        color_ref, height_ref = env.world.render()
        t0 = time.perf_counter()
        frames = [render_rgbd(env.world.client, c) for c in cams]
        t1 = time.perf_counter()
        maps = fuse_frames(frames, cams, WORKSPACE_POSE)
        t_render.append(t1 - t0)
        t_fuse.append(time.perf_counter() - t1)
        cases = {
            "correct": maps,
            "camera rotations transposed": fuse_frames(frames, _rotations_transposed(cams), WORKSPACE_POSE),
            "image columns mirrored": fuse_frames([(c[:, ::-1], d[:, ::-1]) for c, d in frames], cams, WORKSPACE_POSE),
            "map rows and columns reversed": dataclasses.replace(maps, color=maps.color[::-1, ::-1],
                                                                 height=maps.height[::-1, ::-1]),
            "workspace_pose forgotten": fuse_frames(frames, cams, None),
        }
        edge = near_steps(height_ref)
        for name, m in cases.items():
            a = map_agreement(m, color_ref, height_ref)
            miss = (np.abs(m.color.astype(int) - color_ref.astype(int)).max(-1) > 32) & (height_ref > 0.005)
            print(f"{seed:6d}  {name:28s} {a['height_error_median_mm']:9.2f} {a['height_error_p90_mm']:7.2f} "
                  f"{a['height_error_mean_mm']:7.2f} {a['color_agreement']:6.3f} {a['observed']:8.3f}"
                  f"  {miss.sum():5d} ({(miss & edge).sum()})")
    env.close()
    print(f"render {np.mean(t_render):.2f} s, fuse {np.mean(t_fuse):.2f} s per set of {len(cams)} frames "
          f"(mean of {len(args.seeds)})")


if __name__ == "__main__":
    main()

"""The camera-to-robot deployment path, run in simulation on a tabletop task.

    python recipes/deploy_tabletop.py policy=oracle episodes=5                  # the task's own oracle
    python recipes/deploy_tabletop.py policy=runs/ft cameras='[front,left]'     # a fine-tuning run dir
    python recipes/deploy_tabletop.py policy=runs/ft/checkpoints/step_000300 figure=docs/img/deploy_maps.png

Each step renders RGB-D frames from the perspective cameras of the simulated rig
(``lavaman_rl.deploy.sim.RIG``), fuses them into the colour and height maps, runs the policy on the
maps and the instruction, turns its actions into base-frame tool poses and executes them through the
PyBullet robot (``lavaman_rl.deploy``, ``docs/deploy.md``). A run dir policy uses the checkpoint its
``results.json`` names (the val-chosen one), else its latest.

Writes ``out/episodes.jsonl`` (one row per episode, with per-step reconstruction metrics; a rerun with
the same settings reuses its rows) and ``out/results.json`` ({settings, summary}); ``figure`` writes a
PNG of the first step's reconstructed maps beside the env's own.
"""

from __future__ import annotations

import json
from pathlib import Path

import hydra
import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from lavaman_rl.atomic import atomic_write_text, save_figure
from lavaman_rl.data.seeds import split_seeds
from lavaman_rl.deploy import DeployPipeline, load_policy
from lavaman_rl.deploy.episode import run_sim_episode, summarise_episodes
from lavaman_rl.evaluate.tabletop import MAX_UNBUILDABLE
from lavaman_rl.deploy.sim import WORKSPACE_POSE, sim_cameras
from lavaman_rl.envs.tabletop import OraclePolicy, SceneBuildError, TabletopEnv
from lavaman_rl.threads import set_threads



def plot_maps(path: Path, plan, color_ref: np.ndarray, height_ref: np.ndarray, title: str) -> None:
    """PNG: env colour, reconstructed colour (with the pick/place points), env height, reconstructed
    height, |height error| — all [320, 160], rows along y, columns along x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lavaman_rl.workspace import xy_to_pixels

    maps = plan.maps
    pix = xy_to_pixels(torch.tensor(np.stack([plan.pick_xyz, plan.place_xyz]))).numpy()
    hmax = max(float(height_ref.max()), 0.01)
    panels = [("env colour", color_ref, {}), ("reconstructed colour", maps.color, {}),
              ("env height (m)", height_ref, {"cmap": "viridis", "vmin": 0, "vmax": hmax}),
              ("reconstructed height (m)", maps.height, {"cmap": "viridis", "vmin": 0, "vmax": hmax}),
              ("|height error| (mm)", np.abs(maps.height - height_ref) * 1e3, {"cmap": "magma", "vmin": 0, "vmax": 10})]
    fig, axes = plt.subplots(1, len(panels), figsize=(11, 4.8))
    for ax, (name, img, kw) in zip(axes, panels):
        im = ax.imshow(img, interpolation="nearest", **kw)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("col v (x)", fontsize=8)
        ax.tick_params(labelsize=7)
        if kw:
            fig.colorbar(im, ax=ax, fraction=0.08, pad=0.03).ax.tick_params(labelsize=7)
    axes[0].set_ylabel("row u (y)", fontsize=8)
    axes[1].plot(pix[0, 1], pix[0, 0], "o", mfc="none", mec="white", ms=10, mew=1.5)
    axes[1].plot(pix[1, 1], pix[1, 0], "x", color="white", ms=10, mew=1.5)
    axes[1].set_title("reconstructed colour\n(o pick, x place)", fontsize=9)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    save_figure(fig, path, dpi=80)


def run(cfg: DictConfig) -> dict:
    set_threads(int(cfg.threads))
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    env = TabletopEnv(cfg.task, split=cfg.split, mode=cfg.mode)
    policy = OraclePolicy(env) if cfg.policy == "oracle" else load_policy(cfg.policy)
    cameras = sim_cameras(tuple(cfg.cameras), tuple(cfg.image_size), float(cfg.fov_y))
    pipeline = DeployPipeline(policy, cameras, WORKSPACE_POSE, fill_holes=bool(cfg.fill_holes))
    settings = {k: OmegaConf.to_container(cfg)[k] for k in
                ("policy", "task", "split", "mode", "cameras", "image_size", "fov_y", "fill_holes", "depth_noise")}
    path = out / "episodes.jsonl"
    done = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            row = json.loads(line) if line.strip() else None
            if row is not None and row.get("settings") == settings:
                done[row["seed"]] = row
    figure = Path(cfg.figure) if cfg.figure else None

    def on_plan(step, plan, color_ref, height_ref):
        nonlocal figure
        if figure is not None and step == 0:
            plot_maps(figure, plan, color_ref, height_ref,
                      f"{cfg.task} seed {env.episode_seed}, {len(cameras)} perspective cameras: "
                      f"\"{env.task.instruction}\"")
            figure = None

    rows, unbuildable = [], []
    n = int(cfg.episodes)
    bar = tqdm(total=n, desc=f"deploy {cfg.policy} {cfg.task}", disable=not cfg.progress, dynamic_ncols=True)
    for seed in split_seeds(cfg.split, 2 * n + MAX_UNBUILDABLE):
        if len(rows) == n:
            break
        if seed in done and figure is None:
            rows.append(done[seed])
        else:
            try:
                row = {"settings": settings, **run_sim_episode(env, pipeline, seed, on_plan, float(cfg.depth_noise))}
            except SceneBuildError:
                unbuildable.append(seed)
                continue
            rows.append(row)
            with open(path, "a") as f:
                f.write(json.dumps(row) + "\n")
        bar.update()
    bar.close()
    env.close()
    if len(rows) < n:
        raise RuntimeError(f"task {cfg.task!r} [{cfg.split}]: only {len(rows)} seeds build a scene, {n} asked for")
    summary = summarise_episodes(rows)
    res = {"settings": settings, "summary": summary, "unbuildable_seeds": unbuildable}
    atomic_write_text(out / "results.json", json.dumps(res, indent=2, sort_keys=True))
    print(f"{cfg.task} [{cfg.split}] policy={cfg.policy} cameras={list(cfg.cameras)} depth_noise={cfg.depth_noise} m")
    print(" seed  success  score  steps  height err median/p90 (mm)  colour agreement  pick z err (mm)  action agreement")
    for r in rows:
        s = summarise_episodes([r])
        print(f" {r['seed']:5d}  {str(r['success']):7s}  {s['score']:5.1f}  {r['steps']:5d}  "
              f"{s['height_error_median_mm']:10.2f} / {s['height_error_p90_mm']:5.2f}  {s['color_agreement']:16.3f}"
              f"  {s['pick_z_error_max_mm']:15.2f}  {s['action_agreement']:16.2f}")
    print(json.dumps(summary, indent=1))
    return res


@hydra.main(version_base=None, config_path="config", config_name="deploy_tabletop")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()

"""One deployment episode in simulation: the whole camera-to-robot path inside a tabletop env's scene.

Every step renders the perspective cameras (``sim.render_rgbd``), fuses and plans on their frames
(:class:`~lavaman_rl.deploy.pipeline.DeployPipeline`), scores the reconstruction against the env's own
orthographic maps and the pick height against the true surface (a vertical ray cast), then executes
the pick and place through the robot interface (:class:`~lavaman_rl.deploy.robot.PyBulletRobot`);
reward and success come from the env's task, exactly as ``TabletopEnv.step`` computes them.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict

from lavaman_rl import keys
from lavaman_rl.data.seeds import SUCCESS_THRESHOLD
from lavaman_rl.workspace import PIXEL_SIZE

from .heightmap import map_agreement
from .pipeline import DeployPipeline, Plan
from .robot import PyBulletRobot, pick_and_place
from .sim import render_rgbd

__all__ = ["run_sim_episode", "summarise_episodes", "SAME_ACTION_MM"]

SAME_ACTION_MM = 2 * PIXEL_SIZE * 1e3  # two cells: the same choice up to the pixel grid


def run_sim_episode(env, pipeline: DeployPipeline, seed: int, on_plan=None, depth_noise: float = 0.0) -> dict:
    """Reset ``env`` (a ``TabletopEnv``) to scene ``seed`` and run the pipeline until the task is done
    or its ``max_steps``. ``depth_noise`` (m) adds zero-mean Gaussian noise of that standard deviation to
    every depth reading (seeded by ``seed``), a stand-in for a real sensor's. ``on_plan(step, plan,
    color_ref, height_ref)`` is called before each execution. Returns ``{seed, total_reward, success, steps, steps_detail: [per-step reconstruction
    metrics (``map_agreement``), pick_z_error_mm, pick_shift_mm / place_shift_mm (distance between the
    actions chosen on the reconstructed maps and on the env's own maps), picked]}``."""
    if env.task.primitive != "pick_place":
        raise ValueError(f"task {env.task_name!r} uses the {env.task.primitive!r} primitive; the deployment "
                         "path executes pick-and-place tasks")
    env.set_seed(seed)
    env.reset()
    robot = PyBulletRobot(env.world)
    rng = np.random.default_rng(seed)
    total, success, detail = 0.0, False, []
    for step in range(env.max_steps):
        frames = [render_rgbd(env.world.client, c) for c in pipeline.cameras]
        if depth_noise > 0:
            frames = [(c, np.where(d > 0, d + rng.normal(0.0, depth_noise, d.shape), 0.0).astype(np.float32))
                      for c, d in frames]
        color_ref, height_ref = env.world.render()
        plan: Plan = pipeline.plan(frames, env.task.instruction)
        if on_plan is not None:
            on_plan(step, plan, color_ref, height_ref)
        _, surface_z = env.world.body_under(plan.pick_xyz[:2])
        row = map_agreement(plan.maps, color_ref, height_ref)
        row["pick_z_error_mm"] = abs(float(plan.pick_xyz[2]) - surface_z) * 1e3
        # the same policy on the env's own maps: how far its choice moves because of the reconstruction
        ref = pipeline.policy(TensorDict({
            keys.OBS_IMAGE: torch.from_numpy(np.ascontiguousarray(color_ref.transpose(2, 0, 1))),
            keys.OBS_HEIGHT: torch.from_numpy(height_ref)[None], keys.INSTRUCTION: env.task.instruction,
        }, batch_size=[]))
        for name, key, xyz in (("pick", keys.ACTION_PICK, plan.pick_xyz), ("place", keys.ACTION_PLACE, plan.place_xyz)):
            row[f"{name}_shift_mm"] = float(np.linalg.norm(ref.get(key)[:2].double().numpy() - xyz[:2])) * 1e3
        row["picked"] = pick_and_place(robot, plan.pick, plan.place)
        total += env.task.reward(env.world)
        detail.append(row)
        success = env.task.done() or total > SUCCESS_THRESHOLD
        if success:
            break
    return {"seed": int(seed), "total_reward": float(total), "success": bool(success), "steps": len(detail),
            "steps_detail": detail}


def summarise_episodes(rows: list[dict]) -> dict:
    """Success rate, mean score (total reward × 100), the per-step reconstruction metrics averaged over
    every step of ``rows`` (``run_sim_episode`` results) and ``action_agreement``, the fraction of steps
    whose pick and place both lie within ``SAME_ACTION_MM`` of the policy's choice on the env's maps."""
    steps = [s for r in rows for s in r["steps_detail"]]
    out = {"n_episodes": len(rows), "success_rate": float(np.mean([r["success"] for r in rows])),
           "score": float(100 * np.mean([r["total_reward"] for r in rows])), "n_steps": len(steps)}
    for k in ("height_error_median_mm", "height_error_p90_mm", "color_agreement", "height_error_mean_mm",
              "observed", "pick_z_error_mm"):
        out[k] = float(np.nanmean([s[k] for s in steps]))
    out["pick_z_error_max_mm"] = float(max(s["pick_z_error_mm"] for s in steps))
    # steps where the policy chose the same pick and place (within two cells) on both kinds of maps
    out["action_agreement"] = float(np.mean([max(s["pick_shift_mm"], s["place_shift_mm"]) <= SAME_ACTION_MM
                                             for s in steps]))
    return out

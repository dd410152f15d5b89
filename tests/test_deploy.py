"""Deployment path: binning, perspective RGB-D reconstruction against the env's own maps, the oracle
through maps → poses → robot, a trained-policy checkpoint through the pipeline, and bad input."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from lavaman_rl import keys
from lavaman_rl.deploy import CameraSpec, DeployPipeline, Pose, PyBulletRobot, bin_points, fuse_frames, load_policy
from lavaman_rl.deploy.episode import run_sim_episode
from lavaman_rl.deploy.heightmap import map_agreement
from lavaman_rl.deploy.robot import pick_and_place
from lavaman_rl.deploy.sim import WORKSPACE_POSE, render_rgbd, sim_cameras
from lavaman_rl.envs.tabletop import BOUNDS, PIXEL_SIZE, OraclePolicy, TabletopEnv
from lavaman_rl.envs.tabletop.world import ROBOT_BASE
from lavaman_rl.workspace import pixels_to_xyz

torch.set_num_threads(1)

# Thresholds from `python benchmarks/deploy_reconstruction.py` (put-block-in-bowl test seeds 10001/10003/10005,
# three 480x640 cameras, docs/deploy.md): the correct path measures a median height error of 0.00 mm on
# occupied cells and a colour agreement of 0.938-0.943; transposed rotations, mirrored image columns, a
# reversed map or a forgotten workspace pose measure >= 30 mm and <= 0.25. The thresholds sit between,
# with wide margins on both sides.
MAX_MEDIAN_MM = 2.0
MIN_COLOR_AGREEMENT = 0.85


def cell_centre(row, col, z=0.0):
    return [BOUNDS[0, 0] + (col + 0.5) * PIXEL_SIZE, BOUNDS[1, 0] + (row + 0.5) * PIXEL_SIZE, z]


def test_binning_highest_point_wins_with_its_colour():
    pts = np.array([
        cell_centre(20, 10, 0.01), cell_centre(20, 10, 0.03), cell_centre(20, 10, 0.02),  # one cell, 3 points
        cell_centre(300, 150, -0.004),  # slightly under the table: kept, clipped to 0
        cell_centre(5, 5, 0.5),  # above the bounds: dropped
        [BOUNDS[0, 1] + 0.01, 0.0, 0.02],  # outside x: dropped
    ])
    cols = np.array([[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9], [7, 7, 7], [8, 8, 8]], np.uint8)
    m = bin_points(pts, cols, fill_holes=False)
    assert m.height.shape == (320, 160) and m.height.dtype == np.float32
    assert m.height[20, 10] == pytest.approx(0.03) and m.color[20, 10].tolist() == [0, 255, 0]
    assert m.observed[300, 150] and m.height[300, 150] == 0 and m.color[300, 150].tolist() == [9, 9, 9]
    assert m.observed.sum() == 2 and m.height[5, 5] == 0 and not m.observed[5, 5]
    assert not m.observed[10, 20]  # rows run along y, columns along x: (10, 20) is another cell
    filled = bin_points(pts, cols, fill_holes=True)
    assert filled.height[22, 12] == pytest.approx(0.03) and filled.color[22, 12].tolist() == [0, 255, 0]
    assert filled.color[310, 155].tolist() == [9, 9, 9]  # nearest observed cell
    assert np.array_equal(filled.observed, m.observed)


@pytest.fixture(scope="module")
def scene():
    env = TabletopEnv("put-block-in-bowl", split="test")
    env.set_seed(10001)
    env.reset()
    cams = sim_cameras(("front", "left", "right"))
    frames = [render_rgbd(env.world.client, c) for c in cams]
    color_ref, height_ref = env.world.render()
    yield env, cams, frames, color_ref, height_ref
    env.close()


def _agrees(maps, color_ref, height_ref) -> bool:
    a = map_agreement(maps, color_ref, height_ref)
    return a["height_error_median_mm"] < MAX_MEDIAN_MM and a["color_agreement"] > MIN_COLOR_AGREEMENT


def test_perspective_reconstruction_matches_the_env_maps(scene):
    env, cams, frames, color_ref, height_ref = scene
    maps = fuse_frames(frames, cams, WORKSPACE_POSE)
    a = map_agreement(maps, color_ref, height_ref)
    assert a["occupied_cells"] > 500  # the blocks and bowl walls are in the comparison
    assert a["height_error_median_mm"] < MAX_MEDIAN_MM and a["color_agreement"] > MIN_COLOR_AGREEMENT, a
    assert a["observed"] > 0.95 and a["height_error_mean_mm"] < 2.0, a
    two = fuse_frames(frames[1:], cams[1:], WORKSPACE_POSE)
    assert _agrees(two, color_ref, height_ref)
    # the same metric rejects the classic calibration and layout mistakes
    rot_t = [dataclasses.replace(c, extrinsics=np.block([[c.extrinsics[:3, :3].T, c.extrinsics[:3, 3:]],
                                                        [np.array([[0, 0, 0, 1.0]])]])) for c in cams]
    assert not _agrees(fuse_frames(frames, rot_t, WORKSPACE_POSE), color_ref, height_ref)
    mirrored = [(c[:, ::-1], d[:, ::-1]) for c, d in frames]  # image columns read the wrong way round
    assert not _agrees(fuse_frames(mirrored, cams, WORKSPACE_POSE), color_ref, height_ref)
    swapped = dataclasses.replace(maps, color=maps.color[::-1, ::-1], height=maps.height[::-1, ::-1])
    assert not _agrees(swapped, color_ref, height_ref)
    no_base = fuse_frames(frames, cams, None)  # the 10 cm base offset forgotten
    assert not _agrees(no_base, color_ref, height_ref)


def test_pose_conventions():
    p = Pose.from_workspace([0.5, 0.1, 0.04], math.pi / 2, WORKSPACE_POSE)
    assert np.allclose(p.position, [0.5 - ROBOT_BASE[0], 0.1, 0.04])
    assert np.allclose(p.quaternion, [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)])  # xyzw
    assert np.allclose(p.raised(0.2).position, p.position + [0, 0, 0.2])
    turned = np.eye(4)
    turned[:2, :2] = [[0, -1], [1, 0]]  # workspace turned 90 degrees in the base frame
    q = Pose.from_workspace([1.0, 0.0, 0.0], 0.0, turned)
    assert np.allclose(q.position, [0, 1, 0]) and np.allclose(q.quaternion, p.quaternion)


@pytest.mark.parametrize("seed", [10001, 10003])
def test_oracle_through_cameras_poses_and_robot_succeeds(seed):
    env = TabletopEnv("put-block-in-bowl", split="test")
    pipeline = DeployPipeline(OraclePolicy(env), sim_cameras(("left", "right")), WORKSPACE_POSE)
    plans = []
    res = run_sim_episode(env, pipeline, seed, on_plan=lambda step, plan, c, h: plans.append(plan))
    assert res["success"] and res["total_reward"] > 0.99, res
    for row, plan in zip(res["steps_detail"], plans):
        assert row["picked"] and row["pick_z_error_mm"] < 2.0, row
        assert np.allclose(plan.pick.position, plan.pick_xyz - ROBOT_BASE)  # base frame = world - base offset
        assert plan.place_xyz[2] >= plan.pick_xyz[2] - 1e-6  # lifted by the carried block
    # the robot interface honours the base frame: the world tip lands at base pose + base offset
    robot = PyBulletRobot(env.world)
    target = Pose.from_workspace([0.5, 0.2, 0.1], 0.3, WORKSPACE_POSE)
    robot.move_to(target)
    assert np.allclose(env.world.tip_position(), [0.5, 0.2, 0.1], atol=5e-3)
    env.close()


def test_wrong_workspace_pose_misses_the_pick():
    env = TabletopEnv("put-block-in-bowl", split="test")
    env.set_seed(10003)
    env.reset()
    cams = sim_cameras(("left", "right"))
    frames = [render_rgbd(env.world.client, c) for c in cams]
    plan = DeployPipeline(OraclePolicy(env), cams, None).plan(frames, env.task.instruction)
    assert not pick_and_place(PyBulletRobot(env.world), plan.pick, plan.place)
    env.close()


def test_trained_policy_checkpoint_through_the_pipeline(tmp_path, scene):
    from lavaman_rl.core.checkpoint import save_checkpoint
    from lavaman_rl.modules.heads.affordance import save_affordance
    from lavaman_rl.train.affordance import build_model

    env, cams, frames, _, _ = scene
    save_checkpoint(tmp_path / "run" / "checkpoints", 1, build_model(None, "tiny"), write_model=save_affordance)
    policy = load_policy(tmp_path / "run")  # a fine-tuning run dir: its latest checkpoint
    plan = DeployPipeline(policy, cams, WORKSPACE_POSE).plan(frames, env.task.instruction)
    td = plan.td
    height = td[keys.OBS_HEIGHT][None]
    pick = pixels_to_xyz(td[keys.AFFORD_PICK_PIX][None], height)[0].double().numpy()
    place = pixels_to_xyz(td[keys.AFFORD_PLACE_PIX][None], height)[0].double().numpy()
    assert np.allclose(plan.pick_xyz, pick) and np.allclose(plan.place_xyz[:2], place[:2])
    assert plan.place_xyz[2] == pytest.approx(place[2] + pick[2])
    assert plan.place_yaw == pytest.approx(float(td[keys.ACTION_PLACE][2]))
    with pytest.raises(FileNotFoundError, match="neither a checkpoint"):
        load_policy(tmp_path / "empty")


def test_bad_input_names_the_problem(scene):
    env, cams, frames, _, _ = scene
    cam = cams[0]
    with pytest.raises(ValueError, match="missing intrinsics"):
        CameraSpec(None, cam.extrinsics, cam.image_size, "front")
    with pytest.raises(ValueError, match="'front': extrinsics .* non-finite"):
        CameraSpec(cam.intrinsics, np.full((4, 4), np.nan), cam.image_size, "front")
    with pytest.raises(ValueError, match="last row must be"):
        CameraSpec(cam.intrinsics, cam.extrinsics.T, cam.image_size, "front")
    color, depth = frames[0]
    with pytest.raises(ValueError, match=r"'front': depth frame must be \[H, W\] = \[480, 640\].*\[240, 320\]"):
        fuse_frames([(color, depth[::2, ::2])], [cam])
    with pytest.raises(ValueError, match="colour frame must be"):
        fuse_frames([(color[:, :600], depth)], [cam])
    with pytest.raises(ValueError, match="2 frames for 1 cameras"):
        fuse_frames(frames[:2], [cam])
    with pytest.raises(ValueError, match="none of the .* points lies inside the workspace bounds"):
        fuse_frames([(color, depth + 5.0)], [cam], WORKSPACE_POSE)  # depth in the wrong units
    away = dataclasses.replace(cam, extrinsics=np.linalg.inv(cam.extrinsics))  # base-to-camera given instead
    with pytest.raises(ValueError, match="none of the .* points lies inside the workspace bounds"):
        fuse_frames([(color, depth)], [away], WORKSPACE_POSE)
    with pytest.raises(ValueError, match="instruction"):
        DeployPipeline(OraclePolicy(env), cams, WORKSPACE_POSE).plan(frames, "")

"""PushT-3D: observation contract, gym-pusht parity, physics sanity, determinism, expert."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from shapely.geometry import Point

from lerobot_lpaf.envs import PUSHT3D_ID
from lerobot_lpaf.envs.camera import CameraPose
from lerobot_lpaf.envs.experts import make_expert
from lerobot_lpaf.envs.pusht3d import GOAL_POSE, PushT3DEnv, goal_coverage, t_geometry

SIZE = 48


@pytest.fixture(scope="module")
def env():
    env = PushT3DEnv(image_size=SIZE, render_size=64)
    yield env
    env.close()


def _hold(env, target, steps):
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(np.asarray(target, dtype=np.float32))
    return obs, info


def test_observation_contract(env):
    obs, info = env.reset(seed=3)
    assert set(obs) == {"pixels", "agent_pos"}
    assert set(obs["pixels"]) == {"global", "wrist"}
    for image in obs["pixels"].values():
        assert image.dtype == np.uint8 and image.shape == (SIZE, SIZE, 3)
    assert obs["agent_pos"].dtype == np.float32 and obs["agent_pos"].shape == (2,)
    assert env.observation_space.contains(obs)
    assert info["is_success"] is False and info["task"] == env.task_description == env.task
    assert "T-shaped block" in env.task_description
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert isinstance(reward, float) and 0.0 <= reward <= 1.0
    assert set(info) >= {"is_success", "task", "coverage"}
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (64, 64, 3)
    with pytest.raises(ValueError, match="action must be 2 finite numbers"):
        env.step(np.array([np.nan, 3.0]))


def test_wrist_can_be_disabled():
    env = PushT3DEnv(image_size=SIZE, wrist_enabled=False)
    obs, _ = env.reset(seed=0)
    assert set(obs["pixels"]) == {"global"}
    assert "wrist" not in env.observation_space["pixels"].spaces
    env.close()


def test_landmark_is_the_default_in_a_colour_no_task_object_has():
    from lerobot_lpaf.envs.pusht3d import BLOCK_RGBA, GOAL_RGBA
    from lerobot_lpaf.envs.scene import LANDMARK_RGBA, PUSHER_RGBA

    default, symmetric = PushT3DEnv(image_size=SIZE), PushT3DEnv(image_size=SIZE, landmark=False)
    try:
        assert default.landmark is True and 'name="landmark"' in default.sim.xml
        assert symmetric.landmark is False and "landmark" not in symmetric.sim.xml
        # Not the slate grey of the T block (buttons3d's blue-grey landmark nearly is), the goal or the pusher.
        block, goal = (np.array(c.split(), dtype=float)[:3] for c in (BLOCK_RGBA, GOAL_RGBA))
        assert np.linalg.norm(np.subtract(LANDMARK_RGBA[:3], block)) < 0.15
        for colour in (block, goal, PUSHER_RGBA[:3]):
            assert np.linalg.norm(np.subtract(default.landmark_rgba[:3], colour)) > 0.35, colour
    finally:
        default.close()
        symmetric.close()


def test_initial_state_distribution_is_gym_pushts(env):
    for seed in (0, 7, 123):
        obs, _ = env.reset(seed=seed)
        rs = np.random.RandomState(seed=seed)
        expected = [rs.randint(50, 450), rs.randint(50, 450), rs.randint(100, 400), rs.randint(100, 400)]
        angle = rs.randn() * 2 * np.pi - np.pi
        np.testing.assert_allclose(obs["agent_pos"], expected[:2], atol=1e-3)
        np.testing.assert_allclose(env.block_pose(), [*expected[2:], angle], atol=1e-9)
    # Seed 91 draws the pusher inside the T: the block is moved the shortest way out, angle unchanged.
    obs, _ = env.reset(seed=91)
    rs = np.random.RandomState(seed=91)
    drawn = np.array(
        [rs.randint(50, 450) for _ in range(2)] + [rs.randint(100, 400) for _ in range(2)], float
    )
    angle = rs.randn() * 2 * np.pi - np.pi
    assert t_geometry(np.array([*drawn[2:], angle])).contains(Point(drawn[:2]))
    pose = env.block_pose()
    np.testing.assert_allclose(obs["agent_pos"], drawn[:2], atol=1e-3)
    assert pose[2] == pytest.approx(angle) and 0 < np.linalg.norm(pose[:2] - drawn[2:]) < 45
    assert t_geometry(pose).distance(Point(drawn[:2])) == pytest.approx(15.5, abs=0.05)


def test_coverage_success_and_reward(env):
    assert goal_coverage(GOAL_POSE, t_geometry(GOAL_POSE)) == pytest.approx(1.0)
    env.reset(seed=0, options={"reset_to_state": [60, 60, *GOAL_POSE]})
    _, reward, terminated, _, info = env.step(np.array([60, 60], dtype=np.float32))
    assert info["is_success"] and terminated and reward == pytest.approx(1.0)
    env.reset(seed=0, options={"reset_to_state": [60, 60, 256, 266, GOAL_POSE[2]]})  # 10 px off
    _, reward, terminated, _, info = env.step(np.array([60, 60], dtype=np.float32))
    assert not info["is_success"] and not terminated
    assert 0.5 < info["coverage"] < 0.95 and reward == pytest.approx(info["coverage"] / 0.95)


def test_straight_push_moves_block_then_it_stays(env):
    env.reset(seed=0, options={"reset_to_state": [256, 200, 256, 300, 0.0]})
    for k in range(1, 9):  # push down (+y) at 20 px / step, up to a target of 360
        env.step(np.array([256, 200 + 20 * k], dtype=np.float32))
    moving = env.block_pose()
    assert moving[1] > 340  # it moved along while the pusher was still moving fast
    env.step(np.array([256, 250], dtype=np.float32))  # pull the pusher back at full speed
    stopped = env.block_pose()
    _hold(env, [256, 250], 5)
    np.testing.assert_allclose(env.block_pose(), stopped, atol=0.5)  # quasi-static: no gliding
    assert abs(stopped[0] - 256) < 1 and abs(stopped[2]) < 0.01 and stopped[1] - moving[1] < 8
    # Pushing to a target and holding there leaves the bar's top edge at target + pusher radius.
    env.reset(seed=0, options={"reset_to_state": [256, 200, 256, 300, 0.0]})
    _hold(env, [256, 360], 12)
    assert env.block_pose()[1] == pytest.approx(375.0, abs=1.5)
    # Pushing off-centre (left of the bar's middle) turns the block as well.
    env.reset(seed=0, options={"reset_to_state": [206, 250, 256, 300, 0.0]})
    for k in range(10):
        env.step(np.array([206, 270 + 10 * k], dtype=np.float32))
    assert env.block_pose()[2] < -0.2
    # Without contact the block does not move at all.
    env.reset(seed=0, options={"reset_to_state": [60, 60, 256, 300, 1.0]})
    _hold(env, [100, 60], 5)
    np.testing.assert_allclose(env.block_pose(), [256, 300, 1.0], atol=1e-6)


def test_walls_stop_pusher_and_block(env):
    env.reset(seed=0, options={"reset_to_state": [100, 100, 300, 300, 0.0]})
    obs, _ = _hold(env, [0, 0], 15)
    np.testing.assert_allclose(obs["agent_pos"], [22, 22], atol=2.0)  # 7 px wall face + 15 px radius
    env.reset(seed=0, options={"reset_to_state": [256, 100, 256, 300, 0.0]})
    obs, _ = _hold(env, [256, 512], 30)
    block = env.block_pose()
    assert abs(block[1] + 120 - 504) < 2  # the stem tip stops at the wall face (504 px)
    assert abs(block[1] - 15 - obs["agent_pos"][1]) < 2  # the pusher stops at the bar, full force on it


def test_determinism_same_seed_same_frames():
    a, b = PushT3DEnv(image_size=SIZE), PushT3DEnv(image_size=SIZE)
    rng = np.random.default_rng(0)
    actions = rng.uniform(100, 400, size=(6, 2)).astype(np.float32)
    obs_a, _ = a.reset(seed=11)
    obs_b, _ = b.reset(seed=11)
    for action in actions:
        obs_a, *_ = a.step(action)
        obs_b, *_ = b.step(action)
    for cam in ("global", "wrist"):
        np.testing.assert_array_equal(obs_a["pixels"][cam], obs_b["pixels"][cam])
    np.testing.assert_array_equal(obs_a["agent_pos"], obs_b["agent_pos"])
    obs_c, _ = b.reset(seed=12)
    assert not np.array_equal(obs_c["pixels"]["global"], a.reset(seed=11)[0]["pixels"]["global"])
    a.close()
    b.close()


def test_per_episode_camera_randomisation():
    env = PushT3DEnv(image_size=SIZE, camera_azimuth_range=(-90.0, 90.0), camera_elevation_range=(40.0, 70.0))
    fixed = PushT3DEnv(image_size=SIZE)
    azimuths = []
    for seed in range(6):
        env.reset(seed=seed)
        fixed.reset(seed=seed)
        pose = env.camera_pose
        assert -90 <= pose.azimuth_deg <= 90 and 40 <= pose.elevation_deg <= 70
        assert pose.distance_m == fixed.camera_pose.distance_m
        np.testing.assert_array_equal(env.block_pose(), fixed.block_pose())  # initial state unaffected
        azimuths.append(pose.azimuth_deg)
    assert len(set(azimuths)) == 6
    env.reset(seed=2)
    assert env.camera_pose.azimuth_deg == azimuths[2]  # same seed, same camera
    with pytest.raises(ValueError, match="camera_elevation_range"):
        PushT3DEnv(camera_elevation_range=(40.0, 95.0))
    env.close()
    fixed.close()


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"camera_elevation": 95}, "PushT3DEnv.camera_elevation"),
        ({"camera_distance": 0.1}, "PushT3DEnv.camera_distance"),
        ({"camera_fovy": 200}, "PushT3DEnv.camera_fovy"),
        ({"camera_azimuth": float("nan")}, "PushT3DEnv.camera_azimuth"),
        ({"wrist_fovy": 1}, "PushT3DEnv.wrist_fovy"),
        ({"camera_azimuth_range": (30, -30)}, "lo <= hi"),
        ({"image_size": 8}, "image_size"),
    ],
)
def test_env_rejects_bad_camera_kwargs(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        PushT3DEnv(**kwargs)


def test_gym_make_and_render_global_views():
    env = gym.make(PUSHT3D_ID, image_size=SIZE, max_episode_steps=5)
    obs, _ = env.reset(seed=0)
    views = env.unwrapped.render_global_views({"global": env.unwrapped.camera_pose, "p45": CameraPose(45.0)})
    np.testing.assert_array_equal(views["global"], obs["pixels"]["global"])
    truncated = False
    for _ in range(5):
        _, _, terminated, truncated, _ = env.step(obs["agent_pos"])
    assert truncated and not terminated
    env.close()


@pytest.mark.parametrize("seed", [0, 5])
def test_expert_solves_fixed_seeds(seed):
    env = gym.make(PUSHT3D_ID, image_size=32, max_episode_steps=300)
    env.reset(seed=seed)
    expert = make_expert(env)
    expert.reset(env)
    info, terminated, truncated = {}, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(expert.act(env))
    assert info["is_success"] and terminated
    env.close()


def test_initial_coverage_is_the_coverage_of_the_block_where_the_episode_starts():
    """The report's 'block untouched' row: computed without a simulation, equal to the env's coverage after a
    reset with the same seed."""
    from lerobot_lpaf.envs.pusht3d import PushT3DEnv, initial_coverage

    env = PushT3DEnv(image_size=32)
    try:
        for seed in (0, 900003):
            env.reset(seed=seed)
            assert initial_coverage(seed) == pytest.approx(env.coverage())
    finally:
        env.close()

"""How the global camera moves: per-episode randomisation of every pose parameter (from the episode seed) and
drift during an episode, in the env, its LeRobot config and its CLI."""

from __future__ import annotations

import math
from dataclasses import dataclass

import draccus
import numpy as np
import pytest
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env, make_env_config

from lerobot_lpaf.envs.buttons3d import Buttons3DEnv
from lerobot_lpaf.envs.camera import (
    CAMERA_RNG_SALT,
    CameraDrift,
    CameraPose,
    PoseRanges,
    check_camera_drift,
    drift_pose,
    drift_rng,
)
from lerobot_lpaf.envs.pusht3d import PushT3DEnv

SIZE = 32


@dataclass
class _Cli:
    env: EnvConfig


# --- per-episode randomisation --------------------------------------------------------------------------------
def test_every_pose_parameter_is_randomised_from_the_episode_seed():
    ranges = dict(
        camera_azimuth_range=(-180.0, 180.0),
        camera_elevation_range=(35.0, 75.0),
        camera_distance_range=(0.8, 1.05),
        camera_fovy_range=(35.0, 60.0),
        camera_roll_range=(-10.0, 10.0),
        camera_target_offset_range=0.05,
    )
    env = PushT3DEnv(image_size=SIZE, wrist_enabled=False, camera_target_offset=(0.02, 0.0), **ranges)
    poses = []
    for seed in range(8):
        env.reset(seed=seed)
        pose = env.camera_pose
        assert -180 <= pose.azimuth_deg <= 180 and 35 <= pose.elevation_deg <= 75
        assert 0.8 <= pose.distance_m <= 1.05 and 35 <= pose.fovy_deg <= 60 and -10 <= pose.roll_deg <= 10
        assert math.dist(pose.target_offset_m, (0.02, 0.0)) <= 0.05 + 1e-12
        poses.append(pose)
    for name in ("azimuth_deg", "elevation_deg", "distance_m", "fovy_deg", "roll_deg", "target_offset_m"):
        assert len({getattr(p, name) for p in poses}) == 8, name
    # The same seed gives the same pose (and frame), in this env and in a fresh one; the pose is a pure
    # function of (base pose, ranges, seed).
    frame = env.reset(seed=5)[0]["pixels"]["global"]
    assert env.camera_pose == poses[5]
    other = PushT3DEnv(image_size=SIZE, wrist_enabled=False, camera_target_offset=(0.02, 0.0), **ranges)
    np.testing.assert_array_equal(other.reset(seed=5)[0]["pixels"]["global"], frame)
    cfg = make_env_config("pusht3d", camera_target_offset=(0.02, 0.0), **ranges)
    assert cfg.camera_ranges.sample(cfg.camera_pose, 5) == poses[5]
    env.close()
    other.close()


def test_older_ranges_draw_the_same_poses_as_before():
    """Configs that only randomise azimuth / elevation / distance / fovy draw what they drew before roll and
    offset existed (the same generator and order), so earlier augmentation runs stay reproducible."""
    ranges = PoseRanges(azimuth_deg=(-90.0, 90.0), fovy_deg=(35.0, 60.0))
    for seed in (0, 7, 123):
        rng = np.random.default_rng([seed, CAMERA_RNG_SALT])
        az, fovy = rng.uniform(-90.0, 90.0), rng.uniform(35.0, 60.0)
        assert ranges.sample(CameraPose(0.0), seed) == CameraPose(float(az), fovy_deg=float(fovy))
    assert PoseRanges().sample(CameraPose(12.0), 3) == CameraPose(12.0)


def test_target_offset_draws_cover_the_disc_uniformly():
    ranges = PoseRanges(target_offset_radius_m=0.05)
    offsets = np.array([ranges.sample(CameraPose(0.0), s).target_offset_m for s in range(2000)])
    radii = np.linalg.norm(offsets, axis=1)
    assert radii.max() <= 0.05 and np.mean(radii < 0.05 / math.sqrt(2)) == pytest.approx(0.5, abs=0.05)
    assert np.abs(offsets.mean(axis=0)).max() < 0.003


# --- drift ------------------------------------------------------------------------------------------------------
def _rollout(env, seed, steps=4):
    obs, _ = env.reset(seed=seed)
    poses, frames, wrist, state, rewards = [env.camera_pose], [obs["pixels"]["global"]], [], [], []
    for t in range(steps):
        obs, reward, *_ = env.step(np.array([200.0 + 10 * t, 300.0]))
        poses.append(env.camera_pose)
        frames.append(obs["pixels"]["global"])
        wrist.append(obs["pixels"]["wrist"])
        state.append(obs["agent_pos"])
        rewards.append(reward)
    return poses, frames, wrist, state, rewards


def test_random_walk_drift_is_deterministic_given_the_episode_seed():
    drift = CameraDrift(azimuth=2.0, elevation=1.0, distance=0.01, fovy=1.0, roll=2.0, target_offset=0.005)
    env = PushT3DEnv(image_size=SIZE, camera_drift=drift)
    still = PushT3DEnv(image_size=SIZE)
    poses, frames, wrist, state, rewards = _rollout(env, seed=3)
    # Consecutive frames see the camera from poses that differ in every parameter.
    for a, b in zip(poses[:-1], poses[1:], strict=True):
        assert a.azimuth_deg != b.azimuth_deg and a.elevation_deg != b.elevation_deg
        assert a.distance_m != b.distance_m and a.fovy_deg != b.fovy_deg and a.roll_deg != b.roll_deg
        assert a.target_offset_m[0] != b.target_offset_m[0] and a.target_offset_m[1] != b.target_offset_m[1]
    assert not np.array_equal(frames[-1], frames[-2])
    # The path is the random walk of the episode's drift generator: same seed, same path and frames.
    rng, expected = drift_rng(3), [poses[0]]
    for _ in range(4):
        expected.append(drift_pose(expected[-1], drift, rng))
    assert poses == expected
    poses_again, frames_again, *_ = _rollout(env, seed=3)
    assert poses_again == poses
    for a, b in zip(frames, frames_again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert _rollout(env, seed=4)[0][1:] != poses[1:]
    # Only the global camera moves: physics, rewards, the wrist camera and the first frame are as without drift.
    s_poses, s_frames, s_wrist, s_state, s_rewards = _rollout(still, seed=3)
    assert all(p == s_poses[0] for p in s_poses)
    np.testing.assert_array_equal(frames[0], s_frames[0])
    np.testing.assert_array_equal(np.array(state), np.array(s_state))
    assert rewards == s_rewards
    for a, b in zip(wrist, s_wrist, strict=True):
        np.testing.assert_array_equal(a, b)
    env.close()
    still.close()


def test_zero_drift_renders_exactly_as_no_drift():
    plain = Buttons3DEnv(image_size=SIZE)
    zero = Buttons3DEnv(
        image_size=SIZE,
        camera_target_offset=(0.0, 0.0),
        camera_roll=0.0,
        camera_drift=CameraDrift(kind="linear"),
    )
    assert not zero.camera_drift.active
    for (_, a, *_), (_, b, *_) in [(_rollout(plain, 1), _rollout(zero, 1))]:
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    plain.close()
    zero.close()


def test_linear_drift_is_a_steady_pan_that_stays_valid():
    drift = CameraDrift(
        kind="linear", azimuth=100.0, elevation=20.0, distance=-0.3, roll=-70.0, target_offset=0.1
    )
    pose = CameraPose(300.0, elevation_deg=60.0, distance_m=0.9, roll_deg=-150.0)
    one = drift_pose(pose, drift, None)
    assert one.azimuth_deg == pytest.approx(40.0)  # 400 wraps round to 40
    assert one.elevation_deg == 80.0 and one.distance_m == pytest.approx(0.6)
    assert one.roll_deg == pytest.approx(140.0)  # -220 wraps round to 140
    assert one.target_offset_m == pytest.approx((0.1, 0.1))
    two = drift_pose(drift_pose(one, drift, None), drift, None)
    assert two.elevation_deg == 89.0 and two.distance_m == 0.41 and two.target_offset_m == (0.25, 0.25)
    with pytest.raises(ValueError, match="generator"):
        drift_pose(pose, CameraDrift(azimuth=1.0), None)


@pytest.mark.parametrize(
    ("drift", "fragment"),
    [
        (CameraDrift(azimuth=-1.0), "x.azimuth must be >= 0 (a random walk's standard deviation per step)"),
        (CameraDrift(kind="wobble"), "x.kind must be one of ['random_walk', 'linear'], found 'wobble'"),
        (CameraDrift(fovy=float("inf")), "x.fovy must be a finite number"),
        ({"azimuth": 1.0, "speed": 2.0}, "unknown fields ['speed']"),
        (3.0, "must be a CameraDrift"),
    ],
)
def test_drift_validation(drift, fragment):
    with pytest.raises(ValueError) as err:
        check_camera_drift("x", drift)
    assert fragment in str(err.value)
    assert check_camera_drift("x", {"kind": "linear", "roll": -1}) == CameraDrift(kind="linear", roll=-1.0)


# --- config and CLI -------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("camera_roll", 200.0, "--env.camera_roll must be in [-180, 180] degrees, found 200"),
        ("camera_roll_range", (-20.0, 181.0), "--env.camera_roll_range[1] must be in [-180, 180]"),
        ("camera_roll_range", (10.0, -10.0), "lo <= hi"),
        ("camera_target_offset", (0.0, 0.4), "--env.camera_target_offset[1] must be in [-0.25, 0.25] metres"),
        ("camera_target_offset", (0.1,), "--env.camera_target_offset must be a pair (x, y)"),
        ("camera_target_offset_range", -0.01, "--env.camera_target_offset_range must be in [0, 0.25] metres"),
        ("camera_target_offset_range", 0.3, "found 0.3"),
        ("camera_drift", CameraDrift(roll=-2.0), "--env.camera_drift.roll must be >= 0"),
    ],
)
def test_config_rejects_bad_moves(field, value, fragment):
    for env_type in ("pusht3d", "buttons3d"):
        with pytest.raises(ValueError) as err:
            make_env_config(env_type, **{field: value})
        assert fragment in str(err.value)
    with pytest.raises(ValueError, match=r"\[0, 0.05\] metres .* \(0.2, 0\)"):
        make_env_config("pusht3d", camera_target_offset=(0.2, 0.0), camera_target_offset_range=0.1)
    with pytest.raises(ValueError, match="PushT3DEnv.camera_roll"):
        PushT3DEnv(camera_roll=-181.0)


def test_cli_parses_every_move_and_make_env_runs_it():
    args = [
        "--env.type=pusht3d",
        f"--env.image_size={SIZE}",
        "--env.episode_length=3",
        "--env.camera_azimuth=180",
        "--env.camera_target_offset=[0.05,-0.02]",
        "--env.camera_roll=12.5",
        "--env.camera_roll_range=[-15,15]",
        "--env.camera_target_offset_range=0.03",
        "--env.camera_drift.azimuth=0.5",
        "--env.camera_drift.target_offset=0.001",
    ]
    cfg = draccus.parse(_Cli, args=args).env
    assert cfg.camera_target_offset == (0.05, -0.02) and cfg.camera_roll == 12.5
    assert cfg.camera_pose == CameraPose(180.0, target_offset_m=(0.05, -0.02), roll_deg=12.5)
    assert cfg.camera_ranges == PoseRanges(roll_deg=(-15.0, 15.0), target_offset_radius_m=0.03)
    assert cfg.camera_drift == CameraDrift(azimuth=0.5, target_offset=0.001)
    with pytest.raises(draccus.utils.ParsingError) as err:
        draccus.parse(_Cli, args=["--env.type=buttons3d", "--env.camera_drift.kind=jitter"])
    assert "--env.camera_drift.kind must be one of" in str(err.value.__cause__)
    # Through LeRobot's factory, async (the drift travels to the worker processes): the frames are those of the
    # env built by hand with the same settings, at reset and after a drifting step.
    envs = make_env(cfg, n_envs=2, use_async_envs=True)
    vec = next(iter(next(iter(envs.values())).values()))
    direct = [PushT3DEnv(**cfg.gym_kwargs) for _ in range(2)]
    try:
        obs, _ = vec.reset(seed=[0, 1])
        key = next(k for k in obs if k.endswith("images.global") or k.endswith("global"))
        action = np.full((2, 2), 256.0, dtype=np.float32)
        stepped, *_ = vec.step(action)
        for i, env in enumerate(direct):
            first = env.reset(seed=i)[0]["pixels"]["global"]
            assert env.camera_pose == cfg.camera_ranges.sample(cfg.camera_pose, i)
            np.testing.assert_array_equal(np.asarray(obs[key][i]), first)
            pose_0 = env.camera_pose
            after = env.step(action[i])[0]["pixels"]["global"]
            assert env.camera_pose.azimuth_deg != pose_0.azimuth_deg
            np.testing.assert_array_equal(np.asarray(stepped[key][i]), after)
    finally:
        vec.close()
        for env in direct:
            env.close()

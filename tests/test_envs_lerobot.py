"""The env types through lerobot's own machinery: EnvConfig parsing/validation, make_env (sync and async
vector envs), preprocess_observation, gym registration."""

from __future__ import annotations

import importlib
from dataclasses import dataclass

import draccus
import gymnasium as gym
import numpy as np
import pytest
from lerobot.configs import FeatureType
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env, make_env_config
from lerobot.envs.utils import env_to_policy_features, prepare_canonical_observation, preprocess_observation
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

import lerobot_lpaf.envs
from lerobot_lpaf.envs import BUTTONS3D_ID, PUSHT3D_ID
from lerobot_lpaf.envs.camera import CameraPose


@dataclass
class _Cli:
    env: EnvConfig


@pytest.mark.parametrize(("env_type", "steps"), [("pusht3d", 300), ("buttons3d", 60)])
def test_config_defaults_features_and_kwargs(env_type, steps):
    cfg = make_env_config(env_type, image_size=64)
    assert cfg.fps == 10 and cfg.episode_length == steps
    assert cfg.package_name == "lerobot_lpaf.envs"
    assert cfg.gym_id == {"pusht3d": PUSHT3D_ID, "buttons3d": BUTTONS3D_ID}[env_type]
    assert cfg.gym_kwargs["episode_length"] == steps
    assert cfg.camera_pose == CameraPose(0.0)
    policy_features = env_to_policy_features(cfg)
    assert policy_features[f"{OBS_IMAGES}.global"].shape == (3, 64, 64)
    assert policy_features[f"{OBS_IMAGES}.wrist"].type is FeatureType.VISUAL
    assert policy_features[OBS_STATE].shape == (2,) and policy_features[ACTION].shape == (2,)
    # The scene with the landmark is the default; the 4-fold-symmetric table is the explicit opt-out.
    assert cfg.landmark is True and cfg.gym_kwargs["landmark"] is True
    assert make_env_config(env_type, landmark=False).gym_kwargs["landmark"] is False
    no_wrist = make_env_config(env_type, wrist_enabled=False)
    assert f"{OBS_IMAGES}.wrist" not in env_to_policy_features(no_wrist)


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("camera_elevation", 95.0, "--env.camera_elevation must be in the open interval (0, 90)"),
        ("camera_elevation", 0.0, "--env.camera_elevation"),
        ("camera_distance", 0.2, "--env.camera_distance must be in (0.4, 5]"),
        ("camera_fovy", 170.0, "--env.camera_fovy"),
        ("camera_azimuth", 720.0, "--env.camera_azimuth"),
        ("camera_azimuth", float("nan"), "finite"),
        ("wrist_fovy", 3.0, "--env.wrist_fovy"),
        ("camera_azimuth_range", (90.0, -90.0), "lo <= hi"),
        ("camera_elevation_range", (30.0, 100.0), "--env.camera_elevation_range[1]"),
        ("camera_distance_range", (0.1, 1.0), "--env.camera_distance_range[0]"),
        ("camera_fovy_range", (40.0,), "pair"),
        ("image_size", 4, "--env.image_size"),
        ("episode_length", 0, "--env.episode_length"),
    ],
)
def test_config_rejects_bad_values(field, value, fragment):
    for env_type in ("pusht3d", "buttons3d"):
        with pytest.raises(ValueError) as err:
            make_env_config(env_type, **{field: value})
        assert fragment in str(err.value)


def test_cli_parsing_validates_at_config_time():
    cfg = draccus.parse(_Cli, args=["--env.type=buttons3d", "--env.camera_azimuth_range=[-90,90]"]).env
    assert cfg.camera_azimuth_range == (-90.0, 90.0) and cfg.gym_kwargs["camera_azimuth_range"] == (
        -90.0,
        90.0,
    )
    with pytest.raises(draccus.utils.ParsingError) as err:
        draccus.parse(_Cli, args=["--env.type=pusht3d", "--env.camera_elevation=95"])
    assert "--env.camera_elevation must be in" in str(err.value.__cause__)


def test_cli_landmark_is_the_default_and_false_opts_out():
    for env_type in ("pusht3d", "buttons3d"):
        assert draccus.parse(_Cli, args=[f"--env.type={env_type}"]).env.landmark is True
        assert (
            draccus.parse(_Cli, args=[f"--env.type={env_type}", "--env.landmark=true"]).env.landmark is True
        )
        assert (
            draccus.parse(_Cli, args=[f"--env.type={env_type}", "--env.landmark=false"]).env.landmark is False
        )


def _global_view(cfg: EnvConfig) -> tuple[np.ndarray, gym.Env]:
    """The first global observation of episode 0 of ``cfg``'s env (as lerobot-eval builds it), and the env."""
    env = gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)
    obs, _ = env.reset(seed=0)
    return obs["pixels"]["global"].astype(int), env


@pytest.mark.parametrize("env_type", ["pusht3d", "buttons3d"])
def test_default_env_config_renders_the_landmark_a_policy_can_see_at_96_px(env_type):
    import mujoco

    size = 96
    default, env = _global_view(make_env_config(env_type, image_size=size))
    try:
        symmetric, plain_env = _global_view(make_env_config(env_type, image_size=size, landmark=False))
        plain_env.close()
        # The default image is not the symmetric table's: the coloured far wall and the block behind it differ
        # in well over a hundred of the 96x96 pixels, and by far more than rendering noise.
        changed = np.abs(default - symmetric).max(axis=-1) > 30
        assert changed.sum() >= 100, changed.sum()
        # And the landmark is in view from every training azimuth (>= 100 pixels of it at 96 px).
        model = env.unwrapped.sim.model
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "landmark")
        assert gid >= 0
        renderer = mujoco.Renderer(model, size, size)
        renderer.enable_segmentation_rendering()
        sim = env.unwrapped.sim
        for azimuth in (-90.0, -45.0, 0.0, 45.0, 90.0):
            sim.set_global_pose(env.unwrapped.camera_pose.replace(azimuth_deg=azimuth))
            renderer.update_scene(sim.data, camera=sim.global_cam_id)
            assert (renderer.render()[..., 0] == gid).sum() >= 100, azimuth
        renderer.close()
    finally:
        env.close()


def test_registration_is_idempotent():
    importlib.reload(lerobot_lpaf.envs)
    assert PUSHT3D_ID in gym.registry and BUTTONS3D_ID in gym.registry
    assert EnvConfig.get_choice_class("pusht3d").__name__ == "PushT3DEnvConfig"


@pytest.mark.parametrize("env_type", ["pusht3d", "buttons3d"])
@pytest.mark.parametrize("use_async", [False, True])
def test_make_env_vector_envs(env_type, use_async):
    cfg = make_env_config(env_type, image_size=32, episode_length=4)
    envs = make_env(cfg, n_envs=2, use_async_envs=use_async)
    vec = next(iter(next(iter(envs.values())).values()))
    try:
        # LeRobot 0.7's vector env (steps its envs in-process, or each in a worker process when async).
        assert vec.num_envs == 2 and vec.use_async_envs is use_async
        obs, _ = vec.reset(seed=[0, 1])
        # As lerobot-eval: LeRobot's sim vector env returns observations with LeRobot keys already.
        canonical = vec.metadata.get("canonical_observations", False)
        batch = (prepare_canonical_observation if canonical else preprocess_observation)(obs)
        assert set(batch) == {f"{OBS_IMAGES}.global", f"{OBS_IMAGES}.wrist", OBS_STATE}
        assert tuple(batch[f"{OBS_IMAGES}.global"].shape) == (2, 3, 32, 32)
        assert (
            0.0
            <= float(batch[f"{OBS_IMAGES}.wrist"].min())
            <= float(batch[f"{OBS_IMAGES}.wrist"].max())
            <= 1.0
        )
        assert tuple(batch[OBS_STATE].shape) == (2, 2)
        tasks = list(vec.call("task_description"))
        assert len(tasks) == 2 and all(isinstance(t, str) and t for t in tasks)
        assert vec.call("_max_episode_steps")[0] == 4
        frames = vec.call("render")
        assert frames[0].dtype == np.uint8 and frames[0].ndim == 3
        truncated = np.zeros(2, dtype=bool)
        for _ in range(4):
            _, _, terminated, truncated, info = vec.step(batch[OBS_STATE].numpy())
        assert np.all(truncated | terminated)
        assert "is_success" in info or "final_info" in info
    finally:
        vec.close()

"""The ``metaworld_mv`` env (lerobot_lpaf.envs.metaworld): MetaWorld v3 through our weld-fix subclass on the
installed MuJoCo, our camera rig as the global camera, the scripted expert, the LeRobot config and make_env, and
that the plugin import leaves metaworld unimported. Small images and short episodes (one core, < 60 s)."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from lerobot.envs.factory import make_env, make_env_config
from lerobot.envs.utils import prepare_canonical_observation, preprocess_observation
from lerobot.utils.constants import OBS_IMAGES, OBS_STATE

from lerobot_lpaf.envs import METAWORLD_MV_ID
from lerobot_lpaf.envs._gl import mujoco
from lerobot_lpaf.envs.camera import CameraPose
from lerobot_lpaf.envs.experts import make_expert
from lerobot_lpaf.envs.metaworld.env import MetaWorldMVEnv, world_camera_frame
from lerobot_lpaf.envs.metaworld.expert import MetaWorldExpert
from lerobot_lpaf.envs.metaworld.spec import LOOKAT_M
from lerobot_lpaf.envs.metaworld.tasks import WELD_DATA

SIZE = 32


def _env(**kwargs) -> MetaWorldMVEnv:
    kwargs.setdefault("image_size", SIZE)
    kwargs.setdefault("render_size", SIZE)
    return gym.make(METAWORLD_MV_ID, **kwargs).unwrapped


@pytest.fixture(scope="module")
def push_env():
    env = _env(task="push-v3")
    yield env
    env.close()


def test_builds_and_resets_with_the_weld_fix(push_env):
    """On the installed MuJoCo (mjNEQDATA 12 from 3.17 on, where metaworld 3.0.0's own class fails) the env
    builds through the WeldFix subclass, the weld's first 11 entries are metaworld's, and the hand follows the
    mocap: +x actions move it along +x (with the weld left as compiled it would not follow)."""
    mw = push_env.metaworld_env
    assert type(mw).__name__ == "SawyerPushEnvV3WeldFix"
    welds = [i for i in range(mw.model.neq) if mw.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD]
    assert welds and mw.model.eq_data.shape[1] == mujoco.mjNEQDATA
    np.testing.assert_array_equal(mw.model.eq_data[welds[0], : WELD_DATA.size], WELD_DATA)
    obs, info = push_env.reset(seed=0)
    assert info["is_success"] is False
    assert obs["pixels"]["global"].shape == (SIZE, SIZE, 3) and obs["pixels"]["global"].dtype == np.uint8
    assert obs["agent_pos"].shape == (4,) and obs["agent_pos"].dtype == np.float32
    x0 = float(obs["agent_pos"][0])
    for _ in range(10):
        obs, *_ = push_env.step(np.array([1.0, 0.0, 0.0, -1.0], dtype=np.float32))
    assert float(obs["agent_pos"][0]) - x0 > 0.05, (x0, obs["agent_pos"])
    # The goal is observed (fully observable set-up): the cached observation space would clip it to 0.
    assert np.linalg.norm(push_env.raw_observation[-3:]) > 0.5


@pytest.mark.parametrize("seed", [0, 1])
def test_expert_solves_push_within_the_episode_limit(push_env, seed):
    """make_expert(env) gives MetaWorld's scripted push policy, which reaches info["is_success"] (and the
    episode terminates) within 150 steps for seeds 0 and 1."""
    expert = make_expert(push_env)
    assert isinstance(expert, MetaWorldExpert)
    push_env.reset(seed=seed)
    expert.reset(push_env)
    success = False
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(150):
            _, _, terminated, truncated, info = push_env.step(expert.act(push_env))
            if terminated or truncated:
                success = info["is_success"]
                break
    assert success and terminated, f"seed {seed}: no success in 150 steps"
    # metaworld's per-step "Constant(s) may be too high" warning stays out of a recording's output.
    assert not [w for w in caught if "may be too high" in str(w.message)]


def test_azimuth_moves_the_global_image_not_the_wrist_image():
    """The same episode seen with camera_azimuth 0 and 30: the global image changes, the wrist image (MetaWorld's
    gripperPOV) is identical, and so is the state."""
    a, b = _env(camera_azimuth=0.0), _env(camera_azimuth=30.0)
    try:
        oa, _ = a.reset(seed=3)
        ob, _ = b.reset(seed=3)
        diff = np.abs(oa["pixels"]["global"].astype(int) - ob["pixels"]["global"].astype(int)).mean()
        assert diff > 5.0, diff
        np.testing.assert_array_equal(oa["pixels"]["wrist"], ob["pixels"]["wrist"])
        np.testing.assert_array_equal(oa["agent_pos"], ob["agent_pos"])
    finally:
        a.close()
        b.close()


def test_azimuth_zero_faces_the_robot_and_images_are_upright():
    """Azimuth 0 puts the camera on the +y side of the look-at point (0, 0.7, 0.1) looking towards -y (the robot),
    roll 0 keeps the picture upright (image up has a positive world-z component, image right is world -x), and
    the look-at point projects to the image centre."""
    pose = CameraPose(0.0, 40.0, 0.9, 45.0)
    position, quat = world_camera_frame(pose)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    right, up, back = mat.reshape(3, 3).T
    assert position[1] > LOOKAT_M[1] and abs(position[0]) < 1e-9
    assert up[2] > 0.5 and right[0] < -0.99
    np.testing.assert_allclose(position - 0.9 * back, LOOKAT_M, atol=1e-9)


def test_per_episode_ranges_draw_per_seed():
    """With azimuth / elevation / look-at ranges, seeds 0 and 1 get different poses and different global images,
    and seed 0 twice gets the same pose and the same image."""
    env = _env(
        camera_azimuth_range=(-45.0, 45.0),
        camera_elevation_range=(30.0, 60.0),
        camera_target_offset_range=0.1,
    )
    try:
        first, _ = env.reset(seed=0)
        pose0 = env.camera_pose
        other, _ = env.reset(seed=1)
        pose1 = env.camera_pose
        again, _ = env.reset(seed=0)
        assert pose0 != pose1 and env.camera_pose == pose0
        assert -45.0 <= pose0.azimuth_deg <= 45.0 and 30.0 <= pose1.elevation_deg <= 60.0
        np.testing.assert_array_equal(first["pixels"]["global"], again["pixels"]["global"])
        assert not np.array_equal(first["pixels"]["global"], other["pixels"]["global"])
    finally:
        env.close()


@pytest.mark.parametrize(
    ("field", "value", "fragments"),
    [
        ("camera_elevation", 95.0, ("--env.camera_elevation", "(0, 90)", "95")),
        ("camera_distance", 0.2, ("--env.camera_distance", "(0.4, 5]", "0.2")),
        ("camera_azimuth_range", (90.0, -90.0), ("--env.camera_azimuth_range", "lo <= hi", "(90, -90)")),
        ("camera_target_offset", (0.3, 0.0), ("--env.camera_target_offset[0]", "[-0.25, 0.25]", "0.3")),
        ("episode_length", 600, ("--env.episode_length", "[1, 500]", "600")),
        ("task", "push-v9", ("--env.task", "push-v3", "'push-v9'")),
        ("task", "metaworld-push-v3", ("--env.task", "without LeRobot's 'metaworld-' prefix", "push-v3")),
        (
            "task",
            "push-v3,reach-v3",
            ("--env.task", "join the tasks of one multi-task env with '+'", "splits"),
        ),
        ("task", "push-v3+push-v3", ("--env.task", "named twice", "'push-v3+push-v3'")),
        ("task", "push-v3+reach-v9", ("--env.task", "not tasks: 'reach-v9'", "'push-v3+reach-v9'")),
    ],
)
def test_bad_values_are_rejected_naming_field_range_and_value(field, value, fragments):
    """A bad --env value fails when the config is built, with the field, the valid range and the value."""
    with pytest.raises(ValueError) as err:
        make_env_config("metaworld_mv", **{field: value})
    for fragment in fragments:
        assert fragment in str(err.value), (fragment, str(err.value))


def test_env_rejects_bad_values_and_actions(push_env):
    """The env itself checks its arguments (naming MetaWorldMVEnv's field) and its actions (4 finite numbers)."""
    with pytest.raises(
        ValueError, match=r"MetaWorldMVEnv.camera_fovy must be in the open interval \(5, 150\)"
    ):
        MetaWorldMVEnv(camera_fovy=170.0)
    push_env.reset(seed=0)
    with pytest.raises(ValueError, match="4 finite numbers"):
        push_env.step(np.zeros(3, dtype=np.float32))


def test_task_description_is_the_instruction(push_env):
    """The env's task_description (what lerobot-eval passes to the policy) and info["task"] are the task's
    instruction, LeRobot's MetaWorld prompt."""
    _, info = push_env.reset(seed=0)
    assert push_env.task_description == push_env.task == "Push the puck to a goal"
    assert info["task"] == "Push the puck to a goal"


def test_a_multi_task_env_runs_task_seed_mod_n_with_its_instruction_and_expert():
    """``task="drawer-open-v3+plate-slide-v3"``: even episode seeds open the drawer, odd ones slide the plate,
    each with its own instruction (what lerobot-eval gives the policy) and scene, the same seed giving the same
    first frame again after the other task ran; the scripted expert follows the task and solves both."""
    env = _env(task=" drawer-open-v3 + plate-slide-v3", episode_length=200)
    expert = make_expert(env)
    try:
        assert env.tasks == ["drawer-open-v3", "plate-slide-v3"]
        firsts = {}
        for seed, task, instruction in (
            (4, "drawer-open-v3", "Open a drawer"),
            (7, "plate-slide-v3", "Slide a plate into a cabinet"),
        ):
            obs, info = env.reset(seed=seed)
            firsts[seed] = obs["pixels"]["global"]
            assert (env.task_name, env.task_description, info["task"]) == (task, instruction, instruction)
            expert.reset(env)
            for _ in range(200):
                _, _, terminated, truncated, info = env.step(expert.act(env))
                if terminated or truncated:
                    break
            assert info["is_success"] and info["task"] == instruction, (seed, task)
        assert not np.array_equal(firsts[4], firsts[7])  # two scenes
        again, _ = env.reset(seed=4)
        np.testing.assert_array_equal(again["pixels"]["global"], firsts[4])
    finally:
        env.close()


def test_table_plane_of_the_oracle_is_the_table_top():
    """The rectify oracle's corners for metaworld_mv (``table_plane_corners`` at the config's
    ``table_plane_z_m``, 10 cm below the look-at point) map where a point of the table top appears in the
    reference image to where MuJoCo's camera of a moved pose sees it; at the look-at height (the table tasks'
    plane, 0) they do not."""
    import torch

    from lerobot_lpaf.envs.camera import project_points, table_plane_corners
    from lerobot_lpaf.envs.metaworld.config import MetaWorldMVEnvConfig
    from lerobot_lpaf.policy.homography import apply_homography, canonical, homography_from_points

    reference, moved = CameraPose(0.0, 40.0, 0.9, 45.0), CameraPose(50.0, 55.0, 1.0, 40.0, (0.05, 0.0), 5.0)
    table = np.array([[0.1, 0.6, 0.0], [-0.15, 0.8, 0.0], [0.0, 0.55, 0.0]])  # world points on the table top
    seen = {}
    for name, pose in (("reference", reference), ("moved", moved)):
        env = _env(
            camera_azimuth=pose.azimuth_deg,
            camera_elevation=pose.elevation_deg,
            camera_distance=pose.distance_m,
            camera_fovy=pose.fovy_deg,
            camera_target_offset=pose.target_offset_m,
            camera_roll=pose.roll_deg,
        )
        env.reset(seed=0)
        mw, cam = env.metaworld_env, env.global_cam_id
        uv, _ = project_points(
            mw.data.cam_xpos[cam], mw.data.cam_xmat[cam], mw.model.cam_fovy[cam], SIZE, SIZE, table
        )
        seen[name] = torch.tensor(uv / SIZE * 2 - 1, dtype=torch.float32)  # normalised image coordinates
        env.close()
    errors = {}
    for plane in (MetaWorldMVEnvConfig.table_plane_z_m, 0.0):
        corners = torch.tensor(table_plane_corners(reference, moved, SIZE, plane), dtype=torch.float32)
        h = homography_from_points(canonical()[None], corners[None])  # (1, 3, 3): reference -> moved image
        errors[plane] = float((apply_homography(h, seen["reference"][None])[0] - seen["moved"]).abs().max())
    assert MetaWorldMVEnvConfig.table_plane_z_m == pytest.approx(-0.1)
    assert errors[-0.1] < 1e-3 and errors[0.0] > 0.02, errors


def test_lerobot_make_env_gives_canonical_keys_and_shapes():
    """lerobot.envs.make_env with --env.type=metaworld_mv: a vector env whose observations have LeRobot's keys
    (global and wrist images (n, 3, 32, 32) in [0, 1], a state (n, 4)), named state components, the instruction
    per env, the episode limit, and 4-dim actions that step it."""
    cfg = make_env_config(
        "metaworld_mv", task="reach-v3", image_size=SIZE, render_size=SIZE, episode_length=3
    )
    envs = make_env(cfg, n_envs=2)
    vec = envs["reach-v3"][0]
    try:
        obs, _ = vec.reset(seed=[0, 1])
        canonical = vec.metadata.get("canonical_observations", False)
        batch = (prepare_canonical_observation if canonical else preprocess_observation)(obs)
        assert set(batch) == {f"{OBS_IMAGES}.global", f"{OBS_IMAGES}.wrist", OBS_STATE}
        assert tuple(batch[f"{OBS_IMAGES}.global"].shape) == (2, 3, SIZE, SIZE)
        assert tuple(batch[f"{OBS_IMAGES}.wrist"].shape) == (2, 3, SIZE, SIZE)
        assert (
            0.0
            <= float(batch[f"{OBS_IMAGES}.global"].min())
            <= float(batch[f"{OBS_IMAGES}.global"].max())
            <= 1.0
        )
        assert tuple(batch[OBS_STATE].shape) == (2, 4)
        state = next(f for f in vec.descriptor.features if f.name == OBS_STATE)
        assert state.names == ("hand_x", "hand_y", "hand_z", "gripper_opening")
        assert list(vec.call("task_description")) == ["Reach a goal position"] * 2
        assert vec.call("_max_episode_steps")[0] == 3
        for _ in range(3):
            _, _, terminated, truncated, info = vec.step(np.zeros((2, 4), dtype=np.float32))
        assert np.all(truncated | terminated)
        assert "is_success" in info or "final_info" in info
    finally:
        vec.close()


# A fresh interpreter: the plugin import, then a metaworld_mv config; reports what got imported.
PROBE = r"""
import json, sys
import lerobot_policy_lpaf  # noqa: F401
from lerobot.envs.factory import make_env_config
cfg = make_env_config("metaworld_mv", task="door-open-v3", camera_azimuth=30)
print(json.dumps({"metaworld": "metaworld" in sys.modules, "mujoco": "mujoco" in sys.modules, "task": cfg.task}))
"""

# A fresh interpreter where metaworld cannot be imported: building the env names the extra to install.
PROBE_MISSING = r"""
import sys
sys.modules["metaworld"] = None  # import metaworld raises ModuleNotFoundError
import gymnasium as gym
import lerobot_policy_lpaf  # noqa: F401
try:
    gym.make("lerobot_lpaf/MetaWorldMV-v0", task="push-v3")
except ModuleNotFoundError as err:
    print("ERROR:", err)
"""


def test_plugin_import_and_config_do_not_import_metaworld():
    """Importing the plugin and building a metaworld_mv config imports neither metaworld nor mujoco."""
    proc = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report == {"metaworld": False, "mujoco": False, "task": "door-open-v3"}


def test_missing_metaworld_is_named_when_the_env_is_built():
    """Without metaworld the plugin imports as before and only building the env fails, naming the extra."""
    proc = subprocess.run([sys.executable, "-c", PROBE_MISSING], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "ERROR:" in proc.stdout and "pip install -e '.[metaworld]'" in proc.stdout, proc.stdout

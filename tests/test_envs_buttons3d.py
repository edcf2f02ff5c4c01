"""Buttons-3D: layout, instruction, press logic, visibility (global vs wrist), determinism, expert."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from lerobot_lpaf.envs.buttons3d import BUTTON_RADIUS_PX, MIN_BUTTON_SPACING_PX, Buttons3DEnv
from lerobot_lpaf.envs.camera import CameraPose
from lerobot_lpaf.envs.experts import make_expert

SIZE = 96


@pytest.fixture(scope="module")
def env():
    env = Buttons3DEnv(image_size=SIZE)
    yield env
    env.close()


def _button_pixels(env, renderer, camera_id) -> np.ndarray:
    """Pixels each button covers in a segmentation render of camera ``camera_id``, (n_buttons,)."""
    renderer.update_scene(env.sim.data, camera=camera_id)
    seg = renderer.render()[..., 0]
    return np.array([(seg == gid).sum() for gid in env._geom_ids])


def test_layout_instruction_and_observation(env):
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        assert set(obs["pixels"]) == {"global", "wrist"} and obs["agent_pos"].dtype == np.float32
        gaps = np.linalg.norm(env.button_px[:, None] - env.button_px[None], axis=-1)
        assert gaps[~np.eye(env.n_buttons, dtype=bool)].min() >= MIN_BUTTON_SPACING_PX
        assert np.linalg.norm(env.button_px - obs["agent_pos"], axis=-1).min() > BUTTON_RADIUS_PX + 30
        assert len(set(env.button_colors)) == env.n_buttons
        assert env.task_description == f"Press the {env.target_color} button." == info["task"]
        assert env.target_color in env.button_colors
    # Colours, targets and places vary across episodes.
    descriptions = {env.reset(seed=s)[1]["task"] for s in range(20)}
    assert len(descriptions) >= 3


def test_right_button_succeeds_wrong_button_fails(env):
    env.reset(seed=4)
    wrong = (env.target_index + 1) % env.n_buttons
    for index, expect_success in ((env.target_index, True), (wrong, False)):
        env.reset(seed=4)
        centre = env.button_px[index]
        env.sim.set_pusher_px(centre + np.array([BUTTON_RADIUS_PX + 20.0, 0.0]))
        mujoco.mj_forward(env.sim.model, env.sim.data)
        _, reward, terminated, _, info = env.step(centre.astype(np.float32))
        assert terminated
        assert info["is_success"] is expect_success and info["pressed_wrong"] is (not expect_success)
        assert reward == (1.0 if expect_success else 0.0)
    # Not touching any button: nothing ends.
    env.reset(seed=4)
    _, reward, terminated, _, info = env.step(env.sim.pusher_px().astype(np.float32))
    assert not terminated and not info["is_success"] and reward == 0.0


def test_buttons_visible_globally_but_not_all_in_wrist(env):
    renderer = mujoco.Renderer(env.sim.model, SIZE, SIZE)
    renderer.enable_segmentation_rendering()
    wrist_saw_all = 0
    for seed in range(8):
        env.reset(seed=seed)
        for azimuth in (-180.0, -90.0, -45.0, 0.0, 45.0, 90.0, 135.0):
            env.sim.set_global_pose(CameraPose(azimuth))
            pixels = _button_pixels(env, renderer, env.sim.global_cam_id)
            assert pixels.min() >= 15, f"seed {seed} azimuth {azimuth}: button pixels {pixels}"
        wrist_saw_all += int((_button_pixels(env, renderer, env.sim.wrist_cam_id) > 0).all())
    assert wrist_saw_all == 0  # the layout is only visible in the global view
    renderer.close()


def test_determinism_and_validation():
    a, b = Buttons3DEnv(image_size=32), Buttons3DEnv(image_size=32)
    obs_a, _ = a.reset(seed=9)
    obs_b, _ = b.reset(seed=9)
    np.testing.assert_array_equal(obs_a["pixels"]["global"], obs_b["pixels"]["global"])
    np.testing.assert_array_equal(a.button_px, b.button_px)
    assert a.task_description == b.task_description
    a.reset(seed=10)
    assert not np.array_equal(a.button_px, b.button_px)
    a.close()
    b.close()
    with pytest.raises(ValueError, match="n_buttons"):
        Buttons3DEnv(n_buttons=5)  # the default palette has 4 colours
    with pytest.raises(ValueError, match="colors"):
        Buttons3DEnv(colors=("red", "magenta"))
    env = Buttons3DEnv(
        image_size=32, n_buttons=6, colors=("red", "green", "blue", "yellow", "purple", "orange")
    )
    env.reset(seed=0)
    assert len(env.button_colors) == 6
    env.close()


def test_expert_presses_the_named_button(env):
    expert = make_expert(env)
    for seed in range(10):
        env.reset(seed=seed)
        expert.reset(env)
        for _ in range(60):
            _, _, terminated, _, info = env.step(expert.act(env))
            if terminated:
                break
        assert info["is_success"], f"seed {seed}"


def test_target_color_names_the_same_button_every_episode_and_the_expert_presses_it():
    """--env.target_color: the named colour is on the table in every episode, at a random slot, with the other
    buttons drawn from the rest of the palette; the expert still presses it; a colour off the palette is refused."""
    from lerobot_lpaf.envs.configs import Buttons3DEnvConfig

    env = Buttons3DEnv(image_size=SIZE, target_color="blue")
    try:
        expert = make_expert(env)
        slots = set()
        for seed in range(12):
            env.reset(seed=seed)
            assert env.target_color == "blue" and env.button_colors.count("blue") == 1
            assert env.task_description == "Press the blue button."
            slots.add(env.target_index)
        assert slots == {0, 1, 2}
        expert.reset(env)
        for _ in range(60):
            _, _, terminated, _, info = env.step(expert.act(env))
            if terminated:
                break
        assert info["is_success"]
    finally:
        env.close()
    with pytest.raises(ValueError, match="target_color must be None or one of the palette"):
        Buttons3DEnv(image_size=SIZE, target_color="pink")
    assert Buttons3DEnvConfig(target_color="red").gym_kwargs["target_color"] == "red"
    assert "target_color" not in Buttons3DEnvConfig().gym_kwargs
    with pytest.raises(ValueError, match=r"target_color must be one of \['red', 'green', 'blue', 'yellow'\]"):
        Buttons3DEnvConfig(target_color="pink")


def _rotated_layout_view(landmark: bool, azimuth: float) -> tuple[np.ndarray, np.ndarray]:
    """(global image of episode 0 seen from ``azimuth``, reference-view image of the same state rotated by
    ``-azimuth`` about the table centre, i.e. as that camera sees it), both (SIZE, SIZE, 3) float."""
    from lerobot_lpaf.envs.scene import rotate_px

    env = Buttons3DEnv(image_size=SIZE, landmark=landmark)
    try:
        env.reset(seed=0)
        base = env.camera_pose
        moved = env.render_global_views({"m": base.replace(azimuth_deg=azimuth)})["m"].astype(float)
        env.set_layout(rotate_px(env.button_px, -azimuth), rotate_px(env.sim.pusher_px(), -azimuth))
        rotated = env.render_global_views({"r": base})["r"].astype(float)
    finally:
        env.close()
    return moved, rotated


def test_rotate_px_turns_counter_clockwise_about_the_table_centre():
    from lerobot_lpaf.envs.scene import rotate_px

    # +x (pixel right) turned by 90 deg counter-clockwise seen from above is world +y, i.e. pixel up.
    np.testing.assert_allclose(rotate_px(np.array([356.0, 256.0]), 90.0), [256.0, 156.0], atol=1e-9)
    np.testing.assert_allclose(rotate_px(np.array([[256.0, 256.0]]), 37.0), [[256.0, 256.0]], atol=1e-9)


def test_set_layout_moves_buttons_and_pusher():
    env = Buttons3DEnv(image_size=SIZE)
    try:
        env.reset(seed=2)
        buttons = np.array([[100.0, 100.0], [400.0, 100.0], [250.0, 400.0]])
        env.set_layout(buttons, np.array([250.0, 250.0]))
        np.testing.assert_allclose(env.button_px, buttons)
        np.testing.assert_allclose(env.sim.pusher_px(), [250.0, 250.0], atol=1e-9)
        env.set_layout(buttons, buttons[env.target_index])  # pressing is judged on the new layout
        assert env.pressed_index() == env.target_index
    finally:
        env.close()


@pytest.mark.parametrize("azimuth", [90.0, -90.0])
def test_landmark_makes_a_quarter_turn_of_the_camera_visible(azimuth):
    # The square table with four equal walls: a camera moved by 90 deg sees exactly what the reference camera
    # sees of the layout rotated by 90 deg, so the move cannot be told from the image ...
    moved, rotated = _rotated_layout_view(False, azimuth)
    assert np.abs(moved - rotated).mean() < 0.05
    # ... while the landmark behind the far wall tells them apart (by as much as two unrelated layouts differ).
    moved, rotated = _rotated_layout_view(True, azimuth)
    assert np.abs(moved - rotated).mean() > 2.0


def test_landmark_is_visible_from_every_azimuth_and_does_not_collide():
    env = Buttons3DEnv(image_size=SIZE, landmark=True)
    try:
        model = env.sim.model
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "landmark")
        assert gid >= 0 and model.geom_contype[gid] == 0 and model.geom_conaffinity[gid] == 0
        env.reset(seed=1)
        renderer = mujoco.Renderer(model, SIZE, SIZE)
        renderer.enable_segmentation_rendering()
        for azimuth in (-90.0, -45.0, 0.0, 45.0, 90.0):
            env.sim.set_global_pose(env.camera_pose.replace(azimuth_deg=azimuth))
            renderer.update_scene(env.sim.data, camera=env.sim.global_cam_id)
            assert (renderer.render()[..., 0] == gid).sum() >= 10, azimuth
        renderer.close()
    finally:
        env.close()
    # The landmark is the default; landmark=False is the 4-fold-symmetric table (nothing of the landmark left).
    assert 'name="landmark"' in Buttons3DEnv(image_size=SIZE).sim.xml
    assert "landmark" not in Buttons3DEnv(image_size=SIZE, landmark=False).sim.xml

"""CameraPose validation and the global camera's pose maths, checked against MuJoCo's own renderer."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from lerobot_lpaf.envs.camera import CameraPose, apply_camera_pose, project_points
from lerobot_lpaf.envs.pusht3d import PushT3DEnv
from lerobot_lpaf.envs.scene import WALL_INNER_M

SIZE = 96


@pytest.fixture(scope="module")
def env():
    env = PushT3DEnv(image_size=SIZE, wrist_enabled=False)
    # Block bar near the table centre, pusher out of the way.
    env.reset(seed=0, options={"reset_to_state": [400, 256, 256, 240, 0.3]})
    yield env
    env.close()


@pytest.fixture(scope="module")
def seg_renderer(env):
    renderer = mujoco.Renderer(env.sim.model, SIZE, SIZE)
    renderer.enable_segmentation_rendering()
    yield renderer
    renderer.close()


def _geom_at(env, renderer, points: np.ndarray) -> list[str | None]:
    """Names of the geoms MuJoCo renders at the projected pixels of world ``points``."""
    sim = env.sim
    renderer.update_scene(sim.data, camera=sim.global_cam_id)
    seg = renderer.render()[..., 0]
    uv, depth = project_points(
        sim.data.cam_xpos[sim.global_cam_id],
        sim.data.cam_xmat[sim.global_cam_id],
        sim.model.cam_fovy[sim.global_cam_id],
        SIZE,
        SIZE,
        points,
    )
    assert np.all(depth > 0)
    names = []
    for u, v in uv:
        col, row = int(math.floor(u)), int(math.floor(v))
        if not (0 <= col < SIZE and 0 <= row < SIZE):
            names.append(None)
            continue
        gid = int(seg[row, col])
        names.append(mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_GEOM, gid) if gid >= 0 else None)
    return names


# --- validation ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("elevation_deg", 0.0, "(0, 90)"),
        ("elevation_deg", 90.0, "(0, 90)"),
        ("elevation_deg", -10.0, "(0, 90)"),
        ("elevation_deg", 95.0, "found 95"),
        ("distance_m", 0.3, "inside or below the table"),
        ("distance_m", 0.4, "(0.4, 5]"),
        ("distance_m", 6.0, "found 6"),
        ("fovy_deg", 5.0, "(5, 150)"),
        ("fovy_deg", 150.0, "(5, 150)"),
        ("fovy_deg", 2.0, "found 2"),
        ("azimuth_deg", 400.0, "[-360, 360]"),
        ("azimuth_deg", float("nan"), "finite"),
        ("elevation_deg", float("inf"), "finite"),
        ("distance_m", float("nan"), "finite"),
        ("fovy_deg", float("-inf"), "finite"),
        ("elevation_deg", "55", "real number"),
        ("distance_m", True, "real number"),
    ],
)
def test_camera_pose_rejects_bad_values(field, value, fragment):
    kwargs = {"azimuth_deg": 0.0, field: value}
    with pytest.raises(ValueError, match=f"CameraPose.{field}") as err:
        CameraPose(**kwargs)
    assert fragment in str(err.value)


def test_camera_pose_is_frozen_and_normalises_to_float():
    pose = CameraPose(np.int64(30), elevation_deg=40)
    assert isinstance(pose.azimuth_deg, float) and pose.elevation_deg == 40.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        pose.azimuth_deg = 10.0
    assert pose.replace(azimuth_deg=-30).azimuth_deg == -30.0
    with pytest.raises(ValueError, match="elevation_deg"):
        pose.replace(elevation_deg=91)


# --- pose maths ----------------------------------------------------------------------------------------------
def test_azimuth_convention_and_look_at():
    front = CameraPose(0.0).position()
    assert front[0] == pytest.approx(0.0, abs=1e-12) and front[1] < 0 and front[2] > 0  # in front (-y)
    right = CameraPose(90.0).position()
    assert right[0] > 0 and right[1] == pytest.approx(0.0, abs=1e-12)  # +90 = counter-clockwise: +x side
    for az in (-180.0, -45.0, 0.0, 33.0, 135.0):
        pose = CameraPose(az, elevation_deg=40.0, distance_m=1.2)
        rot = pose.rotation_matrix()
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
        assert np.linalg.det(rot) == pytest.approx(1.0)
        # Looking along -z from the camera position reaches the table centre.
        np.testing.assert_allclose(pose.position() - pose.distance_m * rot[:, 2], 0.0, atol=1e-12)
        assert rot[2, 0] == pytest.approx(0.0, abs=1e-12)  # no roll: image x axis horizontal


def test_applied_pose_reaches_mujoco(env):
    sim = env.sim
    pose = CameraPose(-70.0, elevation_deg=35.0, distance_m=1.4, fovy_deg=30.0)
    apply_camera_pose(sim.model, sim.data, sim.global_cam_id, pose)
    cam_pos = sim.data.cam_xpos[sim.global_cam_id]
    assert np.linalg.norm(cam_pos) == pytest.approx(1.4, abs=1e-9)
    assert math.degrees(math.asin(cam_pos[2] / 1.4)) == pytest.approx(35.0, abs=1e-6)
    assert math.degrees(math.atan2(cam_pos[0], -cam_pos[1])) == pytest.approx(-70.0, abs=1e-6)
    assert sim.model.cam_fovy[sim.global_cam_id] == pytest.approx(30.0)
    np.testing.assert_allclose(
        sim.data.cam_xmat[sim.global_cam_id].reshape(3, 3), pose.rotation_matrix(), atol=1e-6
    )
    env.sim.set_global_pose(CameraPose(0.0))


@pytest.mark.parametrize("azimuth", [-180.0, -135.0, -90.0, -45.0, 0.0, 45.0, 90.0, 135.0])
def test_projection_matches_render_and_frames_workspace(env, seg_renderer, azimuth):
    env.sim.set_global_pose(CameraPose(azimuth))
    sim = env.sim
    # The table centre projects to the image centre.
    uv, _ = project_points(
        sim.data.cam_xpos[sim.global_cam_id],
        sim.data.cam_xmat[sim.global_cam_id],
        45.0,
        SIZE,
        SIZE,
        np.zeros(3),
    )
    np.testing.assert_allclose(uv[0], [SIZE / 2, SIZE / 2], atol=1e-6)
    # The projection agrees with what MuJoCo draws: block top centre -> block; points 3 cm inside the walls'
    # corners -> table; the corners themselves are in the image (table, or the near wall in front of them),
    # never outside it or on the floor: the whole walled workspace is framed at this azimuth.
    bar_top = sim.data.geom_xpos[sim.model.geom("block0").id] + [0, 0, 0.0099]
    signs = [(sx, sy) for sx in (-1, 1) for sy in (-1, 1)]
    inner = np.array([[sx * (WALL_INNER_M - 0.03), sy * (WALL_INNER_M - 0.03), 0.0] for sx, sy in signs])
    corners = np.array([[sx * (WALL_INNER_M - 0.002), sy * (WALL_INNER_M - 0.002), 0.0] for sx, sy in signs])
    names = _geom_at(env, seg_renderer, np.vstack([bar_top, inner, corners]))
    assert names[0] == "block0"
    assert names[1:5] == ["table"] * 4, f"workspace not visible at azimuth {azimuth}: {names[1:5]}"
    assert all(n == "table" or (n or "").startswith("wall") for n in names[5:]), names[5:]
    env.sim.set_global_pose(CameraPose(0.0))


def test_fovy_and_distance_change_the_picture(env, seg_renderer):
    sim = env.sim
    point = np.array([[0.15, 0.1, 0.0]])

    def pixel(pose):
        sim.set_global_pose(pose)
        return project_points(
            sim.data.cam_xpos[0], sim.data.cam_xmat[0], sim.model.cam_fovy[0], SIZE, SIZE, point
        )[0][0]

    centre = np.array([SIZE / 2, SIZE / 2])
    offset_wide = np.linalg.norm(pixel(CameraPose(0.0, fovy_deg=60.0)) - centre)
    offset_narrow = np.linalg.norm(pixel(CameraPose(0.0, fovy_deg=30.0)) - centre)
    offset_far = np.linalg.norm(pixel(CameraPose(0.0, distance_m=1.8)) - centre)
    offset_near = np.linalg.norm(pixel(CameraPose(0.0, distance_m=0.9)) - centre)
    assert offset_narrow > 1.8 * offset_wide  # tan(30) / tan(15) = 2.15
    assert offset_near > 1.6 * offset_far
    # A narrow fovy really renders narrower: the corners leave the image.
    sim.set_global_pose(CameraPose(0.0, fovy_deg=20.0))
    corner = np.array([[WALL_INNER_M - 0.004, WALL_INNER_M - 0.004, 0.0]])
    assert _geom_at(env, seg_renderer, corner) == [None]
    sim.set_global_pose(CameraPose(0.0))


def test_azimuth_changes_image_and_render_global_views_matches(env):
    env.sim.set_global_pose(CameraPose(0.0))
    obs_0 = env._get_obs()["pixels"]["global"]
    views = env.render_global_views({"same": CameraPose(0.0), "p90": CameraPose(90.0)})
    assert views["same"].dtype == np.uint8 and views["same"].shape == (SIZE, SIZE, 3)
    np.testing.assert_array_equal(views["same"], obs_0)
    changed = np.abs(views["p90"].astype(int) - obs_0.astype(int)).max(axis=-1) > 30  # (H, W)
    assert changed.mean() > 0.01  # the block and walls move in the picture
    assert env.camera_pose == CameraPose(0.0)  # restored
    np.testing.assert_array_equal(env._get_obs()["pixels"]["global"], obs_0)
    with pytest.raises(TypeError, match="CameraPose"):
        env.render_global_views({"bad": (0.0, 55.0)})

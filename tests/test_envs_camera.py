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


# --- the full circle, look-at offset and roll -----------------------------------------------------------------
def _old_pose_maths(az_deg: float, el_deg: float, dist: float) -> tuple[np.ndarray, np.ndarray]:
    """The pose maths from before offset and roll existed (kept verbatim to pin the default pose)."""
    az, el = math.radians(az_deg), math.radians(el_deg)
    direction = np.array([math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)])
    position = np.zeros(3) + dist * direction
    x_axis = np.array([math.cos(az), math.sin(az), 0.0])
    return position, np.stack([x_axis, np.cross(direction, x_axis), direction], axis=1)


@pytest.mark.parametrize(
    "pose", [(0.0, 55.0, 0.9), (180.0, 55.0, 0.9), (-75.0, 40.0, 1.1), (33.0, 70.0, 0.6)]
)
def test_default_offset_and_roll_give_the_old_numbers_bit_for_bit(pose):
    az, el, dist = pose
    new = CameraPose(az, el, dist, target_offset_m=(0.0, 0.0), roll_deg=0.0)
    assert new == CameraPose(az, el, dist)
    old_pos, old_rot = _old_pose_maths(az, el, dist)
    np.testing.assert_array_equal(new.position(), old_pos)
    np.testing.assert_array_equal(new.rotation_matrix(), old_rot)


def test_default_scene_camera_is_the_published_one():
    """The global camera of the default scene, as written in the MJCF before offset / roll / drift existed: the
    published results were rendered from exactly this camera."""
    from lerobot_lpaf.envs.scene import WristCameraSpec, build_scene_xml

    for pose, expected in (
        (CameraPose(0.0), 'pos="0 -0.516219 0.737237"\n            quat="0.953717 0.300706 0 0" fovy="45"/>'),
        (
            CameraPose(-75.0, 40.0, 1.1, 50.0),
            'pos="-0.813936 -0.218094 0.707066"\n            quat="0.719022 0.335286 -0.257274 -0.551725" fovy="50"/>',
        ),
    ):
        assert expected in build_scene_xml("", pose, WristCameraSpec(), 64)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"roll_deg": 190.0}, "CameraPose.roll_deg must be in [-180, 180] degrees, found 190"),
        ({"roll_deg": float("nan")}, "CameraPose.roll_deg must be a finite number"),
        ({"target_offset_m": (0.3, 0.0)}, "CameraPose.target_offset_m[0] must be in [-0.25, 0.25] metres"),
        ({"target_offset_m": (0.0, -0.26)}, "found -0.26"),
        ({"target_offset_m": 0.1}, "must be a pair (x, y) of metres, found 0.1"),
        ({"target_offset_m": (0.0, "a")}, "real number"),
    ],
)
def test_offset_and_roll_validation(kwargs, fragment):
    with pytest.raises(ValueError) as err:
        CameraPose(0.0, **kwargs)
    assert fragment in str(err.value)


def test_full_circle_of_azimuths_renders(env):
    """Every azimuth of the circle is valid and -180 / 180 and 0 / 360 are the same camera."""
    views = env.render_global_views(
        {f"{a:g}": CameraPose(a) for a in (-360.0, -180.0, 0.0, 180.0, 270.0, -90.0, 360.0)}
    )
    np.testing.assert_array_equal(views["-180"], views["180"])
    np.testing.assert_array_equal(views["0"], views["360"])
    np.testing.assert_array_equal(views["0"], views["-360"])
    np.testing.assert_array_equal(views["270"], views["-90"])
    assert not np.array_equal(views["0"], views["180"])  # the block is seen from behind


def test_target_offset_moves_the_rig_and_shifts_the_table(env, seg_renderer):
    sim = env.sim
    pose = CameraPose(30.0, target_offset_m=(0.06, -0.04))
    # The camera orbits the look-at point: same direction and distance, translated by the offset.
    np.testing.assert_allclose(pose.position() - CameraPose(30.0).position(), [0.06, -0.04, 0.0], atol=1e-12)
    np.testing.assert_array_equal(pose.rotation_matrix(), CameraPose(30.0).rotation_matrix())
    env.sim.set_global_pose(pose)
    uv, _ = project_points(
        sim.data.cam_xpos[0], sim.data.cam_xmat[0], sim.model.cam_fovy[0], SIZE, SIZE, [[0.06, -0.04, 0.0]]
    )
    np.testing.assert_allclose(uv[0], [SIZE / 2, SIZE / 2], atol=1e-6)  # the look-at point: image centre

    def table_centroid(pose):
        sim.set_global_pose(pose)
        seg_renderer.update_scene(sim.data, camera=sim.global_cam_id)
        seg = seg_renderer.render()[..., 0]
        rows, cols = np.nonzero(seg == sim.model.geom("table").id)
        return cols.mean(), rows.mean()

    col_0, row_0 = table_centroid(CameraPose(0.0))
    col_x, row_x = table_centroid(CameraPose(0.0, target_offset_m=(0.08, 0.0)))
    col_y, row_y = table_centroid(CameraPose(0.0, target_offset_m=(0.0, 0.08)))
    assert col_x < col_0 - 3 and abs(row_x - row_0) < 1.5  # looking further right: the table moves left
    assert row_y > row_0 + 2 and abs(col_y - col_0) < 1.5  # looking further away: the table moves down
    env.sim.set_global_pose(CameraPose(0.0))


def test_roll_rotates_the_picture_about_its_centre(env):
    base = CameraPose(-20.0, elevation_deg=60.0)
    rolled = base.replace(roll_deg=90.0)
    # Same position and line of sight; image right turns towards the old image up.
    np.testing.assert_array_equal(rolled.position(), base.position())
    np.testing.assert_allclose(rolled.rotation_matrix()[:, 2], base.rotation_matrix()[:, 2], atol=1e-15)
    np.testing.assert_allclose(rolled.rotation_matrix()[:, 0], base.rotation_matrix()[:, 1], atol=1e-15)
    # Projections turn clockwise about the image centre by the roll angle.
    point = np.array([[0.12, 0.05, 0.0]])
    centre = np.array([SIZE / 2, SIZE / 2])

    def uv(pose):
        rot = pose.rotation_matrix()
        return project_points(pose.position(), rot, pose.fovy_deg, SIZE, SIZE, point)[0][0] - centre

    for roll in (-30.0, 25.0, 90.0):
        a, b = uv(base), uv(base.replace(roll_deg=roll))
        turn = math.degrees(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]))  # pixel y down: clockwise > 0
        assert (turn + 180) % 360 - 180 == pytest.approx(roll, abs=1e-6)
        assert np.linalg.norm(b) == pytest.approx(np.linalg.norm(a), rel=1e-9)
    # And MuJoCo draws it: a 90 degree roll is the picture turned a quarter clockwise, pixel for pixel.
    views = env.render_global_views({"base": base, "rolled": rolled, "r10": base.replace(roll_deg=10.0)})
    np.testing.assert_array_equal(views["rolled"], np.rot90(views["base"], k=-1))
    assert np.abs(views["r10"].astype(int) - views["base"].astype(int)).max(axis=-1).mean() > 5


def test_pose_space_fixed_ranges_and_deterministic_draws():
    """PoseSpace (lpaf-record --aux-camera): a fixed space is one CameraPose; a ranged one draws each episode's
    pose inside its ranges, the same for the same (seed, stream), another for another seed or stream."""
    from lerobot_lpaf.envs.camera import PoseSpace

    fixed = PoseSpace(45.0, 65.0, 1.0, 40.0, (0.03, -0.02), 5.0)
    assert fixed.fixed and fixed.ranged == () and fixed.ranges() == {}
    assert fixed.pose() == CameraPose(45.0, 65.0, 1.0, 40.0, (0.03, -0.02), 5.0)
    assert fixed.draw(7, "a") == fixed.pose()

    space = PoseSpace((-90.0, 90.0), (35.0, 75.0), target_offset_m=((-0.05, 0.05), 0.0))
    assert space.ranged == ("azimuth_deg", "elevation_deg", "target_offset_m")
    assert space.ranges() == {
        "azimuth_deg": [-90.0, 90.0],
        "elevation_deg": [35.0, 75.0],
        "target_offset_m": [[-0.05, 0.05], [0.0, 0.0]],
    }
    with pytest.raises(ValueError, match="draw it per episode"):
        space.pose()
    draws = [space.draw(seed, "orbit") for seed in range(20)]
    assert draws[3] == space.draw(3, "orbit")  # a pure function of (seed, stream)
    assert space.draw(3, "other") != draws[3]  # streams with the same ranges do not move together
    assert len({d.azimuth_deg for d in draws}) == 20
    for d in draws:
        assert -90 <= d.azimuth_deg <= 90 and 35 <= d.elevation_deg <= 75
        assert -0.05 <= d.target_offset_m[0] <= 0.05 and d.target_offset_m[1] == 0.0
        assert (d.distance_m, d.fovy_deg, d.roll_deg) == (0.9, 45.0, 0.0)
    # A range on one parameter leaves the draws of the others as they were.
    wider = PoseSpace(
        (-90.0, 90.0), (35.0, 75.0), fovy_deg=(30.0, 60.0), target_offset_m=((-0.05, 0.05), 0.0)
    )
    assert wider.draw(3, "orbit").azimuth_deg == draws[3].azimuth_deg


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        (
            {"elevation_deg": (35.0, 95.0)},
            "PoseSpace.elevation_deg (upper bound) must be in the open interval",
        ),
        ({"azimuth_deg": (50.0, 40.0)}, "must be a range with lower bound < upper bound, found (50, 40)"),
        ({"target_offset_m": ((-0.3, 0.0), 0.0)}, "PoseSpace.target_offset_m[0] (lower bound) must be in"),
        ({"distance_m": (0.2, 1.0)}, "PoseSpace.distance_m (lower bound) must be in (0.4, 5] metres"),
    ],
)
def test_pose_space_validation(kwargs, fragment):
    from lerobot_lpaf.envs.camera import PoseSpace

    with pytest.raises(ValueError) as err:
        PoseSpace(**{"azimuth_deg": 0.0, **kwargs})
    assert fragment in str(err.value)

"""The appearance axis of both sims (lights, colours, distractors; fixed, per episode, drifting): the default is
today's scene byte for byte, every flag changes the global render where it should and leaves the cameras'
geometry alone, bad values are refused with messages naming field, range and value, and the draws come from the
episode seed without touching the task or the camera."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import draccus
import mujoco
import numpy as np
import pytest
from lerobot.envs.configs import EnvConfig
from lerobot.envs.factory import make_env_config

from lerobot_lpaf.envs.appearance import (
    APPEARANCE_FIELDS,
    DISTRACTOR_CLEARANCE_PX,
    HEADLIGHT_AMBIENT,
    HEADLIGHT_DIFFUSE,
    LIGHT_DIFFUSE,
    LIGHT_NAME,
    Appearance,
    AppearanceRanges,
    AppearanceRig,
    AppearanceSpec,
    LightDrift,
    distractor_geom_name,
    parse_appearance_spec,
)
from lerobot_lpaf.envs.buttons3d import BUTTON_RADIUS_PX, Buttons3DEnv
from lerobot_lpaf.envs.configs import APPEARANCE_NEUTRAL_ENV_VALUES
from lerobot_lpaf.envs.pusht3d import PushT3DEnv, t_geometry
from lerobot_lpaf.envs.scene import GLOBAL_CAMERA, PUSHER_RADIUS_M, WRIST_CAMERA, build_scene_xml

SIZE = 48
TASKS = (Buttons3DEnv, PushT3DEnv)
# The last commit before the appearance axis: its code renders "today's" scene.
REFERENCE_COMMIT = "a9c7ee28d4777d40b8383b1c6f580899e79db53b"
REPO = Path(__file__).resolve().parents[1]
SEEDS = (0, 7)
STEPS = 3


@dataclass
class _Cli:
    env: EnvConfig


def _make(cls, **kwargs):
    return cls(image_size=SIZE, render_size=SIZE, **kwargs)


def _still(env) -> np.ndarray:
    """An action that keeps the pusher where it is."""
    return env.sim.pusher_px().astype(np.float32)


def _frames(env, seed: int) -> list[np.ndarray]:
    """Global and wrist observations and render() after reset and after each of STEPS fixed steps."""
    obs, _ = env.reset(seed=seed)
    out = [obs["pixels"]["global"], obs["pixels"]["wrist"], env.render()]
    for k in range(STEPS):
        obs, *_ = env.step(np.array([100.0 + 60.0 * k, 300.0], dtype=np.float32))
        out += [obs["pixels"]["global"], obs["pixels"]["wrist"], env.render()]
    return out


def _seg(env, camera: str) -> np.ndarray:
    """Geom id of every pixel of ``camera`` (segmentation render), (SIZE, SIZE)."""
    sim = env.sim
    renderer = mujoco.Renderer(sim.model, SIZE, SIZE)
    try:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(
            sim.data, camera=sim.global_cam_id if camera == GLOBAL_CAMERA else sim.wrist_cam_id
        )
        return renderer.render()[..., 0].copy()
    finally:
        renderer.close()


def _mask(env, seg: np.ndarray, *names: str) -> np.ndarray:
    ids = [mujoco.mj_name2id(env.sim.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    return np.isin(seg, ids)


def _camera_geometry(env) -> list[np.ndarray]:
    sim = env.sim
    out = []
    for cam in (sim.global_cam_id, sim.wrist_cam_id):
        out += [sim.data.cam_xpos[cam].copy(), sim.data.cam_xmat[cam].copy(), sim.model.cam_fovy[cam].copy()]
    return out


# --- the default is today's scene -------------------------------------------------------------------------------
def test_defaults_are_the_compiled_scene_and_writing_them_changes_no_byte():
    env = _make(Buttons3DEnv)
    model = env.sim.model
    assert env._appearance_rig is None and env.sim.distractor_slots == 0  # the default env writes nothing
    light = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, LIGHT_NAME)
    f32 = np.float32
    np.testing.assert_array_equal(model.vis.headlight.ambient, f32([HEADLIGHT_AMBIENT] * 3))
    np.testing.assert_array_equal(model.vis.headlight.diffuse, f32([HEADLIGHT_DIFFUSE] * 3))
    np.testing.assert_array_equal(model.light_diffuse[light], f32([LIGHT_DIFFUSE] * 3))
    np.testing.assert_array_equal(model.light_dir[light], Appearance().light_direction())
    for field_name, material in (("table_rgb", "table"), ("floor_rgb", "floor"), ("wall_rgb", "wall")):
        mat = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, material)
        np.testing.assert_array_equal(model.mat_rgba[mat], f32([*getattr(Appearance(), field_name), 1.0]))
    before = [
        a.tobytes()
        for a in (
            model.vis.headlight.ambient,
            model.vis.headlight.diffuse,
            model.light_diffuse,
            model.light_dir,
        )
    ] + [model.mat_rgba.tobytes(), model.geom_rgba.tobytes()]
    AppearanceRig(model).apply(Appearance())
    after = [
        a.tobytes()
        for a in (
            model.vis.headlight.ambient,
            model.vis.headlight.diffuse,
            model.light_diffuse,
            model.light_dir,
        )
    ] + [model.mat_rgba.tobytes(), model.geom_rgba.tobytes()]
    assert before == after
    env.close()


@pytest.mark.parametrize("cls", TASKS)
def test_default_xml_and_frames_do_not_depend_on_how_the_default_is_spelled(cls):
    """No appearance argument, every field spelled at its default, and ranges of width 0 at the defaults (which
    make the env write every light and colour at every reset): the same XML and the same frames, byte for byte."""
    plain = _make(cls)
    explicit = _make(
        cls,
        appearance={name: getattr(Appearance(), name) for name in APPEARANCE_FIELDS},
        appearance_ranges=AppearanceRanges(),
        light_drift=LightDrift(),
    )
    forced = _make(
        cls,
        appearance_ranges={name: (getattr(Appearance(), name),) * 2 for name in APPEARANCE_FIELDS},
        light_drift=LightDrift(kind="linear"),
    )
    assert forced._appearance_rig is not None  # the write path runs
    assert plain.sim.xml == explicit.sim.xml == forced.sim.xml
    assert plain.sim.xml == build_scene_xml(
        plain._objects_xml(),
        plain.camera_rig.base_pose,
        plain.sim.wrist,
        offscreen_size=SIZE,
        pusher_rgba=plain.pusher_rgba,
        landmark_rgba=plain.landmark_rgba,
    )
    assert "distractor" not in plain.sim.xml
    for seed in SEEDS:
        reference = _frames(plain, seed)
        for other in (explicit, forced):
            for a, b in zip(reference, _frames(other, seed), strict=True):
                assert a.tobytes() == b.tobytes()
        assert forced.appearance == Appearance()
    for env in (plain, explicit, forced):
        env.close()


_REFERENCE_SCRIPT = textwrap.dedent(
    f"""
    import sys
    import numpy as np
    from lerobot_lpaf.envs.buttons3d import Buttons3DEnv
    from lerobot_lpaf.envs.pusht3d import PushT3DEnv

    out = {{}}
    for cls in (Buttons3DEnv, PushT3DEnv):
        env = cls(image_size={SIZE}, render_size={SIZE})
        for seed in {SEEDS!r}:
            obs, _ = env.reset(seed=seed)
            frames = [obs["pixels"]["global"], obs["pixels"]["wrist"], env.render()]
            for k in range({STEPS}):
                obs, *_ = env.step(np.array([100.0 + 60.0 * k, 300.0], dtype=np.float32))
                frames += [obs["pixels"]["global"], obs["pixels"]["wrist"], env.render()]
            out[f"{{cls.__name__}}_{{seed}}"] = np.stack(frames)
        env.close()
    np.savez(sys.argv[1], **out)
    """
)


def test_default_renders_byte_identically_to_the_code_before_the_appearance_axis(tmp_path):
    """The envs of REFERENCE_COMMIT (extracted with git, run in a subprocess on this machine, so the same GL
    build renders both) and of this code give the same frames, byte for byte, for both tasks, global and wrist
    cameras and render(), at reset and after steps. Update REFERENCE_COMMIT when the scene changes on purpose."""
    git = shutil.which("git")
    if (
        git is None
        or subprocess.run(
            [git, "-C", str(REPO), "cat-file", "-e", f"{REFERENCE_COMMIT}^{{commit}}"], capture_output=True
        ).returncode
    ):
        pytest.skip(f"git or the reference commit {REFERENCE_COMMIT[:10]} is not available")
    old = tmp_path / "old"
    old.mkdir()
    archive = subprocess.run(
        [git, "-C", str(REPO), "archive", REFERENCE_COMMIT, "lerobot_lpaf/envs"],
        capture_output=True,
        check=True,
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(old)], input=archive, check=True)
    # Only the sims: empty package files, so that neither lerobot nor the policy is imported.
    (old / "lerobot_lpaf" / "__init__.py").write_text("")
    (old / "lerobot_lpaf" / "envs" / "__init__.py").write_text("")
    (tmp_path / "render_old.py").write_text(_REFERENCE_SCRIPT)
    env_vars = {**os.environ, "PYTHONPATH": str(old), "OMP_NUM_THREADS": "1"}
    result = subprocess.run(
        [sys.executable, str(tmp_path / "render_old.py"), str(tmp_path / "old.npz")],
        cwd=tmp_path,
        env=env_vars,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    reference = np.load(tmp_path / "old.npz")
    for cls in TASKS:
        env = _make(cls)
        for seed in SEEDS:
            frames = np.stack(_frames(env, seed))
            old_frames = reference[f"{cls.__name__}_{seed}"]
            assert frames.shape == old_frames.shape
            assert frames.tobytes() == old_frames.tobytes(), f"{cls.__name__} seed {seed}"
        env.close()


# --- every flag changes the global render where it should --------------------------------------------------------
SEED = 3
# (Appearance changes, geoms whose pixels must change, geoms whose pixels must stay exactly as they were)
FLAG_CASES = {
    "table_rgb": ({"table_rgb": (0.2, 0.6, 0.3)}, ("table",), ("floor", "wall_px", "wall_nx", "wall_ny")),
    "floor_rgb": ({"floor_rgb": (0.8, 0.1, 0.1)}, ("floor",), ("table", "wall_px", "wall_nx", "wall_ny")),
    "wall_rgb": (
        {"wall_rgb": (0.1, 0.2, 0.8)},
        ("wall_px", "wall_nx", "wall_ny"),
        ("table", "floor", "wall_py"),
    ),
    "headlight_intensity": ({"headlight_intensity": 0.5}, ("table", "floor"), ()),
    "headlight_rgb": ({"headlight_rgb": (1.0, 0.4, 0.4)}, ("table", "floor"), ()),
    # The light from straight above lights horizontal faces, not the far wall's face turned to the camera.
    "light_intensity": ({"light_intensity": 0.2}, ("table", "floor"), ("wall_py",)),
    "light_rgb": ({"light_rgb": (0.2, 0.2, 1.0)}, ("table", "floor"), ("wall_py",)),
    "light_elevation_deg": ({"light_elevation_deg": 30.0}, ("table", "floor", "wall_py"), ()),
    # At an elevation of 30 degrees the light from the front (azimuth 0) and from the right (90) light the
    # horizontal floor alike, but only the one from the front lights the far wall's face turned to the camera.
    "light_azimuth_deg": ({"light_elevation_deg": 30.0, "light_azimuth_deg": 90.0}, ("wall_py",), ("floor",)),
    "n_distractors": ({"n_distractors": 4}, (), ()),
}


@pytest.fixture(scope="module")
def default_views():
    out = {}
    for cls in TASKS:
        env = _make(cls)
        env.reset(seed=SEED)
        out[cls] = (env.render(), _seg(env, GLOBAL_CAMERA), _seg(env, WRIST_CAMERA), _camera_geometry(env))
        env.close()
    return out


@pytest.mark.parametrize("cls", TASKS)
@pytest.mark.parametrize("flag", list(FLAG_CASES))
def test_each_flag_changes_the_global_render_where_it_should(cls, flag, default_views):
    changes, changed, unchanged = FLAG_CASES[flag]
    base_image, base_seg, base_wrist_seg, base_geometry = default_views[cls]
    if flag == "light_azimuth_deg":  # compared with the same low light from the front
        ref = _make(cls, appearance={"light_elevation_deg": 30.0})
        ref.reset(seed=SEED)
        base_image = ref.render()
        ref.close()
    env = _make(cls, appearance=changes)
    env.reset(seed=SEED)
    image, seg = env.render(), _seg(env, GLOBAL_CAMERA)
    diff = np.abs(image.astype(int) - base_image.astype(int)).max(axis=-1)
    if flag == "n_distractors":
        ids = [
            mujoco.mj_name2id(env.sim.model, mujoco.mjtObj.mjOBJ_GEOM, distractor_geom_name(i, k))
            for i in range(4)
            for k in ("box", "cylinder")
        ]
        shown = np.isin(seg, ids)
        assert shown.sum() >= 4 * 3  # each distractor covers pixels of the global image
        assert (diff[shown] > 0).mean() > 0.5
        assert not diff[~shown & (seg == base_seg)].any()  # nothing else changed
    else:
        np.testing.assert_array_equal(seg, base_seg)  # lights and colours do not move anything
        for name in changed:
            where = _mask(env, seg, name)
            assert where.sum() >= 3, name
            assert (diff[where] > 2).mean() > 0.8, f"{flag}: {name} pixels did not change"
        for name in unchanged:
            where = _mask(env, seg, name)
            assert not diff[where].any(), f"{flag}: {name} pixels changed"
    # The cameras' geometry is that of the default scene: poses, field of view, what the wrist camera sees where.
    for a, b in zip(_camera_geometry(env), base_geometry, strict=True):
        np.testing.assert_array_equal(a, b)
    if flag != "n_distractors":
        np.testing.assert_array_equal(_seg(env, WRIST_CAMERA), base_wrist_seg)
    env.close()


def test_light_colour_and_intensity_go_the_right_way(default_views):
    image, seg = default_views[Buttons3DEnv][0], default_views[Buttons3DEnv][1]
    for changes, check in (
        ({"light_intensity": 0.2}, lambda new, old: new.mean() < old.mean() - 10),
        ({"headlight_intensity": 0.5}, lambda new, old: new.mean() < old.mean() - 10),
        ({"light_rgb": (0.2, 0.2, 1.0)}, lambda new, old: new[:, 2].mean() - new[:, 0].mean() > 10),
        ({"table_rgb": (0.2, 0.2, 0.9)}, lambda new, old: new[:, 2].mean() - new[:, 0].mean() > 50),
    ):
        env = _make(Buttons3DEnv, appearance=changes)
        env.reset(seed=SEED)
        table = _mask(env, seg, "table")
        assert check(env.render()[table].astype(float), image[table].astype(float)), changes
        env.close()


# --- validation ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("field", "value", "fragments"),
    [
        ("light_intensity", -0.1, ("Appearance.light_intensity must be in [0, 3]", "found -0.1")),
        ("headlight_intensity", 3.5, ("Appearance.headlight_intensity must be in [0, 3]", "found 3.5")),
        ("light_intensity", float("nan"), ("Appearance.light_intensity", "finite")),
        ("light_rgb", (1.2, 0.0, 0.0), ("Appearance.light_rgb[0] must be in [0, 1]", "found 1.2")),
        ("headlight_rgb", (0.5, -0.1, 0.0), ("Appearance.headlight_rgb[1] must be in [0, 1]", "found -0.1")),
        ("table_rgb", (0.5, 0.5), ("Appearance.table_rgb must be an RGB colour", "found (0.5, 0.5)")),
        ("floor_rgb", ("a", 0, 0), ("Appearance.floor_rgb[0] must be a real number", "found 'a'")),
        ("wall_rgb", 0.5, ("Appearance.wall_rgb must be an RGB colour", "found 0.5")),
        ("light_elevation_deg", 0.0, ("Appearance.light_elevation_deg must be in (0, 90]", "found 0")),
        ("light_elevation_deg", 95.0, ("(0, 90]", "found 95")),
        ("light_azimuth_deg", 400.0, ("Appearance.light_azimuth_deg must be in [-360, 360]", "found 400")),
        ("n_distractors", 9, ("Appearance.n_distractors must be in [0, 8]", "found 9")),
        ("n_distractors", 1.5, ("Appearance.n_distractors must be an int in [0, 8]", "found 1.5")),
        ("n_distractors", True, ("Appearance.n_distractors must be an int", "found True")),
    ],
)
def test_appearance_rejects_bad_values(field, value, fragments):
    with pytest.raises(ValueError) as err:
        Appearance(**{field: value})
    for fragment in fragments:
        assert fragment in str(err.value)


@pytest.mark.parametrize(
    ("field", "value", "fragments"),
    [
        (
            "light_intensity",
            (1.2, 0.3),
            ("AppearanceRanges.light_intensity must have lower bound <= upper", "(1.2, 0.3)"),
        ),
        (
            "light_intensity",
            (0.5,),
            ("AppearanceRanges.light_intensity must be a pair (lo, hi)", "found (0.5,)"),
        ),
        (
            "light_elevation_deg",
            (30.0, 100.0),
            ("light_elevation_deg (upper bound) must be in (0, 90]", "found 100"),
        ),
        (
            "table_rgb",
            ((0.5, 0.5, 0.5), (0.4, 1.0, 1.0)),
            ("table_rgb must have lower bound <= upper bound in every",),
        ),
        (
            "floor_rgb",
            ((0.0, 0.0, 0.0), (1.0, 1.0, 2.0)),
            ("floor_rgb (upper bound)[2] must be in [0, 1]", "found 2"),
        ),
        ("n_distractors", (0, 9), ("n_distractors (upper bound) must be in [0, 8]", "found 9")),
        ("n_distractors", (3, 1), ("n_distractors must have lower bound <= upper bound", "(3, 1)")),
    ],
)
def test_ranges_reject_bad_values(field, value, fragments):
    with pytest.raises(ValueError) as err:
        AppearanceRanges(**{field: value})
    for fragment in fragments:
        assert fragment in str(err.value)


@pytest.mark.parametrize(
    ("kwargs", "fragments"),
    [
        (
            {"appearance": {"light_intensity": 5.0}},
            ("--env.appearance.light_intensity must be in [0, 3]", "found 5"),
        ),
        (
            {"appearance": {"wall_rgb": (2.0, 0.0, 0.0)}},
            ("--env.appearance.wall_rgb[0] must be in [0, 1]", "found 2"),
        ),
        ({"appearance": {"light_intesity": 1.0}}, ("--env.appearance: unknown fields ['light_intesity']",)),
        (
            {"appearance_ranges": {"n_distractors": (3, 1)}},
            ("--env.appearance_ranges.n_distractors must have lower",),
        ),
        (
            {"light_drift": {"light_intensity": -1.0}},
            ("--env.light_drift.light_intensity must be >= 0", "found -1"),
        ),
        ({"light_drift": {"kind": "jump"}}, ("--env.light_drift.kind must be one of", "found 'jump'")),
        ({"light_drift": {"azimuth": 1.0}}, ("--env.light_drift: unknown fields ['azimuth']",)),
    ],
)
def test_env_configs_and_envs_reject_bad_values_naming_the_field(kwargs, fragments):
    for env_type in ("pusht3d", "buttons3d"):
        with pytest.raises(ValueError) as err:
            make_env_config(env_type, **kwargs)
        for fragment in fragments:
            assert fragment in str(err.value)
    with pytest.raises(ValueError) as err:  # the env itself, before building any scene
        Buttons3DEnv(image_size=SIZE, **kwargs)
    assert fragments[0].replace("--env.", "Buttons3DEnv.") in str(err.value)


def test_cli_parses_the_appearance_and_refuses_bad_values():
    cfg = draccus.parse(
        _Cli,
        args=[
            "--env.type=pusht3d",
            "--env.appearance.light_intensity=0.6",
            "--env.appearance.table_rgb=[0.8,0.7,0.6]",
            "--env.appearance.n_distractors=2",
            "--env.appearance_ranges.light_azimuth_deg=[-90,90]",
            "--env.appearance_ranges.table_rgb=[[0.5,0.5,0.5],[1,1,1]]",
            "--env.appearance_ranges.n_distractors=[0,4]",
            "--env.light_drift.kind=linear",
            "--env.light_drift.light_intensity=-0.01",
        ],
    ).env
    assert cfg.appearance == Appearance(light_intensity=0.6, table_rgb=(0.8, 0.7, 0.6), n_distractors=2)
    assert cfg.appearance_ranges == AppearanceRanges(
        light_azimuth_deg=(-90.0, 90.0), table_rgb=((0.5, 0.5, 0.5), (1.0, 1.0, 1.0)), n_distractors=(0, 4)
    )
    assert cfg.light_drift == LightDrift(kind="linear", light_intensity=-0.01)
    kwargs = cfg.gym_kwargs
    assert (kwargs["appearance"], kwargs["appearance_ranges"], kwargs["light_drift"]) == (
        cfg.appearance,
        cfg.appearance_ranges,
        cfg.light_drift,
    )
    default = make_env_config("buttons3d")
    for name, neutral in APPEARANCE_NEUTRAL_ENV_VALUES.items():
        assert getattr(default, name) == neutral and default.gym_kwargs[name] == neutral
    with pytest.raises(draccus.utils.ParsingError) as err:
        draccus.parse(_Cli, args=["--env.type=buttons3d", "--env.appearance.light_elevation_deg=0"])
    chain, cause = [], err.value
    while cause is not None:
        chain.append(str(cause))
        cause = cause.__cause__ or cause.__context__
    assert any("Appearance.light_elevation_deg must be in (0, 90]" in c and "found 0" in c for c in chain), (
        chain
    )


# --- per-episode ranges -------------------------------------------------------------------------------------------
RANGES = {
    "headlight_intensity": (0.5, 1.5),
    "headlight_rgb": ((0.7, 0.7, 0.7), (1.0, 1.0, 1.0)),
    "light_intensity": (0.3, 1.2),
    "light_rgb": ((0.6, 0.6, 0.6), (1.0, 1.0, 1.0)),
    "light_azimuth_deg": (-90.0, 90.0),
    "light_elevation_deg": (40.0, 90.0),
    "table_rgb": ((0.5, 0.5, 0.5), (1.0, 1.0, 1.0)),
    "floor_rgb": ((0.0, 0.0, 0.0), (0.5, 0.5, 0.5)),
    "wall_rgb": ((0.2, 0.1, 0.0), (0.6, 0.5, 0.4)),
    "n_distractors": (0, 5),
}


def _layout(env) -> tuple:
    if isinstance(env, Buttons3DEnv):
        return (
            env.button_px.tobytes(),
            tuple(env.button_colors),
            env.target_index,
            env.sim.pusher_px().tobytes(),
        )
    return (env.block_pose().tobytes(), env.sim.pusher_px().tobytes())


@pytest.mark.parametrize("cls", TASKS)
def test_ranges_draw_per_episode_seed_and_leave_task_and_camera_alone(cls):
    camera = {"camera_azimuth_range": (-45.0, 45.0)}
    plain = _make(cls, **camera)
    ranged = _make(cls, appearance_ranges=RANGES, **camera)
    drawn = []
    for seed in range(6):
        plain.reset(seed=seed)
        ranged.reset(seed=seed)
        assert _layout(ranged) == _layout(plain) and ranged.camera_pose == plain.camera_pose
        app = ranged.appearance
        for name, (lo, hi) in RANGES.items():
            value = getattr(app, name)
            if isinstance(lo, tuple):
                assert all(a <= v <= b for a, v, b in zip(lo, value, hi, strict=True)), name
            else:
                assert lo <= value <= hi, name
        assert len(ranged.distractors) == app.n_distractors
        drawn.append(app)
    for name in RANGES:
        assert len({getattr(a, name) for a in drawn}) >= (3 if name == "n_distractors" else 6), name
    # The same seed: the same appearance and frames, in this env and in a fresh one.
    frame = ranged.reset(seed=4)[0]["pixels"]["global"]
    assert ranged.appearance == drawn[4]
    fresh = _make(cls, appearance_ranges=RANGES, **camera)
    assert fresh.reset(seed=4)[0]["pixels"]["global"].tobytes() == frame.tobytes()
    assert fresh.appearance == drawn[4] and fresh.distractors == ranged.distractors
    # One range's draws do not depend on which other ranges are set.
    alone = AppearanceRanges(light_intensity=RANGES["light_intensity"])
    assert [alone.sample(Appearance(), s).light_intensity for s in range(6)] == [
        a.light_intensity for a in drawn
    ]
    for env in (plain, ranged, fresh):
        env.close()


# --- distractors --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", TASKS)
def test_distractors_keep_clear_of_the_task_and_each_other_and_change_no_dynamics(cls):
    env = _make(cls, appearance={"n_distractors": 8})
    plain = _make(cls)
    seen = set()
    for seed in range(25):
        env.reset(seed=seed)
        assert len(env.distractors) == 8
        shapes = [d.footprint() for d in env.distractors]
        for i, shape in enumerate(shapes):
            minx, miny, maxx, maxy = shape.bounds
            assert (
                min(minx, miny) >= 7.0 + DISTRACTOR_CLEARANCE_PX
                and max(maxx, maxy) <= 505 - DISTRACTOR_CLEARANCE_PX
            )
            for other in shapes[i + 1 :]:
                assert shape.distance(other) >= DISTRACTOR_CLEARANCE_PX - 1e-6
            pusher = shape.distance(_point(env.sim.pusher_px()))
            assert pusher >= PUSHER_RADIUS_M * 1000 + DISTRACTOR_CLEARANCE_PX - 1e-6
            if isinstance(env, Buttons3DEnv):
                for centre in env.button_px:
                    assert shape.distance(_point(centre)) >= BUTTON_RADIUS_PX + DISTRACTOR_CLEARANCE_PX - 1e-6
            else:
                assert shape.distance(env.goal_geometry) >= DISTRACTOR_CLEARANCE_PX - 1e-6
                assert shape.distance(t_geometry(env.block_pose())) >= DISTRACTOR_CLEARANCE_PX - 1e-6
        seen.add(env.distractors[0].xy_px)
        # Non-colliding: the geoms take part in no contact.
        for d in range(8):
            for kind in ("box", "cylinder"):
                gid = mujoco.mj_name2id(
                    env.sim.model, mujoco.mjtObj.mjOBJ_GEOM, distractor_geom_name(d, kind)
                )
                assert env.sim.model.geom_contype[gid] == 0 and env.sim.model.geom_conaffinity[gid] == 0
    assert len(seen) == 25
    # The same actions move the pusher (and the block) exactly as without distractors, straight through them.
    for seed in (0, 1):
        trajectories = []
        for e in (env, plain):
            e.reset(seed=seed)
            path = []
            for k in range(8):
                obs, *_ = e.step(np.array([60.0 + 50.0 * k, 60.0 + 45.0 * k], dtype=np.float32))
                path.append(e.sim.data.qpos.copy())
            trajectories.append(np.array(path))
        np.testing.assert_array_equal(*trajectories)
    env.close()
    plain.close()


def _point(xy):
    from shapely.geometry import Point

    return Point(xy)


def test_unused_distractor_slots_are_hidden():
    env = _make(PushT3DEnv, appearance_ranges={"n_distractors": (0, 3)})
    counts = set()
    for seed in range(12):
        env.reset(seed=seed)
        n = len(env.distractors)
        counts.add(n)
        seg = np.concatenate([_seg(env, GLOBAL_CAMERA), _seg(env, WRIST_CAMERA)])
        for slot in range(3):
            ids = [
                mujoco.mj_name2id(env.sim.model, mujoco.mjtObj.mjOBJ_GEOM, distractor_geom_name(slot, k))
                for k in ("box", "cylinder")
            ]
            if slot >= n:
                assert not np.isin(seg, ids).any() and (env.sim.model.geom_rgba[ids, 3] == 0).all()
    assert counts == {0, 1, 2, 3}
    env.close()


# --- light drift ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", TASKS)
def test_light_drift_changes_the_render_within_an_episode_and_nothing_else(cls):
    drift = LightDrift(
        light_intensity=0.1, light_azimuth_deg=5.0, light_elevation_deg=5.0, headlight_intensity=0.05
    )
    drifting = _make(cls, appearance={"light_elevation_deg": 60.0}, light_drift=drift)
    fixed = _make(cls, appearance={"light_elevation_deg": 60.0})
    runs = {}
    for name, env in (("drifting", drifting), ("fixed", fixed)):
        obs, _ = env.reset(seed=2)
        frames, states, lights = [obs["pixels"]["global"]], [obs["agent_pos"]], [env.appearance]
        for _ in range(4):
            obs, *_ = env.step(_still(env))
            frames.append(obs["pixels"]["global"])
            states.append(obs["agent_pos"])
            lights.append(env.appearance)
        runs[name] = (frames, states, lights, _camera_geometry(env))
    frames, states, lights, geometry = runs["drifting"]
    fixed_frames = runs["fixed"][0]
    assert frames[0].tobytes() == fixed_frames[0].tobytes()  # the drift starts from the episode's appearance
    assert all(a.tobytes() != b.tobytes() for a, b in zip(frames[1:], fixed_frames[1:], strict=True))
    assert len({a.light_intensity for a in lights}) == 5 and len({a.light_azimuth_deg for a in lights}) == 5
    np.testing.assert_array_equal(np.array(states), np.array(runs["fixed"][1]))
    for a, b in zip(geometry, runs["fixed"][3], strict=True):
        np.testing.assert_array_equal(a, b)
    # The same seed gives the same light path.
    drifting.reset(seed=2)
    again = []
    for _ in range(4):
        drifting.step(_still(drifting))
        again.append(drifting.appearance)
    assert again == lights[1:]
    drifting.close()
    fixed.close()


def test_linear_light_drift_is_exact_and_stays_valid():
    env = _make(
        Buttons3DEnv,
        appearance={"light_intensity": 0.2},
        light_drift={
            "kind": "linear",
            "light_intensity": -0.05,
            "light_elevation_deg": -40.0,
            "light_rgb": -0.3,
        },
    )
    env.reset(seed=0)
    env.step(_still(env))
    assert env.appearance.light_intensity == pytest.approx(0.15)
    assert env.appearance.light_elevation_deg == pytest.approx(50.0)
    for _ in range(5):
        env.step(_still(env))
    app = env.appearance
    assert app.light_intensity == 0.0 and app.light_elevation_deg == 1.0 and app.light_rgb == (0.0, 0.0, 0.0)
    env.reset(seed=0)  # a new episode starts from the fixed appearance again
    assert env.appearance.light_intensity == 0.2
    env.close()


# --- the tools' spelling ----------------------------------------------------------------------------------------
def test_parse_appearance_spec():
    spec = parse_appearance_spec(
        ["light_intensity=0.5,table_rgb=0.8/0.2/0.2", "light_azimuth_deg=-90..90,wall_rgb=0/0/0..1/0.5/0.5"]
        + ["n_distractors=0..4,drift.kind=linear,drift.light_intensity=0.02"]
    )
    assert spec.appearance == Appearance(light_intensity=0.5, table_rgb=(0.8, 0.2, 0.2))
    assert spec.ranges == AppearanceRanges(
        light_azimuth_deg=(-90.0, 90.0), wall_rgb=((0.0, 0.0, 0.0), (1.0, 0.5, 0.5)), n_distractors=(0, 4)
    )
    assert spec.drift == LightDrift(kind="linear", light_intensity=0.02)
    assert spec.as_dict() == {
        "appearance": {"light_intensity": 0.5, "table_rgb": [0.8, 0.2, 0.2]},
        "ranges": {
            "light_azimuth_deg": [-90.0, 90.0],
            "wall_rgb": [[0.0, 0.0, 0.0], [1.0, 0.5, 0.5]],
            "n_distractors": [0, 4],
        },
        "drift": {**LightDrift(kind="linear").__dict__, "light_intensity": 0.02},
    }
    cfg = make_env_config("buttons3d", **spec.env_config_kwargs())
    assert cfg.appearance == spec.appearance and cfg.light_drift == spec.drift
    empty = parse_appearance_spec("")
    assert empty.is_default and empty.as_dict() == {} and empty == AppearanceSpec()
    assert empty.env_config_kwargs() == APPEARANCE_NEUTRAL_ENV_VALUES


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        ("light_intensity=5", ("--appearance light_intensity must be in [0, 3]", "found 5")),
        ("light_intensity=abc", ("--appearance light_intensity: expected a number", "'abc'")),
        ("light_intensity=1.2..0.3", ("--appearance light_intensity must have lower bound <= upper bound",)),
        ("light_intensity=1..2..3", ("expected a value or a range lo..hi",)),
        ("table_rgb=0.5/0.5", ("--appearance table_rgb: expected a colour r/g/b", "'0.5/0.5'")),
        ("table_rgb=0.5/0.5/1.5", ("--appearance table_rgb[2] must be in [0, 1]", "found 1.5")),
        ("n_distractors=2.5", ("--appearance n_distractors: expected an int in [0, 8]", "'2.5'")),
        ("n_distractors=0..12", ("n_distractors (upper bound) must be in [0, 8]", "found 12")),
        ("brightness=1", ("unknown or malformed 'brightness=1'", "light_intensity")),
        ("light_intensity=1,light_intensity=2", ("light_intensity is given twice",)),
        ("drift.light_intensity=-1", ("--appearance drift.light_intensity must be >= 0", "found -1")),
        ("drift.kind=jump", ("--appearance drift.kind must be one of", "'jump'")),
    ],
)
def test_parse_appearance_spec_rejects_bad_values(text, fragments):
    with pytest.raises(ValueError) as err:
        parse_appearance_spec(text)
    for fragment in fragments:
        assert fragment in str(err.value)

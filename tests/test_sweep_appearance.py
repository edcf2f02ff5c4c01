"""lpaf-sweep over the scene's appearance: --appearance for every episode, appearance dimensions of the grid,
resume keys of the cells evaluated before the appearance fields, reports, errors; and end to end (tiny
checkpoint) a grid crossing the camera with the light, and remounts with a random appearance per episode."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest

from lerobot_lpaf.envs.appearance import Appearance, AppearanceRanges
from lerobot_lpaf.envs.configs import Buttons3DEnvConfig, PushT3DEnvConfig
from lerobot_lpaf.tools.common.appearance import parse_appearance_option, with_appearance
from lerobot_lpaf.tools.evaluate import report as rep
from lerobot_lpaf.tools.evaluate import sweep as sw
from lerobot_lpaf.tools.evaluate.grid import APPEARANCE_DIMS, entry_value

# env_settings of the default configs, as the code from before the appearance fields computed them: the resume
# keys of every cell evaluated then.
OLD_PUSHT3D_SETTINGS = {
    "type": "pusht3d", "task": "PushT3D-v0", "fps": 10, "max_parallel_tasks": 1, "disable_env_checker": True,
    "server": None, "episode_length": 300, "image_size": 96, "render_size": 256, "camera_azimuth": 0.0,
    "camera_elevation": 55.0, "camera_distance": 0.9, "camera_fovy": 45.0, "wrist_fovy": 50.0,
    "wrist_enabled": True, "landmark": True, "camera_azimuth_range": None, "camera_elevation_range": None,
    "camera_distance_range": None, "camera_fovy_range": None,
}  # fmt: skip
OLD_BUTTONS3D_AZ45_SETTINGS = {
    **{k: v for k, v in OLD_PUSHT3D_SETTINGS.items() if k not in ("type", "task", "episode_length")},
    "type": "buttons3d", "task": "Buttons3D-v0", "episode_length": 60, "camera_azimuth": 45.0,
    "n_buttons": 3, "target_color": None,
}  # fmt: skip


def test_env_settings_of_the_default_appearance_are_those_of_before():
    assert sw.env_settings(PushT3DEnvConfig()) == OLD_PUSHT3D_SETTINGS
    assert (
        sw.env_settings(sw.with_viewpoint(Buttons3DEnvConfig(), sw.Viewpoint(45.0)))
        == OLD_BUTTONS3D_AZ45_SETTINGS
    )
    spec = parse_appearance_option(["light_intensity=0.5,n_distractors=0..2", "drift.light_intensity=0.01"])
    looks = sw.env_settings(with_appearance(PushT3DEnvConfig(), spec))
    assert {
        k: v for k, v in looks.items() if k not in ("appearance", "appearance_ranges", "light_drift")
    } == (OLD_PUSHT3D_SETTINGS)
    assert looks["appearance"]["light_intensity"] == 0.5 and looks["appearance_ranges"]["n_distractors"] == [
        0,
        2,
    ]
    assert looks["light_drift"]["light_intensity"] == 0.01
    ident = {"path": "/p", "weights_sha256": None}
    vp = sw.Viewpoint(0.0)
    assert sw.cell_key(ident, looks, vp, 5, 0) != sw.cell_key(ident, OLD_PUSHT3D_SETTINGS, vp, 5, 0)


def test_with_appearance_refuses_a_second_spelling():
    spec = parse_appearance_option(["light_intensity=0.5"])
    assert with_appearance(PushT3DEnvConfig(), parse_appearance_option([])) == PushT3DEnvConfig()
    assert with_appearance(PushT3DEnvConfig(), spec).appearance == Appearance(light_intensity=0.5)
    with pytest.raises(ValueError, match=r"--appearance and --env.appearance.\* .* both set the appearance"):
        with_appearance(PushT3DEnvConfig(appearance=Appearance(n_distractors=1)), spec)


def test_grid_crosses_camera_and_appearance_dimensions():
    values = {
        "azimuth_deg": [0.0, 45.0],
        "light_intensity": sw.parse_dimension_values("light_intensity", "0.5,1"),
        "n_distractors": sw.parse_dimension_values("n_distractors", "0,2"),
    }
    assert values["n_distractors"] == [0, 2] and all(isinstance(v, int) for v in values["n_distractors"])
    grid = sw.make_grid(values)
    assert len(grid) == 8 and [vp.azimuth_deg for vp in grid[:2]] == [0.0, 45.0]  # azimuth fastest
    assert grid[-1] == sw.Viewpoint(45.0, light_intensity=1.0, n_distractors=2)
    assert grid[-1].name == "az+45_li1_nd2"
    assert grid[-1].key_dict() == {
        "azimuth_deg": 45.0, "elevation_deg": None, "light_intensity": 1.0, "n_distractors": 2
    }  # fmt: skip
    assert sw.Viewpoint(30.0).key_dict() == {"azimuth_deg": 30.0, "elevation_deg": None}  # as before
    base = PushT3DEnvConfig(appearance=Appearance(table_rgb=(0.5, 0.5, 0.5)))
    cfg = sw.with_viewpoint(base, grid[-1])
    assert cfg.camera_azimuth == 45.0
    assert cfg.appearance == Appearance(table_rgb=(0.5, 0.5, 0.5), light_intensity=1.0, n_distractors=2)
    assert sw.appearance_of(cfg) == {
        "headlight_intensity": 1.0, "light_intensity": 1.0, "light_azimuth_deg": 0.0,
        "light_elevation_deg": 90.0, "n_distractors": 2,
    }  # fmt: skip
    # A dimension the env also draws per episode would be replaced by the draw: refused.
    ranged = PushT3DEnvConfig(appearance_ranges=AppearanceRanges(light_intensity=(0.3, 1.2)))
    with pytest.raises(ValueError, match="--light-intensities: light_intensity is also drawn per episode"):
        sw.with_viewpoint(ranged, grid[-1])
    assert sw.with_viewpoint(ranged, sw.Viewpoint(0.0, n_distractors=1)).appearance.n_distractors == 1


@pytest.mark.parametrize(
    ("dim", "text", "message"),
    [
        ("light_intensity", "0.5,4", "--light-intensities must be in [0, 3] (a factor of the default light; 0 = off), found 4"),
        ("headlight_intensity", "-1", "--headlight-intensities must be in [0, 3]"),
        ("light_elevation_deg", "0,45", "--light-elevations must be in (0, 90] degrees"),
        ("light_azimuth_deg", "400", "--light-azimuths must be in [-360, 360] degrees, found 400"),
        ("n_distractors", "0,1.5", "--distractor-counts: expected integers (numbers of distractor objects), found 1.5"),
        ("n_distractors", "0,9", "--distractor-counts must be in [0, 8] (distractor objects), found 9"),
        ("n_distractors", "0,x", "--distractor-counts: expected a comma list of numbers"),
    ],
)  # fmt: skip
def test_bad_dimension_values(dim, text, message):
    with pytest.raises(ValueError) as err:
        sw.parse_dimension_values(dim, text)
    assert message in str(err.value)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--appearance", "light_intensity=5"], "--appearance light_intensity must be in [0, 3]"),
        (
            ["--appearance", "n_distractors=0..12"],
            "--appearance n_distractors (upper bound) must be in [0, 8]",
        ),
        (["--appearance", "light=1"], "--appearance: unknown or malformed 'light=1'"),
        (["--distractor-counts=9"], "--distractor-counts must be in [0, 8]"),
        (
            ["--appearance", "light_intensity=0.3..1", "--light-intensities=0.5,1"],
            "--light-intensities: light_intensity is also drawn per episode",
        ),
        (
            ["--appearance", "light_intensity=0.5", "--env.appearance.n_distractors=2"],
            "--appearance and --env.appearance.* / --env.appearance_ranges.* / --env.light_drift.* both set",
        ),
    ],
)
def test_cli_errors_exit_2_naming_the_option(tmp_path, capsys, extra, message):
    argv = ["--policy.path=x", "--env.type=pusht3d", f"--output-dir={tmp_path / 'o'}", "--azimuths=0", *extra]
    with pytest.raises(SystemExit) as exc:
        sw.run_sweep(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_help_documents_the_options(capsys):
    from lerobot_lpaf.tools.evaluate import sweep

    with pytest.raises(SystemExit) as exited:  # in-process: the worker has imported lerobot already
        sweep.main(["--help"])
    assert exited.value.code == 0
    stdout = capsys.readouterr().out
    for opt in (
        "--appearance SPEC",
        "--headlight-intensities",
        "--light-intensities",
        "--light-azimuths",
        "--light-elevations",
        "--distractor-counts",
    ):
        assert opt in stdout, opt


def _entry(label, az, light, ok, distractors=0, env=None):
    per_episode = [
        {"success": s, "max_reward": float(s), "sum_reward": 1.0, "seed": i} for i, s in enumerate(ok)
    ]
    looks = {**sw.appearance_of(PushT3DEnvConfig()), "light_intensity": light, "n_distractors": distractors}
    return sw.make_entry(
        key=f"{label}{az}{light}{distractors}",
        label=label,
        policy_id={"path": label, "weights_sha256": None},
        policy_type="act",
        env=env or {"type": "pusht3d"},
        vp=sw.Viewpoint(az, light_intensity=light, n_distractors=distractors),
        effective_elevation=55.0,
        seed=0,
        per_episode=per_episode,
        eval_s=0.0,
        video_paths=[],
        pose={"distance_m": 0.9, "fovy_deg": 45.0, "target_offset_m": [0.0, 0.0], "roll_deg": 0.0},
        appearance=looks,
    )


def test_reports_over_appearance_dimensions(tmp_path: Path):
    entries = [
        _entry(label, az, light, [light > 0.6, az == 0, True, False], distractors=d)
        for label in ("A", "B")
        for d in (0, 3)
        for light in (0.4, 1.0)
        for az in (0.0, 45.0)
    ]
    written = sw.write_reports(entries, tmp_path, "t")
    assert "success_vs_light_intensity.png" in written and "success_vs_n_distractors.png" in written
    for name in ("success_vs_light_intensity.png", "success_vs_n_distractors.png", "success_vs_azimuth.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    head = (tmp_path / "table.md").read_text().splitlines()[2]
    assert head.startswith("| policy | light intensity | distractor objects | \\|azimuth\\| bin |"), head
    assert "| A | 0.4 | 3 | [0, 30] | 1 | 2 / 4 |" in (tmp_path / "table.md").read_text()
    with open(tmp_path / "results.csv") as f:
        rows = list(csv.DictReader(f))
    for dim in (
        "headlight_intensity",
        "light_intensity",
        "light_azimuth_deg",
        "light_elevation_deg",
        "n_distractors",
    ):
        assert dim in rows[0]
    assert (rows[-1]["light_intensity"], rows[-1]["n_distractors"], rows[-1]["light_elevation_deg"]) == (
        "1.0",
        "3",
        "90.0",
    )
    # An entry from before the appearance dimensions: today's scene, or the appearance of its env settings.
    old = {k: v for k, v in entries[0].items() if k not in APPEARANCE_DIMS}
    assert entry_value(old, "light_intensity") == 1.0 and entry_value(old, "n_distractors") == 0
    dim = {**old, "env": {"type": "pusht3d", "appearance": Appearance(light_intensity=0.6).as_dict()}}
    assert entry_value(dim, "light_intensity") == 0.6
    rep.write_csv([old], tmp_path / "old.csv")
    with open(tmp_path / "old.csv") as f:
        assert next(csv.DictReader(f))["light_intensity"] == "1.0"
    assert "light intensity" not in sw.markdown_table([old, entries[3]], "t").splitlines()[2]


# ----------------------------------------------------------------------------------------------------------
# End to end: a tiny real checkpoint through lerobot-eval's rollout code
# ----------------------------------------------------------------------------------------------------------

IMAGE, STEPS = 32, 6


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    from test_sweep import make_tiny_lpaf_checkpoint

    return make_tiny_lpaf_checkpoint(tmp_path_factory.mktemp("ckpt") / "pretrained_model", IMAGE)


@pytest.fixture
def rollouts(monkeypatch):
    """The start seed and episodes of every eval_policy call (one per evaluated cell)."""
    from lerobot.scripts import lerobot_eval

    calls: list[tuple[int, int]] = []
    real = lerobot_eval.eval_policy

    def counting(*args, **kwargs):
        calls.append((kwargs["start_seed"], kwargs["n_episodes"]))
        return real(*args, **kwargs)

    monkeypatch.setattr(lerobot_eval, "eval_policy", counting)
    return calls


def _argv(ckpt: Path, out: Path, *extra: str) -> list[str]:
    return [
        f"--policy.path={ckpt}", "--env.type=buttons3d", "--n-episodes=1", "--seed=5", f"--output-dir={out}",
        f"--env.episode_length={STEPS}", f"--env.image_size={IMAGE}", "--policy.device=cpu", *extra,
    ]  # fmt: skip


@pytest.mark.slow
def test_grid_crosses_the_camera_with_the_light_and_resumes(checkpoint: Path, tmp_path: Path, rollouts):
    out = tmp_path / "sweep"
    argv = _argv(
        checkpoint, out, "--azimuths=0,45", "--light-intensities=0.5,1", "--appearance", "n_distractors=2"
    )
    entries = sw.run_sweep(argv)
    assert len(rollouts) == 4
    assert [(e["azimuth_deg"], e["light_intensity"]) for e in entries] == [
        (0.0, 0.5), (45.0, 0.5), (0.0, 1.0), (45.0, 1.0)
    ]  # fmt: skip
    for e in entries:
        assert e["n_distractors"] == 2 and e["env"]["appearance"]["n_distractors"] == 2
        assert e["env"]["appearance"]["light_intensity"] == e["light_intensity"]
        assert "appearances" not in e  # a fixed appearance: nothing drawn per episode
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["light_intensity"], r["n_distractors"]) for r in rows] == [("0.5", "2")] * 2 + [
        ("1.0", "2")
    ] * 2
    assert (out / "success_vs_light_intensity.png").is_file()
    assert "n_distractors=2" in (out / "table.md").read_text().splitlines()[0]
    # Same command: nothing to do. Another appearance: other cells, not the stored ones.
    rollouts.clear()
    assert sw.run_sweep(argv) == entries and rollouts == []
    sw.run_sweep(_argv(checkpoint, out, "--azimuths=0", "--light-intensities=0.5"))
    assert len(rollouts) == 1
    assert len(json.loads((out / sw.RESULTS_JSON).read_text())["entries"]) == 5


@pytest.mark.slow
def test_remounts_with_a_random_appearance_are_the_same_for_every_policy(
    checkpoint: Path, tmp_path: Path, rollouts
):
    """Appearance with remounts: each episode a camera pose and an appearance drawn from its seed, the same for
    both policies, those the env itself was in; stored per episode; another appearance is other chunks."""
    twin = tmp_path / "twin"
    shutil.copytree(checkpoint, twin)
    out = tmp_path / "sweep"
    looks = "light_intensity=0.3..1.2,light_azimuth_deg=-90..90,light_elevation_deg=40..90,n_distractors=0..3"
    argv = [
        f"--policy.path={checkpoint},{twin}", "--labels=a,b", *_argv(checkpoint, out)[1:], "--remount.n=2",
        "--remount.azimuth=-90,90", "--remount.chunk=2", "--appearance", looks,
    ]  # fmt: skip
    entries = sw.run_sweep(argv)
    assert rollouts == [(5, 2), (5, 2)] and not (out / sw.RESULTS_JSON).exists()
    a, b = entries
    assert a["appearances"] == b["appearances"] and a["poses"] == b["poses"]
    assert [x["seed"] for x in a["appearances"]] == [5, 6]
    assert a["env"]["appearance_ranges"]["n_distractors"] == [0, 3]
    from lerobot_lpaf.envs.buttons3d import Buttons3DEnv

    cfg = sw.make_base_env_config("buttons3d", [f"--env.episode_length={STEPS}", f"--env.image_size={IMAGE}"])
    spec = sw.RemountSpec(n=2, azimuth_deg=(-90.0, 90.0), chunk=2)
    cfg = sw.remount_env_config(with_appearance(cfg, parse_appearance_option([looks])), spec)
    env = Buttons3DEnv(**cfg.gym_kwargs)
    try:
        for pose, drawn in zip(a["poses"], a["appearances"], strict=True):
            env.reset(seed=pose["seed"])
            assert env.appearance.as_dict() == {k: v for k, v in drawn.items() if k != "seed"}
            assert env.camera_pose.as_dict() == {k: v for k, v in pose.items() if k != "seed"}
    finally:
        env.close()
    with open(out / "remount_episodes.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["light_intensity"]) for r in rows] == [
        x["light_intensity"] for x in (*a["appearances"], *b["appearances"])
    ]
    assert [int(r["n_distractors"]) for r in rows[:2]] == [x["n_distractors"] for x in a["appearances"]]
    rollouts.clear()
    sw.run_sweep(argv)
    assert rollouts == []
    sw.run_sweep([*argv[:-1], "light_intensity=0.3..1.2"])
    assert rollouts == [(5, 2), (5, 2)]


def test_an_env_without_the_appearance_axis_names_no_appearance_in_results():
    """Results of metaworld_mv (no appearance fields) leave the appearance cells blank instead of naming today's
    table scene; an entry of a table task, or one that records no env type (older stores), still gets it."""
    from lerobot_lpaf.tools.evaluate.grid import entry_value

    assert entry_value({"env_type": "metaworld_mv"}, "light_intensity") is None
    assert entry_value({"env_type": "buttons3d"}, "light_intensity") == 1.0
    assert entry_value({}, "n_distractors") == 0.0

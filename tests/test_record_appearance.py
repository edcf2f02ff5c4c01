"""lpaf-record --appearance: the option's parsing and errors, what reaches the env, what the recording log holds,
and --append against datasets recorded with another appearance or before the option existed."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lerobot_lpaf.envs.appearance import Appearance, AppearanceRanges, LightDrift
from lerobot_lpaf.multiview.camera_meta import read_episode_appearances
from lerobot_lpaf.tools.common.appearance import (
    DEFAULT_APPEARANCE_TEXT,
    format_appearance_spec,
    parse_appearance_option,
    spec_from_dict,
)
from lerobot_lpaf.tools.record import cli as rec
from lerobot_lpaf.tools.record.args import build_parser, settings_from_args
from lerobot_lpaf.tools.record.dataset import _env_config_dict, comparable_settings
from lerobot_lpaf.tools.record.settings import env_config_kwargs, make_env

IMAGE = 32
REPO = "lpaf_tests/record_appearance"
LABEL = "appearance (--appearance)"
RANGED = (
    "--appearance",
    "light_intensity=0.3..1.2,n_distractors=0..3",
    "--appearance",
    "drift.light_intensity=0.02",
)


def _argv(root: Path, n: int, *extra: str) -> list[str]:
    return [
        "--task=buttons3d", f"--repo-id={REPO}", f"--root={root}", f"--num-episodes={n}", f"--image-size={IMAGE}",
        "--aux-azimuths=", "--max-steps=6", "--keep-failed", *extra,
    ]  # fmt: skip


def _settings(*extra: str):
    return settings_from_args(build_parser().parse_args(["--task=buttons3d", "--repo-id=local/x", *extra]))


def test_the_spelling_round_trips():
    for text in (
        "",
        "light_intensity=0.5,table_rgb=0.8/0.2/0.2",
        "light_intensity=0.3..1.2,light_azimuth_deg=-90..90,n_distractors=0..3,drift.light_intensity=0.02",
        "wall_rgb=0.0/0.0/0.0..1.0/0.5/0.5,n_distractors=2,drift.kind=linear,drift.light_azimuth_deg=-1.0",
    ):
        spec = parse_appearance_option([text])
        assert parse_appearance_option([format_appearance_spec(spec)]) == spec
        assert spec_from_dict(json.loads(json.dumps(spec.as_dict()))) == spec
    spec = parse_appearance_option(
        ["n_distractors=0..3,light_intensity=0.3..1.2", "drift.light_intensity=0.02"]
    )
    assert (
        format_appearance_spec(spec)
        == "light_intensity=0.3..1.2,n_distractors=0..3,drift.light_intensity=0.02"
    )
    assert parse_appearance_option(None).is_default and spec_from_dict(None).is_default


def test_appearance_reaches_the_env_and_each_episode_draws_its_own():
    settings = _settings(*RANGED)
    assert settings.appearance.ranges == AppearanceRanges(light_intensity=(0.3, 1.2), n_distractors=(0, 3))
    kwargs = env_config_kwargs(settings)
    assert kwargs["appearance_ranges"] == settings.appearance.ranges
    assert kwargs["light_drift"] == LightDrift(light_intensity=0.02)
    # The default appearance sets none of the fields: the env config (and its log) is that of before the option.
    assert not {"appearance", "appearance_ranges", "light_drift"} & set(env_config_kwargs(_settings()))
    assert _settings().episode_appearance(3) is None
    assert (
        _settings("--appearance", "light_intensity=0.5").episode_appearance(3) is None
    )  # fixed: the settings
    env, cfg = make_env(settings)
    try:
        drawn = []
        for seed in (0, 1, 2):
            env.reset(seed=seed)
            assert env.unwrapped.appearance == settings.episode_appearance(seed)
            drawn.append(env.unwrapped.appearance)
        assert len({a.light_intensity for a in drawn}) == 3
        assert all(0.3 <= a.light_intensity <= 1.2 and 0 <= a.n_distractors <= 3 for a in drawn)
    finally:
        env.close()


def test_default_env_config_in_the_log_has_the_shape_of_before_the_appearance_fields():
    """The recording log's env_config of the default appearance: exactly what lpaf-record wrote before the
    appearance fields existed (the code before them gave this literal), so old datasets are compared as before."""
    from lerobot_lpaf.envs.configs import Buttons3DEnvConfig

    drift = "CameraDrift(kind='random_walk', azimuth=0.0, elevation=0.0, distance=0.0, fovy=0.0, roll=0.0, target_offset=0.0)"
    assert _env_config_dict(Buttons3DEnvConfig(image_size=32, camera_azimuth=0.0)) == {
        "type": "buttons3d", "task": "Buttons3D-v0", "fps": 10, "max_parallel_tasks": 1,
        "disable_env_checker": True, "server": None, "episode_length": 60, "image_size": 32, "render_size": 256,
        "camera_azimuth": 0.0, "camera_elevation": 55.0, "camera_distance": 0.9, "camera_fovy": 45.0,
        "camera_target_offset": [0.0, 0.0], "camera_roll": 0.0, "wrist_fovy": 50.0, "wrist_enabled": True,
        "landmark": True, "camera_azimuth_range": None, "camera_elevation_range": None,
        "camera_distance_range": None, "camera_fovy_range": None, "camera_target_offset_range": None,
        "camera_roll_range": None, "camera_drift": drift, "n_buttons": 3, "target_color": None,
    }  # fmt: skip
    changed = _env_config_dict(Buttons3DEnvConfig(appearance=Appearance(light_intensity=0.5)))
    assert changed["appearance"]["light_intensity"] == 0.5 and "appearance_ranges" not in changed
    # Compared through --appearance, not as an env setting of its own.
    assert not [
        k for k in comparable_settings({"settings": {}, "env_config": changed}) if k.startswith("env appear")
    ]


def test_comparable_settings_of_old_and_new_logs():
    old = {"settings": {"task": "buttons3d", "landmark": True}, "env_config": {}}
    assert comparable_settings(old)[LABEL] == DEFAULT_APPEARANCE_TEXT
    # A log of the code between the appearance fields and this option: its env_config holds their repr.
    between = {**old, "env_config": {"appearance": "Appearance(headlight_intensity=1.0, ...)"}}
    assert comparable_settings(between)[LABEL] == DEFAULT_APPEARANCE_TEXT
    assert not [k for k in comparable_settings(between) if k.startswith("env appear")]
    spec = parse_appearance_option(["light_intensity=0.5"])
    new = {"settings": {**old["settings"], "appearance": spec.as_dict()}, "env_config": {}}
    assert comparable_settings(new)[LABEL] == "light_intensity=0.5"


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("light_intensity=5", "--appearance light_intensity must be in [0, 3] (a factor of the default light; 0 = off), found 5"),
        ("n_distractors=0..12", "--appearance n_distractors (upper bound) must be in [0, 8] (distractor objects), found 12"),
        ("light_elevation_deg=0", "--appearance light_elevation_deg must be in (0, 90] degrees"),
        ("table_rgb=0.5/0.5", "--appearance table_rgb: expected a colour r/g/b"),
        ("brightness=1", "--appearance: unknown or malformed 'brightness=1'; expected KEY=VALUE"),
        ("drift.light_intensity=-1", "--appearance drift.light_intensity must be >= 0"),
    ],
)  # fmt: skip
def test_bad_appearance_is_refused_with_exit_code_2(tmp_path, capsys, spec, message):
    root = tmp_path / "ds"
    with pytest.raises(SystemExit) as exc:
        rec.main(_argv(root, 1, "--appearance", spec))
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not root.exists()


def test_help_documents_the_option(capsys):
    from lerobot_lpaf.tools.record import cli

    with pytest.raises(SystemExit) as exited:  # in-process: the worker has imported lerobot already
        cli.main(["--help"])
    stdout = capsys.readouterr().out
    assert exited.value.code == 0 and "--appearance SPEC" in stdout and "n_distractors" in stdout


def _first_frame(root: Path, episode: int) -> np.ndarray:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO, root=root)
    item = ds[int(ds.meta.episodes[episode]["dataset_from_index"])]
    return (item["observation.images.global"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)


@pytest.mark.slow
def test_recorded_appearance_is_logged_per_episode_and_compared_on_append(tmp_path, capsys):
    """Per-episode ranges and a drift: the log's settings hold the spec, each episode entry the appearance it
    started with (the env's own draw: the recorded first frame is the env's picture with it); --append goes on
    with the same option and is refused, listing the difference, without it or with another."""
    root = tmp_path / "ds"
    rec.record(_argv(root, 2, *RANGED))
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    spec = parse_appearance_option([RANGED[1], RANGED[3]])
    assert log["settings"]["appearance"] == spec.as_dict()
    assert log["env_config"]["appearance_ranges"]["light_intensity"] == [0.3, 1.2]
    drawn = read_episode_appearances(root)
    assert sorted(drawn) == [0, 1]
    settings = _settings(*RANGED, f"--image-size={IMAGE}", "--aux-azimuths=", "--max-steps=6")
    env, _ = make_env(settings)
    try:
        for episode, entry in enumerate(log["episodes"]):
            assert drawn[episode] == settings.episode_appearance(entry["seed"]).as_dict()
            obs, _ = env.reset(seed=entry["seed"])
            assert np.array_equal(_first_frame(root, episode), obs["pixels"]["global"])
    finally:
        env.close()

    for other, found in (
        ([], DEFAULT_APPEARANCE_TEXT),
        (["--appearance", "light_intensity=0.3..1.2"], "light_intensity=0.3..1.2"),
    ):
        with pytest.raises(SystemExit) as exc:
            rec.main([*_argv(root, 1, *other), "--append"])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        lines = [line.strip() for line in err.splitlines() if line.startswith("  - ")]
        assert lines == [
            f"- {LABEL}: expected {format_appearance_spec(spec)!r} (as recorded), found {found!r} (this command)"
        ], err
    assert rec.record([*_argv(root, 1, *RANGED), "--append"]).total_episodes == 3
    assert sorted(read_episode_appearances(root)) == [0, 1, 2]


@pytest.mark.slow
def test_append_to_a_dataset_recorded_before_the_option(tmp_path, capsys):
    """A log written before --appearance (no settings.appearance, no appearance fields in env_config) is today's
    scene: appending without the option goes on, with one is refused naming it."""
    root = tmp_path / "old"
    rec.record(_argv(root, 1))
    path = root / rec.RECORD_LOG_FILE
    log = json.loads(path.read_text())
    assert log["settings"]["appearance"] == {} and "appearance" not in log["episodes"][0]
    assert not {"appearance", "appearance_ranges", "light_drift"} & set(log["env_config"])
    del log["settings"]["appearance"]  # as the code before the option wrote it
    path.write_text(json.dumps(log, indent=2) + "\n")
    with pytest.raises(SystemExit) as exc:
        rec.main([*_argv(root, 1, "--appearance", "n_distractors=2"), "--append"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"{LABEL}: expected {DEFAULT_APPEARANCE_TEXT!r} (as recorded), found 'n_distractors=2'" in err
    assert rec.record([*_argv(root, 1), "--append"]).total_episodes == 2
    assert read_episode_appearances(root) == {}

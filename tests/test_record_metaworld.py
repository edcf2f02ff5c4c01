"""lpaf-record --task=metaworld_mv: MetaWorld's scripted experts recorded into a real LeRobotDataset on disk (a
reference, two auxiliary and the wrist view, 4-dim state and action, the task's instruction, the camera
metadata), appending checked like the table tasks', and the options MetaWorld does not take refused.

The recordings need metaworld (the '.[metaworld]' extra, in '.[dev]') and are skipped without it; the refusals
do not build an env. Tiny recordings: 2 episodes of 30 steps at 32 px (one core, about a minute)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from lerobot_lpaf.envs.metaworld.tasks import task_instructions
from lerobot_lpaf.multiview.camera_meta import read_camera_meta
from lerobot_lpaf.tools.record import cli as rec

needs_metaworld = pytest.mark.skipif(
    importlib.util.find_spec("metaworld") is None,
    reason="metaworld is not installed (pip install -e '.[metaworld]')",
)

IMAGE = 32
STEPS = 30
REPO = "lpaf_tests/record_metaworld"
TASK = "reach-v3"
AUX = {"observation.images.global_m45": -45.0, "observation.images.global_p45": 45.0}
STREAMS = {
    "observation.images.global": ("reference", 0.0),
    **{key: ("auxiliary", az) for key, az in AUX.items()},
    "observation.images.wrist": ("wrist", None),
}


def _argv(root: Path, n: int, *extra: str) -> list[str]:
    return [
        "--task=metaworld_mv",
        f"--metaworld-task={TASK}",
        f"--repo-id={REPO}",
        f"--root={root}",
        f"--num-episodes={n}",
        f"--image-size={IMAGE}",
        "--aux-azimuths=-45,45",
        f"--max-steps={STEPS}",
        "--keep-failed",  # 30 steps are too few for some seeds: every episode is kept, whatever its outcome
        "--seed=7",
        *extra,
    ]


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> tuple[Path, rec.RecordSummary]:
    root = tmp_path_factory.mktemp("rec_mw") / "reach"
    return root, rec.record(_argv(root, 2))


@needs_metaworld
def test_recorded_dataset_loads_with_every_view_4dim_state_action_and_the_instruction(recorded):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root, summary = recorded
    assert (summary.saved, summary.total_episodes, summary.interrupted) == (2, 2, False)
    ds = LeRobotDataset(REPO, root=root)
    assert ds.num_episodes == 2 and ds.num_frames == summary.frames
    assert all(ep["length"] <= STEPS for ep in ds.meta.episodes)
    assert ds.fps == 80  # MetaWorld's control rate, not the table tasks' 10 Hz
    assert sorted(ds.meta.camera_keys) == sorted(STREAMS)
    for key in STREAMS:
        assert tuple(ds.features[key]["shape"]) == (IMAGE, IMAGE, 3)
    assert ds.features["observation.state"]["shape"] == (4,)
    assert ds.features["observation.state"]["names"] == ["hand_x", "hand_y", "hand_z", "gripper_opening"]
    assert ds.features["action"]["shape"] == (4,)
    assert ds.features["action"]["names"] == ["hand_dx", "hand_dy", "hand_dz", "gripper_effort"]
    instruction = task_instructions()[TASK]
    assert list(ds.meta.tasks.index) == [instruction]
    item = ds[0]
    assert item["task"] == instruction
    assert item["observation.state"].shape == (4,) and item["action"].shape == (4,)
    # The views of one instant are different pictures; the hand moves over the episode.
    views = [item[key] for key in STREAMS]
    for i, a in enumerate(views):
        for b in views[i + 1 :]:
            assert (a - b).abs().mean() > 0.01
    last = ds[ds.meta.episodes[0]["length"] - 1]
    assert (last["observation.state"][:3] - item["observation.state"][:3]).norm() > 0.01

    # The camera metadata: the reference and auxiliary poses at metaworld_mv's defaults, the wrist's fovy the env's.
    meta = read_camera_meta(root)
    assert {k: (m.role, m.azimuth_deg) for k, m in meta.items()} == STREAMS
    for key, m in meta.items():
        if m.role != "wrist":
            assert (m.elevation_deg, m.distance_m, m.fovy_deg) == (40.0, 0.9, 45.0), key
    assert meta["observation.images.wrist"].fovy_deg == pytest.approx(90.0)  # MetaWorld's gripperPOV

    # The recording log names the MetaWorld task; the table tasks' scene options are not set.
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    assert log["settings"]["metaworld_task"] == TASK and log["env_config"]["task"] == TASK
    assert log["settings"]["landmark"] is None and "landmark" not in log["env_config"]
    assert [e["seed"] for e in log["episodes"]] == [7, 8]


@needs_metaworld
def test_recorded_frames_are_the_envs_observations_and_views(recorded):
    """Frame 0 of the first episode is what the env shows after reset(seed=7): the reference and wrist images,
    the state, the expert's first action, and each auxiliary view rendered at its pose (render_global_views)."""
    import gymnasium as gym
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_lpaf.envs import METAWORLD_MV_ID
    from lerobot_lpaf.envs.camera import CameraPose
    from lerobot_lpaf.envs.experts import make_expert

    root, _ = recorded
    item = LeRobotDataset(REPO, root=root)[0]
    env = gym.make(METAWORLD_MV_ID, task=TASK, image_size=IMAGE, episode_length=STEPS)
    try:
        obs, _ = env.reset(seed=7)
        expert = make_expert(env)
        expert.reset(env)
        action = expert.act(env)
        views = env.unwrapped.render_global_views(
            {k: CameraPose(az, 40.0, 0.9, 45.0) for k, az in AUX.items()}
        )
    finally:
        env.close()
    expected = {
        "observation.images.global": obs["pixels"]["global"],
        "observation.images.wrist": obs["pixels"]["wrist"],
        **views,
    }
    for key, image in expected.items():  # PNG storage is lossless: the same pixels
        stored = (item[key].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        np.testing.assert_array_equal(stored, image, err_msg=key)
    np.testing.assert_allclose(item["observation.state"].numpy(), obs["agent_pos"], atol=1e-6)
    np.testing.assert_allclose(item["action"].numpy(), action, atol=1e-6)


@needs_metaworld
@pytest.mark.parametrize(
    ("extra", "difference"),
    [
        (
            ["--metaworld-task=push-v3"],
            "MetaWorld task (--metaworld-task): expected 'reach-v3' (as recorded), found 'push-v3' (this command)",
        ),
        (["--max-steps=20"], "episode length in steps (--max-steps): expected 30 (as recorded), found 20"),
        (["--task=buttons3d"], "task (--task): expected 'metaworld_mv' (as recorded)"),
    ],
    ids=["metaworld_task", "max_steps", "table_task"],
)
def test_append_with_another_task_or_option_is_refused(recorded, capsys, extra, difference):
    """--append lists the difference (expected vs found) and what to do, and changes no file."""
    root, _ = recorded
    argv = _argv(root, 1, "--append")
    if "--task=buttons3d" in extra:  # a table task: none of metaworld_mv's own options
        argv = [a for a in argv if not a.startswith(("--task=", "--metaworld-task=", "--max-steps"))]
        argv += ["--task=buttons3d", f"--max-steps={STEPS}"]
    else:
        argv += extra
    before = _tree(root)
    with pytest.raises(SystemExit) as exc:
        rec.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "does not match this recording" in err
    assert any(line.strip().startswith("- " + difference) for line in err.splitlines()), err
    assert "Run the command with the flags the dataset was recorded with" in err
    assert _tree(root) == before


@needs_metaworld
def test_append_with_the_same_settings_goes_on(recorded, tmp_path):
    import shutil

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "reach"
    shutil.copytree(recorded[0], root)
    summary = rec.record([a for a in _argv(root, 1, "--append") if a != "--seed=7"])
    assert summary.appended and summary.total_episodes == 3
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    assert [e["seed"] for e in log["episodes"]] == [7, 8, 9]  # the seed after the dataset's last one
    assert LeRobotDataset(REPO, root=root).num_episodes == 3


@needs_metaworld
def test_several_tasks_joined_by_plus_record_one_dataset_cycling_with_the_seed(tmp_path):
    """``--metaworld-task=reach-v3+push-v3``: one dataset whose attempt seed s runs task s % 2 (seed 7 push,
    8 reach), each episode with its task's instruction; --append goes on with the next seed's task, and appending
    with the tasks in another order is refused."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "two"
    argv = [
        a if not a.startswith("--metaworld-task=") else "--metaworld-task=reach-v3+push-v3"
        for a in _argv(root, 2)
    ]
    rec.record(argv)
    rec.record(
        [*[a for a in argv if a not in ("--seed=7", "--num-episodes=2")], "--num-episodes=1", "--append"]
    )
    ds = LeRobotDataset(REPO, root=root)
    instructions = task_instructions()
    tasks = [ds[int(ds.meta.episodes["dataset_from_index"][i])]["task"] for i in range(ds.num_episodes)]
    assert tasks == [instructions["push-v3"], instructions["reach-v3"], instructions["push-v3"]]
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    assert [e["seed"] for e in log["episodes"]] == [7, 8, 9]
    assert log["settings"]["metaworld_task"] == "reach-v3+push-v3"
    with pytest.raises(SystemExit):
        rec.main(
            [
                *[a.replace("reach-v3+push-v3", "push-v3+reach-v3") for a in argv if a != "--seed=7"],
                "--append",
            ]
        )


@pytest.mark.parametrize(
    ("extra", "option"),
    [
        (["--landmark"], "--landmark / --no-landmark"),
        (["--no-landmark"], "--landmark / --no-landmark"),
        (["--target-color=red"], "--target-color"),
        (["--wrist-fovy=60"], "--wrist-fovy"),
        (["--appearance=light_intensity=0.5"], "--appearance"),
    ],
)
def test_options_metaworld_does_not_take_are_refused(tmp_path, capsys, extra, option):
    """A table task's option with --task=metaworld_mv: refused naming the option, the task, the tasks that take
    it and what to do; nothing is written."""
    root = tmp_path / "ds"
    with pytest.raises(SystemExit) as exc:
        rec.record([*_argv(root, 1), *extra])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"{option}: --task=metaworld_mv does not take it" in err, err
    assert "which metaworld_mv's config does not have; the tasks that take it: " in err, err
    assert "buttons3d" in err and f"leave {option} out for --task=metaworld_mv" in err, err
    assert not root.exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["--task=pusht3d", "--metaworld-task=push-v3"],
            "--metaworld-task: --task=pusht3d does not take it (it names a MetaWorld task; a table task's env type "
            "is its task; the tasks that take it: metaworld_mv); leave --metaworld-task out for --task=pusht3d",
        ),
        (
            ["--task=metaworld_mv", "--metaworld-task=push-v2"],
            "--metaworld-task must be a MetaWorld v3 task such as push-v3",
        ),
        (
            ["--task=metaworld_mv", "--max-steps=600"],
            "--task=metaworld_mv: the env config refuses this command's settings (set by --max-steps): "
            "--env.episode_length must be an int in [1, 500], found 600",
        ),
    ],
    ids=["metaworld_task_for_a_table_task", "unknown_metaworld_task", "too_many_steps"],
)
def test_bad_metaworld_arguments(tmp_path, capsys, argv, message):
    root = tmp_path / "ds"
    with pytest.raises(SystemExit) as exc:
        rec.record([*argv, f"--repo-id={REPO}", f"--root={root}", f"--image-size={IMAGE}"])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not root.exists()


def test_metaworld_settings_reach_the_env_config():
    """--metaworld-task sets the config's task (default: push-v3, the config's); no landmark, wrist fovy or
    appearance field is passed to metaworld_mv's config."""
    from lerobot_lpaf.tools.record.args import build_parser, settings_from_args
    from lerobot_lpaf.tools.record.settings import env_config_kwargs, make_env_config

    def settings(*extra: str):
        return settings_from_args(
            build_parser().parse_args(["--repo-id=local/x", "--task=metaworld_mv", *extra])
        )

    door = settings("--metaworld-task=door-open-v3", "--max-steps=40", "--elevation=50")
    assert door.metaworld_task == "door-open-v3" and door.landmark is None
    kwargs = env_config_kwargs(door)
    assert kwargs["task"] == "door-open-v3" and kwargs["episode_length"] == 40
    assert not {"landmark", "wrist_fovy", "target_color", "appearance"} & set(kwargs)
    cfg = make_env_config(door)
    assert (cfg.type, cfg.task, cfg.camera_elevation, cfg.fps) == ("metaworld_mv", "door-open-v3", 50.0, 80)
    assert settings().metaworld_task == "push-v3"
    # The table tasks keep their landmark default and take no MetaWorld task.
    table = settings_from_args(build_parser().parse_args(["--repo-id=local/x", "--task=pusht3d"]))
    assert table.landmark is True and table.metaworld_task is None
    assert "task" not in env_config_kwargs(table)

"""lpaf-record: real expert episodes of both tasks into real LeRobotDatasets on disk (tiny images), appending,
interruption by signals, bad arguments, and the dataset's use by lerobot-dataset-viz / delta_timestamps."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import DRAWN_CAMERA, POSES_ARGV, REPO_ID, record_poses_dataset

from lerobot_lpaf.multiview.camera_meta import CameraStreamMeta, read_camera_meta, read_episode_camera_poses
from lerobot_lpaf.tools.record import cli as rec

IMAGE = 32
REPO = "lpaf_tests/record"
TABLE_FPS = 10  # the table tasks' control rate, the fps of their recordings
# The reference camera's pose by default, the base of every --aux-camera.
REFERENCE_POSE = {"azimuth_deg": 0.0, "elevation_deg": 55.0, "distance_m": 0.9, "fovy_deg": 45.0}


def _load(root: Path, **kwargs):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(REPO, root=root, **kwargs)


def _argv(root: Path, task: str, n: int, *extra: str) -> list[str]:
    return [
        f"--task={task}",
        f"--repo-id={REPO}",
        f"--root={root}",
        f"--num-episodes={n}",
        f"--image-size={IMAGE}",
        *extra,
    ]


def test_aux_stream_names():
    assert rec.aux_stream_key(45) == "observation.images.global_p45"
    assert rec.aux_stream_key(-90.0) == "observation.images.global_m90"
    assert rec.aux_stream_key(22.5) == "observation.images.global_p22_5"
    assert rec.aux_stream_key(-7.25) == "observation.images.global_m7_25"
    assert rec.parse_azimuths("") == []
    assert rec.parse_azimuths("-90, -45,45,90") == [-90.0, -45.0, 45.0, 90.0]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> dict[str, tuple[Path, rec.RecordSummary]]:
    """One small dataset per task: pusht3d with 2 episodes, the default aux cameras and a non-default
    elevation; buttons3d with 3 episodes, two aux cameras, no wrist camera, reference at 10 deg."""
    base = tmp_path_factory.mktemp("rec")
    out = {}
    root = base / "pusht3d"
    out["pusht3d"] = (root, rec.record(_argv(root, "pusht3d", 2, "--elevation=50", "--seed=3")))
    root = base / "buttons3d"
    out["buttons3d"] = (
        root,
        rec.record(
            _argv(root, "buttons3d", 3, "--aux-azimuths=-30,60", "--reference-azimuth=10", "--no-wrist")
        ),
    )
    return out


EXPECTED_STREAMS = {
    "pusht3d": {
        "observation.images.global": ("reference", 0.0),
        "observation.images.global_m90": ("auxiliary", -90.0),
        "observation.images.global_m45": ("auxiliary", -45.0),
        "observation.images.global_p45": ("auxiliary", 45.0),
        "observation.images.global_p90": ("auxiliary", 90.0),
        "observation.images.wrist": ("wrist", None),
    },
    "buttons3d": {
        "observation.images.global": ("reference", 10.0),
        "observation.images.global_m30": ("auxiliary", -30.0),
        "observation.images.global_p60": ("auxiliary", 60.0),
    },
}


@pytest.mark.parametrize("task", ["pusht3d", "buttons3d"])
def test_recorded_dataset(recorded, task):
    root, summary = recorded[task]
    n = 2 if task == "pusht3d" else 3
    assert (summary.saved, summary.total_episodes, summary.interrupted) == (n, n, False)
    ds = _load(root)
    assert ds.num_episodes == n and ds.num_frames == summary.frames and ds.fps == TABLE_FPS
    expected = EXPECTED_STREAMS[task]
    assert sorted(ds.meta.camera_keys) == sorted(expected)
    assert ds.meta.video_keys == []  # image storage by default
    for key in expected:
        assert tuple(ds.features[key]["shape"]) == (IMAGE, IMAGE, 3)
    assert tuple(ds.features["observation.state"]["shape"]) == (2,)
    assert tuple(ds.features["action"]["shape"]) == (2,)

    # Camera metadata matches the arguments.
    meta = read_camera_meta(root)
    assert {k: (m.role, m.azimuth_deg) for k, m in meta.items()} == expected
    for m in meta.values():
        if m.role != "wrist":
            assert m.elevation_deg == (50.0 if task == "pusht3d" else 55.0)
            assert m.distance_m == pytest.approx(0.9) and m.fovy_deg == pytest.approx(45.0)
        else:
            assert m.fovy_deg is not None and m.fovy_deg > 0

    # Each frame: views of the same instant differ from one another; the scene moves over time.
    item, later = ds[3], ds[min(25, ds.meta.episodes[0]["length"] - 1)]
    globals_ = [k for k in expected if k != "observation.images.wrist"]
    for i, a in enumerate(globals_):
        assert item[a].shape == (3, IMAGE, IMAGE) and item[a].dtype == torch.float32
        for b in globals_[i + 1 :]:
            assert (item[a] - item[b]).abs().mean() > 1e-3, f"{a} and {b} are the same image"
    assert not torch.equal(item["observation.state"], later["observation.state"])
    assert not torch.equal(item["observation.images.global"], later["observation.images.global"])
    assert ("observation.images.wrist" in item) == (task == "pusht3d")

    # Task string, actions and states in the workspace, actions lead the state.
    assert isinstance(item["task"], str) and len(item["task"]) > 5
    states = torch.stack([ds[i]["observation.state"] for i in range(ds.num_frames)])
    actions = torch.stack([ds[i]["action"] for i in range(ds.num_frames)])
    assert torch.isfinite(actions).all() and (actions >= 0).all() and (actions <= 512).all()
    assert (states >= 0).all() and (states <= 512).all()
    assert states.std(0).min() > 1.0  # the pusher moves
    ep_len = ds.meta.episodes[0]["length"]
    # The pusher servoes towards its target: state t+1 is closer to action t than state t was (on average).
    d_now = (actions[: ep_len - 1] - states[: ep_len - 1]).norm(dim=1)
    d_next = (actions[: ep_len - 1] - states[1:ep_len]).norm(dim=1)
    assert d_next.mean() < d_now.mean()

    # Provenance log: seeds and lengths of the saved episodes.
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    first = 3 if task == "pusht3d" else 0
    assert [e["seed"] for e in log["episodes"]][0] == first
    assert [e["length"] for e in log["episodes"]] == [ds.meta.episodes[i]["length"] for i in range(n)]
    assert all(e["success"] for e in log["episodes"])


def test_action_chunks_with_delta_timestamps(recorded):
    root, _ = recorded["pusht3d"]
    plain = _load(root)
    ds = _load(root, delta_timestamps={"action": [i / TABLE_FPS for i in range(6)]})
    last = plain.meta.episodes[0]["length"] - 1
    chunk = ds[0]["action"]
    assert chunk.shape == (6, 2)
    for i in range(6):
        assert torch.equal(chunk[i], plain[i]["action"])
    end = ds[last]  # the chunk of an episode's last frame is padded, not taken from the next episode
    assert end["action_is_pad"].tolist() == [False] + [True] * 5


def test_lerobot_dataset_viz(recorded, tmp_path):
    """lerobot-dataset-viz's loading path (its LeRobotDataset call and DataLoader) on one episode; the full
    CLI with ``--save 1`` (no display) when its optional dependency rerun-sdk is installed."""
    root, _ = recorded["pusht3d"]
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO, episodes=[1], root=root, tolerance_s=1e-4)
    batches = list(torch.utils.data.DataLoader(ds, batch_size=32, num_workers=0))
    assert sum(len(b["index"]) for b in batches) == ds.meta.episodes[1]["length"]
    assert all((b["episode_index"] == 1).all() for b in batches)
    try:
        import rerun  # noqa: F401
    except ImportError:
        pytest.skip("rerun-sdk (lerobot[viz]) not installed: the .rrd export was not run")
    r = subprocess.run(
        [str(Path(sys.executable).parent / "lerobot-dataset-viz"), f"--repo-id={REPO}", f"--root={root}",
         "--episode-index=1", "--save=1", f"--output-dir={tmp_path}", "--num-workers=0"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert any(p.suffix == ".rrd" and p.stat().st_size > 0 for p in tmp_path.iterdir())


def _episode_rows(root: Path, episode: int) -> tuple[np.ndarray, np.ndarray]:
    ds = _load(root, episodes=[episode])
    return (
        np.stack([ds[i]["observation.state"].numpy() for i in range(len(ds))]),
        np.stack([ds[i]["observation.images.global"].numpy() for i in range(len(ds))]),
    )


def test_append_keeps_old_episodes(tmp_path, capsys):
    root = tmp_path / "ds"
    argv = _argv(root, "buttons3d", 2, "--aux-azimuths=45")
    rec.record(argv)
    before = _episode_rows(root, 1)

    with pytest.raises(SystemExit):  # refuses without --append, writes nothing
        rec.record(argv)
    assert "already holds a LeRobotDataset; pass --append" in capsys.readouterr().err
    assert _load(root).num_episodes == 2

    summary = rec.record([*argv, "--append"])
    assert summary.appended and summary.saved == 2 and summary.total_episodes == 4
    ds = _load(root)
    assert ds.num_episodes == 4
    after = _episode_rows(root, 1)
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    assert [e["seed"] for e in log["episodes"]] == [0, 1, 2, 3]  # seeds continue, no duplicated episode
    assert [e["episode_index"] for e in log["episodes"]] == [0, 1, 2, 3]

    # Appending with other streams is refused with what differs; the dataset is untouched.
    with pytest.raises(
        ValueError, match=r"(?s)does not match this recording.*--aux-azimuths\): expected \[45.0\]"
    ):
        rec.record(_argv(root, "buttons3d", 1, "--aux-azimuths=90", "--append"))
    with pytest.raises(ValueError, match="already recorded in this dataset"):
        rec.record([*argv, "--append", "--seed=1"])
    assert _load(root).num_episodes == 4


REF, HIGH, ORBIT = (f"observation.images.global{s}" for s in ("", "_high", "_orbit"))


def test_aux_cameras_at_any_pose(poses_root):
    """--aux-camera: a fixed pose (every parameter set) and one drawn per episode from ranges. The camera
    metadata records the fixed pose and the ranges, the recording log each episode's drawn pose, and every
    recorded frame is the env's picture from that pose."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_lpaf.envs.camera import CameraPose
    from lerobot_lpaf.tools.record.args import build_parser, settings_from_args
    from lerobot_lpaf.tools.record.settings import make_env

    meta = read_camera_meta(poses_root)
    assert sorted(meta) == sorted([REF, HIGH, ORBIT, "observation.images.wrist"])  # no --aux-azimuths stream
    assert meta[HIGH] == CameraStreamMeta("auxiliary", 30.0, 70.0, 1.0, 40.0, (0.03, -0.02), 5.0)
    assert not meta[HIGH].per_episode_pose
    assert meta[ORBIT] == CameraStreamMeta(
        "auxiliary",
        None,
        None,
        0.9,
        45.0,
        None,
        0.0,
        per_episode_pose=True,
        ranges={
            "azimuth_deg": [-90.0, 90.0],
            "elevation_deg": [35.0, 75.0],
            "target_offset_m": [[-0.05, 0.05], [0.0, 0.0]],
        },
    )
    # The reference keeps the first format's fields only (older readers read it).
    assert set(json.loads((poses_root / "meta/lpaf_cameras.json").read_text())[REF]) == {
        "role", "azimuth_deg", "elevation_deg", "distance_m", "fovy_deg"
    }  # fmt: skip

    log = json.loads((poses_root / rec.RECORD_LOG_FILE).read_text())
    _assert_drawn_poses(log)
    poses = read_episode_camera_poses(poses_root)
    assert sorted(poses) == [0, 1, 2] and len({p[ORBIT]["azimuth_deg"] for p in poses.values()}) == 3
    # The offline error's probe streams are those that differ from the reference by their azimuth alone.
    from lerobot_lpaf.tools.evaluate.offline_error import global_streams_by_azimuth

    assert global_streams_by_azimuth(poses_root) == (REF, {0.0: REF})

    ds = LeRobotDataset(REPO_ID, root=poses_root)
    settings = settings_from_args(
        build_parser().parse_args(["--task=buttons3d", "--repo-id=x", "--image-size=48", *POSES_ARGV])
    )
    env, _ = make_env(settings)
    try:
        for episode in (0, 2):
            env.reset(seed=log["episodes"][episode]["seed"])
            pose = poses[episode][ORBIT]
            views = env.unwrapped.render_global_views(
                {
                    HIGH: CameraPose(30.0, 70.0, 1.0, 40.0, (0.03, -0.02), 5.0),
                    ORBIT: CameraPose(**{**pose, "target_offset_m": tuple(pose["target_offset_m"])}),
                }
            )
            item = ds[int(ds.meta.episodes[episode]["dataset_from_index"])]
            for key in (HIGH, ORBIT):
                stored = (item[key].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
                assert np.array_equal(stored, views[key]), (episode, key)
    finally:
        env.close()


def test_append_compares_the_aux_cameras(tmp_path, capsys):
    """--append with the same --aux-camera goes on (the new episode draws its own pose); with another pose or
    range it is refused, naming the option."""
    root = record_poses_dataset(tmp_path / "ds", 1)
    argv = [
        "--task=buttons3d", f"--repo-id={REPO_ID}", f"--root={root}", "--num-episodes=1", "--image-size=48",
        "--max-steps=6", "--keep-failed",
    ]  # fmt: skip
    for other in (
        [POSES_ARGV[0], POSES_ARGV[1], "--aux-camera=orbit:az=-90..90,el=35..70,offset=-0.05..0.05/0"],
        [POSES_ARGV[0], POSES_ARGV[2]],
    ):
        with pytest.raises(SystemExit):
            rec.main([*argv, *other, "--append"])
        err = capsys.readouterr().err
        assert "auxiliary cameras at poses (--aux-camera): expected {" in err, err
    assert rec.record([*argv, *POSES_ARGV, "--append"]).total_episodes == 2
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    _assert_drawn_poses(log)
    assert [e["seed"] for e in log["episodes"]] == [0, 1]


def test_failed_expert_episodes_are_dropped_or_kept(tmp_path):
    # 2 steps are too few for the expert to press a button: every episode fails.
    root = tmp_path / "drop"
    s = rec.record(_argv(root, "buttons3d", 2, "--aux-azimuths=", "--max-steps=2", "--max-attempts=3"))
    assert (s.saved, s.failed, s.attempted) == (0, 3, 3)
    assert not root.exists()  # no empty dataset is left behind
    root = tmp_path / "keep"
    s = rec.record(_argv(root, "buttons3d", 2, "--aux-azimuths=", "--max-steps=2", "--keep-failed"))
    assert (s.saved, s.failed) == (2, 0)
    ds = _load(root)
    assert ds.num_frames == 4 and ds.meta.camera_keys == [
        "observation.images.global",
        "observation.images.wrist",
    ]
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    assert [e["success"] for e in log["episodes"]] == [False, False]


@pytest.mark.parametrize(("task", "sig"), [("pusht3d", signal.SIGTERM), ("buttons3d", signal.SIGINT)])
def test_signal_mid_recording_keeps_finished_episodes(tmp_path, task, sig):
    """A signal during recording: exit code 130, the dataset loads and holds every finished episode."""
    root = tmp_path / "ds"
    cmd = [
        sys.executable,
        "-m",
        "lerobot_lpaf.tools.record.cli",
        *_argv(root, task, 500, "--aux-azimuths=-45,45"),
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ}
    )
    log_path = root / rec.RECORD_LOG_FILE
    deadline = time.monotonic() + 240
    n_before = 0
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if log_path.is_file():
                try:
                    n_before = len(json.loads(log_path.read_text())["episodes"])
                except (json.JSONDecodeError, KeyError):
                    n_before = 0
                if n_before >= 2:
                    break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        assert n_before >= 2, "the recorder did not finish 2 episodes in time"
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted" in out
    ds = _load(root)
    log = json.loads(log_path.read_text())
    assert ds.num_episodes == len(log["episodes"]) >= n_before
    assert ds.num_episodes < 500
    ds[len(ds) - 1]  # the last frame decodes
    assert ds.meta.episodes[ds.num_episodes - 1]["length"] == log["episodes"][-1]["length"]
    assert not list(root.glob("images/**/*.png")), "temporary images of the dropped episode were left"
    # The interrupted dataset can be appended to.
    s = rec.record(_argv(root, task, 1, "--aux-azimuths=-45,45", "--append"))
    assert _load(root).num_episodes == ds.num_episodes + 1 == s.total_episodes


def _recorder_cmd(*argv: str) -> list[str]:
    """The installed ``lpaf-record`` console script (``python -m`` where it is not installed)."""
    exe = Path(sys.executable).parent / "lpaf-record"
    return (
        [str(exe), *argv] if exe.is_file() else [sys.executable, "-m", "lerobot_lpaf.tools.record.cli", *argv]
    )


def test_sigkill_keeps_finished_episodes_and_append_goes_on(tmp_path, capsys):
    """SIGKILL (no handler can run) after 2 of 4 episodes were committed: the root loads with every committed
    episode, and the same command with --append repairs what the kill left and records its 4 episodes."""
    root = tmp_path / "ds"
    argv = _argv(root, "pusht3d", 4, "--aux-azimuths=45", f"--aux-camera={DRAWN_CAMERA}")
    proc = subprocess.Popen(_recorder_cmd(*argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    info = root / "meta" / "info.json"
    deadline = time.monotonic() + 240
    committed = 0
    try:
        while time.monotonic() < deadline and proc.poll() is None and committed < 2:
            if info.is_file():  # replaced by a rename, so always whole
                committed = json.loads(info.read_text())["total_episodes"]
            time.sleep(0.02)
        assert proc.poll() is None, (
            "the recorder ended before it was killed: " + proc.communicate()[1][-3000:]
        )
        assert committed >= 2, "the recorder did not commit 2 episodes in time"
        proc.kill()
        proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL

    ds = _load(root)
    kept = ds.num_episodes
    assert 2 <= committed <= kept < 4
    assert ds[len(ds) - 1]["episode_index"].item() == kept - 1  # the last kept frame decodes
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    assert len(log["episodes"]) in (kept, kept + 1)  # + 1: killed between publishing the log and info.json
    assert [e["length"] for e in log["episodes"][:kept]] == [
        ds.meta.episodes[i]["length"] for i in range(kept)
    ]
    _assert_drawn_poses(log)  # every kept episode has its camera's pose

    with pytest.raises(SystemExit):  # the same command without --append still refuses, and says why
        rec.record(argv)
    assert (
        "a recording into it was killed" in capsys.readouterr().err or not (root / ".lpaf_staging").exists()
    )
    r = subprocess.run(_recorder_cmd(*argv, "--append"), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    ds = _load(root)
    assert "saved 4 episodes" in r.stdout and f"holds {ds.num_episodes} episodes" in r.stdout
    assert ds.num_episodes - 4 in (kept, kept + 1)  # + 1: the repair finished a commit the kill interrupted
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    assert [e["episode_index"] for e in log["episodes"]] == list(range(ds.num_episodes))
    seeds = [e["seed"] for e in log["episodes"]]
    assert seeds == sorted(set(seeds))  # the appended episodes continue after the kept ones' seeds
    assert [e["length"] for e in log["episodes"]] == [
        ds.meta.episodes[i]["length"] for i in range(len(seeds))
    ]
    _assert_drawn_poses(log)
    assert not (root / ".lpaf_staging").exists()


def _assert_drawn_poses(log: dict) -> None:
    """Every episode of a recording log holds the pose its seed draws for the per-episode camera ``orbit``."""
    from lerobot_lpaf.tools.record.cameras import aux_camera_key, parse_aux_camera

    key, space = parse_aux_camera(DRAWN_CAMERA, REFERENCE_POSE)
    assert log["episodes"]
    for e in log["episodes"]:
        assert e["camera_poses"] == {key: space.draw(e["seed"], key).as_dict()}, e
    assert key == aux_camera_key("orbit")


@pytest.fixture(scope="module")
def buttons_root(tmp_path_factory) -> Path:
    """A buttons3d dataset of one episode, one aux camera, images, the default scene (with the landmark)."""
    root = tmp_path_factory.mktemp("append") / "buttons"
    rec.record(_argv(root, "buttons3d", 1, "--aux-azimuths=45"))
    return root


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    ("extra", "differences"),
    [
        (
            ["--task=pusht3d"],
            [
                "task (--task): expected 'buttons3d' (as recorded), found 'pusht3d' (this command)",
                "episode length in steps (--max-steps): expected 60 (as recorded), found 300 (this command)",
            ],
        ),
        (
            ["--no-landmark"],
            [
                "landmark (--landmark / --no-landmark): expected True (as recorded), found False (this command)"
            ],
        ),
        (
            [
                "--image-size=48",
                "--video",
                "--no-wrist",
                "--elevation=40",
                "--aux-azimuths=-45,45",
                "--keep-failed",
            ],
            [
                "image size (--image-size): expected [32, 32] (as recorded), found [48, 48] (this command)",
                "auxiliary camera azimuths (--aux-azimuths): expected [45.0] (as recorded), found [-45.0, 45.0]",
                "camera elevation (--elevation): expected 55.0 (as recorded), found 40.0 (this command)",
                "wrist camera (--no-wrist): expected True (as recorded), found False (this command)",
                "wrist camera field of view (--wrist-fovy): expected ",
                "storage (--images / --video): expected 'images' (as recorded), found 'video' (this command)",
                "only successful episodes (--only-successful / --keep-failed): expected True (as recorded), found",
            ],
        ),
    ],
    ids=["pusht3d_into_buttons3d", "landmark", "six_settings"],
)
def test_append_refuses_other_settings(buttons_root, capsys, extra, differences):
    """--append with other settings: one message listing every difference (expected vs found) and what to do;
    the dataset's files are byte for byte what they were."""
    before = _tree(buttons_root)
    argv = [*_argv(buttons_root, "buttons3d", 1, "--aux-azimuths=45"), *extra, "--append"]
    with pytest.raises(SystemExit) as exc:
        rec.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("does not match this recording") == 1
    lines = [line.strip() for line in err.splitlines() if line.startswith("  - ")]
    assert len(lines) == len(differences), err
    for line, expected in zip(lines, differences, strict=True):
        assert line.startswith("- " + expected), (line, expected)
    assert "Run the command with the flags the dataset was recorded with" in err
    assert "or record into a new --root" in err
    assert _tree(buttons_root) == before
    assert _load(buttons_root).num_episodes == 1


def test_append_to_a_dataset_recorded_before_the_landmark_flag(tmp_path, capsys):
    """A dataset whose recording log has no landmark setting was recorded before the flag existed, on the
    symmetric table: appending on the landmark scene (now the default, also spelled --landmark) is refused,
    appending with --no-landmark goes on."""
    root = tmp_path / "old"
    argv = _argv(root, "buttons3d", 1, "--aux-azimuths=45")
    rec.record([*argv, "--no-landmark"])
    log_path = root / rec.RECORD_LOG_FILE
    log = json.loads(log_path.read_text())
    assert log["settings"]["landmark"] is False and log["env_config"]["landmark"] is False
    del log["settings"]["landmark"], log["env_config"]["landmark"]  # as an older lpaf-record wrote it
    log_path.write_text(json.dumps(log, indent=2) + "\n")
    before = _tree(root)
    for scene in ([], ["--landmark"]):
        with pytest.raises(SystemExit) as exc:
            rec.main([*argv, *scene, "--append"])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        lines = [line.strip() for line in err.splitlines() if line.startswith("  - ")]
        assert lines == [
            "- landmark (--landmark / --no-landmark): expected False (as recorded), found True (this command)"
        ], err
        assert _tree(root) == before
    summary = rec.record([*argv, "--no-landmark", "--append"])
    assert _load(root).num_episodes == 2 and summary.appended


def test_append_checks_env_settings_that_are_no_flags(buttons_root, tmp_path):
    """The env's own settings (here the number of buttons, which no flag sets) are compared too."""
    root = tmp_path / "ds"
    shutil.copytree(buttons_root, root)
    log = json.loads((root / rec.RECORD_LOG_FILE).read_text())
    assert log["env_config"]["n_buttons"] == 3
    log["env_config"]["n_buttons"] = 4
    (root / rec.RECORD_LOG_FILE).write_text(json.dumps(log, indent=2) + "\n")
    before = _tree(root)
    with pytest.raises(ValueError) as err:
        rec.record(_argv(root, "buttons3d", 1, "--aux-azimuths=45", "--append"))
    assert "env n_buttons (not a flag): expected 4 (as recorded), found 3 (this command)" in str(err.value)
    assert "the recording code changed" in str(err.value)
    assert _tree(root) == before


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--task=pushT"], "--task: expected one of pusht3d, buttons3d, metaworld_mv, found 'pushT'"),
        (["--aux-azimuths=45,abc"], "--aux-azimuths: expected a comma list of angles in degrees"),
        (["--aux-azimuths=45,45"], "repeated angle"),
        (["--aux-azimuths=0,45"], "is the reference azimuth already"),
        (["--elevation=95"], "elevation_deg must be in the open interval (0, 90)"),
        (["--num-episodes=0"], "--num-episodes: expected an integer >= 1"),
        (
            ["--aux-camera=orbit:az=-90..90,el=35..95"],
            "--aux-camera orbit: el (upper bound) must be in the open interval (0, 90) degrees (above the table "
            "plane), found 95",
        ),
        (
            ["--aux-camera=side:offset=0.3/0"],
            "--aux-camera side: offset x must be in [-0.25, 0.25] metres (the look-at point stays on the table "
            "top), found 0.3",
        ),
        (["--aux-camera=side:dist=0.2"], "--aux-camera side: dist must be in (0.4, 5] metres"),
        (
            ["--aux-camera=side:az=50..40"],
            "--aux-camera side: az must be a range with lower bound < upper bound",
        ),
        (
            ["--aux-camera=side:elev=40"],
            "--aux-camera side: unknown or malformed 'elev=40'; expected KEY=VALUE",
        ),
        (
            ["--aux-camera=side:az=4x"],
            "--aux-camera side: az: expected a number or a range lo..hi, found '4x'",
        ),
        (["--aux-camera=az=45"], "--aux-camera: expected NAME:KEY=VALUE,..."),
        (["--aux-camera=a:az=10", "--aux-camera=a:az=20"], "--aux-camera: the name 'a' is given twice"),
        (["--aux-camera=same:el=55"], "this is the reference camera's pose already"),
        (["--aux-azimuths=45", "--aux-camera=p45:az=10"], "is already the name of another stream"),
    ],
)
def test_bad_arguments(tmp_path, capsys, extra, message):
    root = tmp_path / "ds"
    with pytest.raises(SystemExit) as exc:
        rec.record([*_argv(root, "pusht3d", 1), *extra])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not root.exists()


def test_refuses_non_dataset_folder(tmp_path, capsys):
    root = tmp_path / "notes"
    root.mkdir()
    (root / "keep.txt").write_text("precious")
    with pytest.raises(SystemExit):
        rec.record(_argv(root, "buttons3d", 1))
    assert "is not a LeRobotDataset (no meta/info.json) and not empty" in capsys.readouterr().err
    assert [p.name for p in root.iterdir()] == ["keep.txt"] and (root / "keep.txt").read_text() == "precious"


def test_cli_help(capsys):
    with pytest.raises(SystemExit) as exited:  # in-process: the worker has imported lerobot already
        rec.main(["--help"])
    assert exited.value.code == 0
    stdout = capsys.readouterr().out
    for opt in ("--task", "--aux-azimuths", "--aux-camera", "--reference-azimuth", "--video", "--images", "--only-successful",
                "--append", "--max-steps", "--num-episodes", "--seed", "--image-size"):  # fmt: skip
        assert opt in stdout


def test_stop_guard_defers_signals_during_writes():
    guard = rec.StopGuard().install()
    try:
        reached_end_of_write = False
        with pytest.raises(KeyboardInterrupt), guard.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # the handler has run by now and must not have raised
            reached_end_of_write = True
        assert reached_end_of_write
        guard.signal_received = None
        with pytest.raises(KeyboardInterrupt):  # outside a deferred section the signal interrupts at once
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
    finally:
        guard.uninstall()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_video_storage_matches_images(tmp_path):
    """--video stores every stream as MP4; decoded frames match the PNG-stored ones of the same seeds."""
    argv = ["--aux-azimuths=45", "--seed=5"]
    rec.record(_argv(tmp_path / "img", "buttons3d", 1, *argv))
    rec.record(_argv(tmp_path / "vid", "buttons3d", 1, *argv, "--video"))
    img, vid = _load(tmp_path / "img"), _load(tmp_path / "vid")
    assert img.meta.video_keys == [] and sorted(vid.meta.video_keys) == sorted(img.meta.camera_keys)
    assert len(img) == len(vid)
    for i in (0, len(img) - 1):
        for key in img.meta.camera_keys:
            assert (img[i][key] - vid[i][key]).abs().mean() < 0.05, key  # lossy codec, same picture
        assert torch.equal(img[i]["action"], vid[i]["action"])


def test_landmark_option_reaches_the_env():
    from lerobot_lpaf.tools.record.args import build_parser, settings_from_args
    from lerobot_lpaf.tools.record.settings import env_config_kwargs, make_env

    args = ["--task=buttons3d", "--repo-id=local/x"]

    def landmark(*extra: str) -> bool:
        return env_config_kwargs(settings_from_args(build_parser().parse_args([*args, *extra])))["landmark"]

    # The landmark is the default; --landmark (older commands) says the same, --no-landmark opts out.
    assert landmark() is True and landmark("--landmark") is True and landmark("--no-landmark") is False
    with pytest.raises(SystemExit):
        build_parser().parse_args([*args, "--landmark", "--no-landmark"])
    for flag, expected in (("--landmark", True), ("--no-landmark", False)):
        env, cfg = make_env(settings_from_args(build_parser().parse_args([*args, flag])))
        try:
            assert cfg.landmark is expected and env.unwrapped.landmark is expected
        finally:
            env.close()


def test_target_color_option_reaches_the_env_and_is_compared_on_append():
    """--target-color: buttons3d only; the env built from the settings names that button, and --append to a
    dataset recorded without it lists the difference."""
    from lerobot_lpaf.tools.record.args import build_parser, settings_from_args
    from lerobot_lpaf.tools.record.dataset import comparable_settings
    from lerobot_lpaf.tools.record.settings import env_config_kwargs, make_env

    def settings(*extra: str):
        return settings_from_args(build_parser().parse_args(["--repo-id=local/x", *extra]))

    red = settings("--task=buttons3d", "--target-color=red")
    assert env_config_kwargs(red)["target_color"] == "red"
    assert "target_color" not in env_config_kwargs(settings("--task=buttons3d"))
    with pytest.raises(ValueError, match="--target-color: --task=pusht3d does not take it") as err:
        settings("--task=pusht3d", "--target-color=red")
    assert "the tasks that take it: buttons3d)" in str(err.value)
    env, cfg = make_env(red)
    try:
        env.reset(seed=3)
        assert cfg.target_color == "red" and env.unwrapped.task_description == "Press the red button."
    finally:
        env.close()
    old = {"settings": {"task": "buttons3d", "landmark": True}, "env_config": {}}
    new = {"settings": {"task": "buttons3d", "landmark": True, "target_color": "red"}, "env_config": {}}
    label = "button named in every episode (--target-color)"
    assert comparable_settings(old)[label] is None and comparable_settings(new)[label] == "red"


def test_expert_options_reach_the_expert_are_checked_and_compared_on_append(tmp_path, capsys):
    """--expert-option NAME=VALUE: the recorded episodes come from the expert built with it (its setting is
    in meta/lpaf_record.json); a name the task's expert lacks, a value that is no number >= 0 or a malformed
    item are refused naming what was expected; --append with other expert settings lists the difference."""
    import json

    from lerobot_lpaf.tools.record.args import build_parser, settings_from_args

    def settings(*extra: str):
        return settings_from_args(build_parser().parse_args(["--repo-id=local/x", "--task=pusht3d", *extra]))

    assert settings(
        "--expert-option=travel_cost=2", "--expert-option", "switch_margin_px=5"
    ).expert_options == {
        "travel_cost": 2.0,
        "switch_margin_px": 5.0,
    }
    assert settings().expert_options == {}
    with pytest.raises(
        ValueError, match=r"PushTExpert has no setting \['travel'\]; its settings: .*travel_cost"
    ):
        settings("--expert-option=travel=2")
    with pytest.raises(ValueError, match="travel_cost: expected a finite number >= 0 .* found '-1'"):
        settings("--expert-option=travel_cost=-1")
    with pytest.raises(ValueError, match="expected NAME=VALUE"):
        settings("--expert-option=travel_cost")

    from lerobot_lpaf.envs import experts

    built, make = [], experts.make_expert

    def spy(env, options=None):
        built.append(make(env, options))
        return built[-1]

    root = tmp_path / "ds"
    argv = [*_argv(root, "pusht3d", 1, "--max-steps=5", "--keep-failed"), "--expert-option=travel_cost=2"]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(experts, "make_expert", spy)
        rec.record(argv)
    assert len(built) == 1 and isinstance(built[0], experts.PushTExpert)
    assert (built[0].travel_cost, built[0].switch_margin_px) == (2.0, 0.0)
    log = json.loads((root / "meta" / "lpaf_record.json").read_text())
    assert log["settings"]["expert_options"] == {"travel_cost": 2.0}
    with pytest.raises(SystemExit):
        rec.main([*argv[:-1], "--expert-option=travel_cost=3", "--append"])
    err = capsys.readouterr().err
    assert "scripted expert's settings (--expert-option): expected {'travel_cost': 2.0} (as recorded)" in err

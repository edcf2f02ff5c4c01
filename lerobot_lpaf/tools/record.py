"""``lpaf-record``: record scripted-expert episodes with paired multiview cameras into a LeRobotDataset v3.

Each frame holds, rendered at the same simulation instant:
    observation.images.global        the reference global camera (``--reference-azimuth``, default 0 deg)
    observation.images.global_p45..  auxiliary global cameras (``--aux-azimuths``; name ``global_{p|m}{|a|}``)
    observation.images.wrist         the wrist camera (unless ``--no-wrist``)
    observation.state                the pusher position (2,), gym-pusht pixels
    action                           the expert's absolute target (2,), gym-pusht pixels
    task                             the env's language instruction
and ``meta/lpaf_cameras.json`` records each stream's role and camera pose.

Safety: an episode is buffered in memory and only written once it is complete, then committed to the dataset
atomically (:mod:`lerobot_lpaf.tools.dataset_store`), with Ctrl-C / SIGTERM deferred while it is written. Killed
at any moment, SIGKILL included, the recorder keeps every finished episode: the root loads with
``LeRobotDataset(repo_id, root=...)``, and the same command with ``--append`` first finishes or drops (and says
which) the episode that was being committed, then goes on. An existing dataset is never overwritten: the
recorder refuses, or appends with ``--append`` after checking that every recorded setting (task, cameras, image
size, wrist, landmark, storage, fps, the env's own settings such as the number of buttons) is this command's.

Example::

    lpaf-record --task=pusht3d --repo-id=local/pusht3d_mv --root=data/pusht3d_mv --num-episodes=100
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import shutil
import signal
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_lpaf.multiview.camera_meta import CameraStreamMeta, read_camera_meta, write_camera_meta
from lerobot_lpaf.tools.cli import HelpFormatter
from lerobot_lpaf.tools.dataset_store import (
    AppendMismatchError,
    EpisodeStore,
    SettingDifference,
    check_appendable,
    check_root,
    read_info,
    repair,
    setting_differences,
)
from lerobot_lpaf.tools.io import atomic_write_json

TASKS = ("pusht3d", "buttons3d")
FPS = 10
RECORD_LOG_FILE = "meta/lpaf_record.json"
RECORD_LOG_FORMAT = "lpaf-record/2"
REFERENCE_KEY = "observation.images.global"
WRIST_KEY = "observation.images.wrist"

logger = logging.getLogger("lpaf-record")


# ----------------------------------------------------------------------------------------------------------
# Stream naming and argument parsing
# ----------------------------------------------------------------------------------------------------------


def aux_stream_key(azimuth_deg: float) -> str:
    """Feature key of an auxiliary global camera: ``observation.images.global_{p|m}{abs(angle):g}`` with any
    ``.`` replaced by ``_`` (45 -> ``global_p45``, -90 -> ``global_m90``, 22.5 -> ``global_p22_5``)."""
    sign = "m" if azimuth_deg < 0 else "p"
    return f"{REFERENCE_KEY}_{sign}" + f"{abs(azimuth_deg):g}".replace(".", "_")


def parse_azimuths(text: str, option: str = "--aux-azimuths") -> list[float]:
    """Parse a comma list of azimuths in degrees (empty string: none). Raises ValueError naming the option."""
    text = text.strip()
    if not text:
        return []
    out: list[float] = []
    for part in text.split(","):
        try:
            value = float(part)
        except ValueError:
            raise ValueError(
                f"{option}: expected a comma list of angles in degrees (e.g. -90,-45,45,90), "
                f"found {part.strip()!r} in {text!r}"
            ) from None
        if not math.isfinite(value):
            raise ValueError(f"{option}: expected finite angles, found {part.strip()!r}")
        out.append(value)
    if len(set(out)) != len(out):
        raise ValueError(f"{option}: found a repeated angle in {text!r}")
    return out


# ----------------------------------------------------------------------------------------------------------
# Interruption
# ----------------------------------------------------------------------------------------------------------


class StopGuard:
    """Turns SIGINT / SIGTERM into ``KeyboardInterrupt``, except inside :meth:`deferred` sections (writing an
    episode, finalizing), where the signal is remembered and raised when the section ends."""

    def __init__(self) -> None:
        self.signal_received: int | None = None
        self._defer_depth = 0
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        self.signal_received = signum
        if self._defer_depth == 0:
            raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")
        print(
            f"\nlpaf-record: {signal.Signals(signum).name} received, finishing the write in progress...",
            file=sys.stderr,
        )

    def install(self) -> StopGuard:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)
        return self

    def uninstall(self) -> None:
        for sig, prev in self._previous.items():
            signal.signal(sig, prev)
        self._previous.clear()

    @contextlib.contextmanager
    def deferred(self, raise_after: bool = True) -> Iterator[None]:
        self._defer_depth += 1
        try:
            yield
        finally:
            self._defer_depth -= 1
        if raise_after and self._defer_depth == 0 and self.signal_received is not None:
            raise KeyboardInterrupt(f"signal {signal.Signals(self.signal_received).name}")


# ----------------------------------------------------------------------------------------------------------
# Recording settings, env and dataset
# ----------------------------------------------------------------------------------------------------------


@dataclass
class RecordSettings:
    """Everything that shapes the recorded data (stored in ``meta/lpaf_record.json``)."""

    task: str
    image_size: tuple[int, int]
    reference_azimuth_deg: float
    aux_azimuths_deg: list[float]
    elevation_deg: float
    distance_m: float
    fovy_deg: float
    wrist: bool
    wrist_fovy_deg: float | None
    max_steps: int | None
    landmark: bool = False


def make_env(settings: RecordSettings):
    """Build the task's gymnasium env through its LeRobot env config (same kwargs as lerobot-eval)."""
    import gymnasium as gym
    from lerobot.envs.configs import EnvConfig

    import lerobot_lpaf.envs  # noqa: F401  (registers the env configs and gym ids)

    cls = EnvConfig.get_choice_class(settings.task)
    cfg = cls(**env_config_kwargs(settings))
    env = gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)
    return env, cfg


def env_config_kwargs(settings: RecordSettings) -> dict[str, Any]:
    """The env config fields (``lerobot_lpaf.envs.configs.TableTopEnvConfig``) the recorder's options set."""
    kwargs: dict[str, Any] = {
        "image_size": settings.image_size[0],
        "camera_azimuth": settings.reference_azimuth_deg,
        "camera_elevation": settings.elevation_deg,
        "camera_distance": settings.distance_m,
        "camera_fovy": settings.fovy_deg,
        "wrist_enabled": settings.wrist,
        "landmark": settings.landmark,
    }
    if settings.wrist_fovy_deg is not None:
        kwargs["wrist_fovy"] = settings.wrist_fovy_deg
    if settings.max_steps is not None:
        kwargs["episode_length"] = settings.max_steps
    return kwargs


def build_features(
    settings: RecordSettings, use_videos: bool = False, state_dim: int = 2, action_dim: int = 2
) -> dict[str, dict]:
    """LeRobotDataset feature spec: camera streams (H, W, 3) as ``image`` or ``video``, state and action."""
    h, w = settings.image_size
    image = {
        "dtype": "video" if use_videos else "image",
        "shape": (h, w, 3),
        "names": ["height", "width", "channels"],
    }
    features: dict[str, dict] = {REFERENCE_KEY: dict(image)}
    for a in settings.aux_azimuths_deg:
        features[aux_stream_key(a)] = dict(image)
    if settings.wrist:
        features[WRIST_KEY] = dict(image)
    features["observation.state"] = {"dtype": "float32", "shape": (state_dim,), "names": ["x", "y"]}
    features["action"] = {"dtype": "float32", "shape": (action_dim,), "names": ["x", "y"]}
    return features


def camera_streams(settings: RecordSettings, wrist_fovy: float | None) -> dict[str, CameraStreamMeta]:
    pose = {
        "elevation_deg": settings.elevation_deg,
        "distance_m": settings.distance_m,
        "fovy_deg": settings.fovy_deg,
    }
    out = {
        REFERENCE_KEY: CameraStreamMeta(role="reference", azimuth_deg=settings.reference_azimuth_deg, **pose)
    }
    for a in settings.aux_azimuths_deg:
        out[aux_stream_key(a)] = CameraStreamMeta(role="auxiliary", azimuth_deg=a, **pose)
    if settings.wrist:
        out[WRIST_KEY] = CameraStreamMeta(role="wrist", fovy_deg=wrist_fovy)
    return out


def _comparable(features: dict[str, dict]) -> dict[str, tuple]:
    return {
        k: (v["dtype"], tuple(v["shape"]))
        for k, v in features.items()
        if k not in ("timestamp", "frame_index", "episode_index", "index", "task_index")
    }


# What ``--append`` compares, named by the flags that set it.
SETTING_LABELS = {
    "task": "task (--task)",
    "image_size": "image size (--image-size)",
    "reference_azimuth_deg": "reference camera azimuth (--reference-azimuth)",
    "aux_azimuths_deg": "auxiliary camera azimuths (--aux-azimuths)",
    "elevation_deg": "camera elevation (--elevation)",
    "distance_m": "camera distance (--distance)",
    "fovy_deg": "camera field of view (--fovy)",
    "wrist": "wrist camera (--no-wrist)",
    "wrist_fovy_deg": "wrist camera field of view (--wrist-fovy)",
    "landmark": "landmark (--landmark)",
}
EPISODE_LENGTH_LABEL = "episode length in steps (--max-steps)"
STORAGE_LABEL = "storage (--images / --video)"
KEPT_LABEL = "only successful episodes (--only-successful / --keep-failed)"
FPS_LABEL = "fps (fixed by lpaf-record)"
# Env config fields set by the flags above (compared through them), and the one --max-steps sets.
_ENV_FIELDS_OF_FLAGS = {
    "type",
    "task",
    "image_size",
    "camera_azimuth",
    "camera_elevation",
    "camera_distance",
    "camera_fovy",
    "wrist_fovy",
    "wrist_enabled",
    "landmark",
    "episode_length",
}
APPEND_ADVICE = (
    "Run the command with the flags the dataset was recorded with (its meta/lpaf_record.json lists them), or "
    "record into a new --root."
)
ENV_ADVICE = (
    " A setting that is not a flag (env ...) differs because the recording code changed: use a new --root."
)


def comparable_settings(log: dict[str, Any]) -> dict[str, Any]:
    """The settings ``--append`` compares, label -> value, from a recording log (the dataset's
    ``meta/lpaf_record.json`` or :func:`new_log` of this command): the recorder's settings, the effective
    episode length, every other env config field (e.g. ``n_buttons``), storage and the kept episodes."""
    settings, env = log.get("settings", {}), log.get("env_config", {})
    out = {label: settings[key] for key, label in SETTING_LABELS.items() if key in settings}
    if "episode_length" in env:
        out[EPISODE_LENGTH_LABEL] = env["episode_length"]
    for key, value in env.items():
        if key not in _ENV_FIELDS_OF_FLAGS:
            out[f"env {key} (not a flag)"] = value
    if "storage" in log:
        out[STORAGE_LABEL] = log["storage"]
    if "only_successful" in log:
        out[KEPT_LABEL] = log["only_successful"]
    return out


def read_log(root: Path) -> dict[str, Any] | None:
    """The dataset's recording log (``meta/lpaf_record.json``), None when it has none."""
    path = root / RECORD_LOG_FILE
    return json.loads(path.read_text()) if path.is_file() else None


def new_log(
    settings: RecordSettings, env_cfg: Any, use_videos: bool, only_successful: bool
) -> dict[str, Any]:
    """The recording log of a new dataset: its settings, and no episode yet."""
    return {
        "format": RECORD_LOG_FORMAT,
        "settings": _jsonable(settings),
        "env_config": _env_config_dict(env_cfg),
        "storage": "video" if use_videos else "images",
        "only_successful": only_successful,
        "episodes": [],
        "failed_seeds": [],
        "next_seed": 0,
    }


def check_append(
    root: Path, requested: dict[str, Any], features: dict, streams: dict[str, CameraStreamMeta]
) -> None:
    """Refuse to append this recording (its log ``requested``, LeRobot ``features`` and camera ``streams``) to
    the dataset at ``root`` unless every recorded setting is the same. Reads only.

    Raises:
        AppendMismatchError: listing every differing setting, expected (recorded) vs found (this command).
    """
    info = read_info(root)
    storage = "video" if any(f.get("dtype") == "video" for f in info["features"].values()) else "images"
    recorded = {
        **comparable_settings(read_log(root) or {}),
        STORAGE_LABEL: storage,
        FPS_LABEL: info.get("fps"),
    }
    this = {**comparable_settings(requested), FPS_LABEL: FPS}
    differences = setting_differences(recorded, this)
    if not differences:  # no (or an edited) recording log: LeRobot's features and the camera metadata
        old, new = _comparable(info["features"]), _comparable(features)
        for key in sorted(set(old) | set(new)):
            if old.get(key) != new.get(key):
                differences.append(
                    SettingDifference(f"feature {key} (dtype, shape)", old.get(key), new.get(key))
                )
        cameras = read_camera_meta(root)
        for key, meta in streams.items():
            if cameras.get(key) != meta:
                differences.append(
                    SettingDifference(f"camera {key} (meta/lpaf_cameras.json)", cameras.get(key), meta)
                )
    if differences:
        env_only = any(d.name.startswith("env ") for d in differences)
        raise AppendMismatchError(root, differences, APPEND_ADVICE + (ENV_ADVICE if env_only else ""))


def open_store(
    repo_id: str,
    root: Path,
    settings: RecordSettings,
    features: dict,
    streams: dict[str, CameraStreamMeta],
    requested_log: dict[str, Any],
    append: bool,
) -> tuple[EpisodeStore, dict[str, Any], bool]:
    """Create a new dataset at ``root``, or, for an existing one (``append``), check that it is readable and
    recorded with this command's settings (both read only), then repair what a killed recording left.

    Returns (store, recording log, appended)."""
    if check_root(root, append):
        check_appendable(root)
        check_append(root, requested_log, features, streams)
        message = repair(root)
        if message:
            logger.warning(message)
        previous = read_log(root)
        return EpisodeStore(repo_id, root), previous or requested_log, True
    store = EpisodeStore.create(
        repo_id,
        root,
        fps=FPS,
        features=features,
        robot_type=settings.task,
        use_videos=requested_log["storage"] == "video",
    )
    write_camera_meta(root, streams)
    atomic_write_json(root / RECORD_LOG_FILE, requested_log)
    return store, requested_log, False


# ----------------------------------------------------------------------------------------------------------
# Episodes
# ----------------------------------------------------------------------------------------------------------


@dataclass
class Episode:
    seed: int
    frames: list[dict]
    success: bool
    task: str


def run_episode(env, expert, seed: int, aux_poses: dict[str, Any], wrist: bool) -> Episode:
    """Roll the scripted expert out for one episode; frames are kept in memory (nothing touches the disk).

    Frame t holds the observation before action t (all cameras rendered at that instant) and action t."""
    obs, info = env.reset(seed=seed)
    expert.reset(env)
    task = str(env.unwrapped.task_description)
    frames: list[dict] = []
    success = bool(info.get("is_success", False))
    while True:
        action = np.asarray(expert.act(env), dtype=np.float32)  # (2,)
        frame = {REFERENCE_KEY: obs["pixels"]["global"]}
        if aux_poses:
            views = env.unwrapped.render_global_views(aux_poses)
            for key in aux_poses:
                frame[key] = views[key]
        if wrist:
            frame[WRIST_KEY] = obs["pixels"]["wrist"]
        frame["observation.state"] = np.asarray(obs["agent_pos"], dtype=np.float32)
        frame["action"] = action
        frame["task"] = task
        frames.append(frame)
        obs, _reward, terminated, truncated, info = env.step(action)
        success = bool(info.get("is_success", False))
        if terminated or truncated:
            break
    return Episode(seed=seed, frames=frames, success=success, task=task)


# ----------------------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpaf-record",
        description=(
            "Record scripted-expert episodes of a 3D task into a LeRobotDataset v3 with a reference global "
            "camera, auxiliary global cameras rendered at the same instant, a wrist camera, state and action. "
            "Any kill, SIGKILL included, keeps every finished episode; an existing dataset is never overwritten."
        ),
        formatter_class=HelpFormatter,
    )
    p.add_argument("--task", required=True, help=f"env type to record: one of {', '.join(TASKS)}.")
    p.add_argument(
        "--repo-id", required=True, help="dataset repo id stored in the metadata, e.g. local/pusht3d_mv."
    )
    p.add_argument(
        "--root",
        type=Path,
        default=None,
        help="dataset directory (default: $HF_LEROBOT_HOME/<repo-id>). Must be new, empty, or (with --append) "
        "an existing dataset recorded with the same streams.",
    )
    p.add_argument("--num-episodes", type=int, default=50, help="episodes to save in the dataset.")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the first attempted episode; attempt i uses seed+i (default: 0, or with --append the "
        "seed after the last one used in the dataset).",
    )
    p.add_argument("--image-size", type=int, default=96, help="side of every (square) camera image, pixels.")
    p.add_argument(
        "--reference-azimuth",
        type=float,
        default=0.0,
        help="azimuth (deg) of the reference global camera, stored as observation.images.global.",
    )
    p.add_argument(
        "--aux-azimuths",
        default="-90,-45,45,90",
        help="comma list of azimuths (deg) of the auxiliary global cameras, each stored as "
        "observation.images.global_{p|m}<|angle|> (empty string: none).",
    )
    p.add_argument(
        "--elevation",
        type=float,
        default=None,
        help="elevation (deg) of every global camera (default: the env's).",
    )
    p.add_argument(
        "--distance",
        type=float,
        default=None,
        help="distance (m) of the global cameras from the table centre (default: the env's).",
    )
    p.add_argument(
        "--fovy",
        type=float,
        default=None,
        help="vertical field of view (deg) of the global cameras (default: the env's).",
    )
    p.add_argument(
        "--wrist-fovy",
        type=float,
        default=None,
        help="field of view (deg) of the wrist camera (default: the env's).",
    )
    p.add_argument("--no-wrist", action="store_true", help="record without the wrist camera stream.")
    p.add_argument(
        "--landmark",
        action="store_true",
        help="add the scene's landmark behind the far wall (--env.landmark=true), which makes the global "
        "camera's azimuth visible in its image; evaluate with the same --env.landmark.",
    )
    storage = p.add_mutually_exclusive_group()
    storage.add_argument(
        "--images",
        dest="video",
        action="store_false",
        help="store frames as PNG images (the default: fast to decode on CPU).",
    )
    storage.add_argument(
        "--video",
        dest="video",
        action="store_true",
        help="store frames as MP4 videos (smaller, slower to decode).",
    )
    p.set_defaults(video=False)
    ok = p.add_mutually_exclusive_group()
    ok.add_argument(
        "--only-successful",
        dest="only_successful",
        action="store_true",
        help="drop expert episodes that fail (the default) and report how many.",
    )
    ok.add_argument(
        "--keep-failed",
        dest="only_successful",
        action="store_false",
        help="also save episodes where the expert failed.",
    )
    p.set_defaults(only_successful=True)
    p.add_argument(
        "--max-attempts",
        type=int,
        default=None,
        help="stop after this many expert episodes even if "
        "fewer than --num-episodes succeeded (default: 2 * num-episodes + 5).",
    )
    p.add_argument("--max-steps", type=int, default=None, help="episode step limit (default: the env's).")
    p.add_argument(
        "--append",
        "--resume",
        dest="append",
        action="store_true",
        help="add episodes to the existing dataset at --root, which must have been recorded with the same "
        "settings (every difference is listed, nothing is written); what a killed recording left is first "
        "finished or dropped.",
    )
    return p


def _settings_from_args(args: argparse.Namespace) -> RecordSettings:
    if args.task not in TASKS:
        raise ValueError(f"--task: expected one of {', '.join(TASKS)}, found {args.task!r}")
    aux = parse_azimuths(args.aux_azimuths)
    if args.reference_azimuth in aux:
        raise ValueError(f"--aux-azimuths: {args.reference_azimuth:g} is the reference azimuth already")
    keys = [aux_stream_key(a) for a in aux]
    if len(set(keys)) != len(keys):
        raise ValueError(f"--aux-azimuths: angles {aux} give the same stream name twice ({keys})")
    if args.num_episodes < 1:
        raise ValueError(f"--num-episodes: expected an integer >= 1, found {args.num_episodes}")
    if args.max_steps is not None and args.max_steps < 1:
        raise ValueError(f"--max-steps: expected an integer >= 1, found {args.max_steps}")
    from lerobot.envs.configs import EnvConfig

    import lerobot_lpaf.envs  # noqa: F401  (registers the env configs)
    from lerobot_lpaf.envs.camera import CameraPose

    defaults = EnvConfig.get_choice_class(args.task)
    distance = args.distance if args.distance is not None else defaults.camera_distance
    elevation = args.elevation if args.elevation is not None else defaults.camera_elevation
    fovy = args.fovy if args.fovy is not None else defaults.camera_fovy
    for a in [args.reference_azimuth, *aux]:  # validates every pose with the env's own checks
        CameraPose(a, elevation_deg=elevation, distance_m=distance, fovy_deg=fovy)
    return RecordSettings(
        task=args.task,
        image_size=(args.image_size, args.image_size),
        reference_azimuth_deg=float(args.reference_azimuth),
        aux_azimuths_deg=aux,
        elevation_deg=float(elevation),
        distance_m=float(distance),
        fovy_deg=float(fovy),
        wrist=not args.no_wrist,
        landmark=args.landmark,
        wrist_fovy_deg=args.wrist_fovy,
        max_steps=args.max_steps,
    )


@dataclass
class RecordSummary:
    root: Path
    saved: int = 0
    failed: int = 0
    attempted: int = 0
    frames: int = 0
    total_episodes: int = 0
    seconds: float = 0.0
    interrupted: bool = False
    appended: bool = False
    rollout_s: float = 0.0  # expert planning, simulation and rendering
    write_s: float = 0.0  # LeRobot's add_frame + save_episode + finalize (image files, parquet, stats)
    commit_s: float = 0.0  # crash safety: reopening the writer per episode and publishing its files
    episode_seeds: list[int] = field(default_factory=list)


def record(argv: Sequence[str] | None = None) -> RecordSummary:
    """Run the recorder with CLI arguments ``argv``; returns what was recorded."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = _settings_from_args(args)
    except ValueError as err:
        parser.error(str(err))
    from lerobot.utils.constants import HF_LEROBOT_HOME

    root = Path(args.root) if args.root is not None else HF_LEROBOT_HOME / args.repo_id
    try:
        check_root(root, args.append)
    except FileExistsError as err:
        parser.error(str(err))

    from tqdm import tqdm

    from lerobot_lpaf.envs.camera import CameraPose
    from lerobot_lpaf.envs.experts import make_expert

    guard = StopGuard().install()
    summary = RecordSummary(root=root)
    t0 = time.perf_counter()
    store: EpisodeStore | None = None
    created = False
    env = None
    try:
        env, env_cfg = make_env(settings)
        expert = make_expert(env)
        features = build_features(settings, args.video)
        aux_poses = {
            aux_stream_key(a): CameraPose(a, settings.elevation_deg, settings.distance_m, settings.fovy_deg)
            for a in settings.aux_azimuths_deg
        }
        settings.wrist_fovy_deg = float(env_cfg.wrist_fovy) if settings.wrist else None
        streams = camera_streams(settings, settings.wrist_fovy_deg)
        requested_log = new_log(settings, env_cfg, args.video, args.only_successful)
        with guard.deferred():
            store, log, appended = open_store(
                args.repo_id, root, settings, features, streams, requested_log, args.append
            )
            created = not appended
            summary.appended = appended
        first_seed = args.seed if args.seed is not None else int(log.get("next_seed", 0))
        used = {e["seed"] for e in log["episodes"]} | set(log["failed_seeds"])
        max_attempts = args.max_attempts if args.max_attempts is not None else 2 * args.num_episodes + 5
        clash = used & set(range(first_seed, first_seed + max_attempts))
        if clash:
            raise ValueError(
                f"--seed {first_seed}: seeds {sorted(clash)[:5]}... were already recorded in this dataset; "
                f"omit --seed to continue after them (next unused: {log.get('next_seed')})"
            )
        bar = tqdm(
            total=args.num_episodes, desc=f"lpaf-record {settings.task}", unit="episode", dynamic_ncols=True
        )
        seed = first_seed
        while summary.saved < args.num_episodes and summary.attempted < max_attempts:
            t_ep = time.perf_counter()
            episode = run_episode(env, expert, seed, aux_poses, settings.wrist)
            summary.rollout_s += time.perf_counter() - t_ep
            summary.attempted += 1
            if episode.success or not args.only_successful:
                entry = {
                    "episode_index": store.total_episodes,
                    "seed": seed,
                    "success": episode.success,
                    "length": len(episode.frames),
                }
                committed = {**log, "episodes": [*log["episodes"], entry], "next_seed": seed + 1}
                with guard.deferred():  # the log is published with the episode, in the same commit
                    store.save_episode(episode.frames, side_files={RECORD_LOG_FILE: committed})
                log = committed
                summary.saved += 1
                summary.frames += len(episode.frames)
                summary.episode_seeds.append(seed)
                bar.update(1)
            else:
                summary.failed += 1
                log = {**log, "failed_seeds": [*log["failed_seeds"], seed], "next_seed": seed + 1}
                with guard.deferred():
                    atomic_write_json(root / RECORD_LOG_FILE, log)
            bar.set_postfix(success=f"{summary.saved}/{summary.attempted}", failed=summary.failed)
            seed += 1
        bar.close()
    except KeyboardInterrupt:
        summary.interrupted = True
        print(
            f"\nlpaf-record: interrupted; keeping the {summary.saved} finished episodes "
            f"(the episode in progress is dropped)",
            file=sys.stderr,
        )
    finally:
        with guard.deferred(raise_after=False):
            if store is not None:
                store.settle()  # after an exception while committing: finish the commit or drop its files
                summary.total_episodes = store.total_episodes
                summary.write_s, summary.commit_s = store.timings.write, store.timings.commit
                if created and summary.total_episodes == 0:
                    # Nothing was recorded into the directory this run made: leave no empty dataset behind.
                    shutil.rmtree(root, ignore_errors=True)
            if env is not None:
                env.close()
        guard.uninstall()
    summary.seconds = time.perf_counter() - t0
    return summary


def _env_config_dict(env_cfg: Any) -> dict:
    """The env config's own settings (type + fields, without the derived feature maps), JSON-able."""
    import dataclasses

    out = {"type": env_cfg.type}
    out.update(
        {
            f.name: getattr(env_cfg, f.name)
            for f in dataclasses.fields(env_cfg)
            if not f.name.startswith("feature")
        }
    )
    return json.loads(json.dumps(out, default=str))


def _jsonable(settings: RecordSettings) -> dict:
    from dataclasses import asdict

    d = asdict(settings)
    d["image_size"] = list(settings.image_size)
    return d


def main(argv: Sequence[str] | None = None) -> None:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    import datasets

    datasets.disable_progress_bars()  # one "Map" bar per saved episode would drown the recorder's own bar
    try:
        s = record(argv)
    except (ValueError, FileExistsError) as err:
        print(f"lpaf-record: error: {err}", file=sys.stderr)
        sys.exit(2)
    rate = 60.0 * s.attempted / s.seconds if s.seconds > 0 else float("nan")
    state = "interrupted" if s.interrupted else "done"
    print(
        f"lpaf-record {state}: saved {s.saved} episodes ({s.frames} frames), dropped {s.failed} failed expert "
        f"episodes of {s.attempted} attempted, in {s.seconds:.1f} s ({rate:.1f} episodes/min; rollouts "
        f"{s.rollout_s:.1f} s, writing {s.write_s:.1f} s, committing {s.commit_s:.1f} s); dataset now "
        f"holds {s.total_episodes} episodes at {s.root}" + (" (appended)" if s.appended else "")
    )
    if s.interrupted:
        sys.exit(130)


if __name__ == "__main__":
    main()

"""The dataset ``lpaf-record`` records into: its recording log (``meta/lpaf_record.json``), the check that an
existing dataset was recorded with this command's settings (``--append``), and opening the episode store.

The crash-safe storage itself is :mod:`.dataset_store`."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from lerobot_lpaf.envs.configs import APPEARANCE_NEUTRAL_ENV_VALUES
from lerobot_lpaf.multiview.camera_meta import (
    RECORD_LOG_FILE,
    CameraStreamMeta,
    read_camera_meta,
    recorded_landmark,
    write_camera_meta,
)
from lerobot_lpaf.tools.common.appearance import describe_appearance, spec_from_dict
from lerobot_lpaf.tools.common.io import atomic_write_json
from lerobot_lpaf.tools.record.settings import ENV_FIELD_OPTIONS, RecordSettings
from lerobot_lpaf.tools.record.store import (
    AppendMismatchError,
    EpisodeStore,
    SettingDifference,
    check_appendable,
    check_root,
    read_info,
    repair,
    setting_differences,
)

RECORD_LOG_FORMAT = "lpaf-record/2"

logger = logging.getLogger("lpaf-record")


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
    "landmark": "landmark (--landmark / --no-landmark)",
    "aux_cameras": "auxiliary cameras at poses (--aux-camera)",
    "target_color": "button named in every episode (--target-color)",
    "appearance": "appearance (--appearance)",
    "expert_options": "scripted expert's settings (--expert-option)",
    "metaworld_task": "MetaWorld task (--metaworld-task)",
}
EPISODE_LENGTH_LABEL = "episode length in steps (--max-steps)"
STORAGE_LABEL = "storage (--images / --video)"
KEPT_LABEL = "only successful episodes (--only-successful / --keep-failed)"
FPS_LABEL = "fps (the env's control rate)"
# Env config fields set by the flags above (compared through them), and the one --max-steps sets. The appearance
# fields are compared as the recorder's setting, and left out of new logs' env_config at their neutral value.
_ENV_FIELDS_OF_FLAGS = set(ENV_FIELD_OPTIONS)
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
    episode length, every other env config field (e.g. ``n_buttons``), storage and the kept episodes.

    A log written before ``landmark`` existed recorded the scene without it: its landmark is False
    (:func:`~lerobot_lpaf.multiview.camera_meta.recorded_landmark`), so appending with the landmark (now the
    default) to such a dataset is refused. One written before ``--aux-camera`` existed has no such camera, one
    written before ``--appearance`` existed today's appearance, one without ``--expert-option`` the expert's
    default settings; the appearance is compared in the option's
    spelling (:func:`~lerobot_lpaf.tools.common.appearance.format_appearance_spec`)."""
    settings, env = log.get("settings", {}), log.get("env_config", {})
    out = {label: settings[key] for key, label in SETTING_LABELS.items() if key in settings}
    if "settings" in log:
        out[SETTING_LABELS["landmark"]] = recorded_landmark(log)
        out[SETTING_LABELS["aux_cameras"]] = settings.get("aux_cameras", {})
        out[SETTING_LABELS["target_color"]] = settings.get("target_color")
        out[SETTING_LABELS["appearance"]] = _recorded_appearance(settings.get("appearance"))
        out[SETTING_LABELS["expert_options"]] = settings.get(
            "expert_options", {}
        )  # {}: the expert's defaults
        out[SETTING_LABELS["metaworld_task"]] = settings.get("metaworld_task")  # None: a table task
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


def _recorded_appearance(stored: Any) -> Any:
    """The appearance of a log's settings in the option's spelling (``none (today's scene)`` when absent:
    a log from before ``--appearance``); what does not parse (an edited log) is compared as it is."""
    try:
        return describe_appearance(spec_from_dict(stored))
    except (TypeError, ValueError, AttributeError):
        return stored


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
    root: Path, requested: dict[str, Any], features: dict, streams: dict[str, CameraStreamMeta], fps: int
) -> None:
    """Refuse to append this recording (its log ``requested``, LeRobot ``features``, camera ``streams`` and the
    env's ``fps``) to the dataset at ``root`` unless every recorded setting is the same. Reads only.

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
    this = {**comparable_settings(requested), FPS_LABEL: fps}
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
    fps: int,
) -> tuple[EpisodeStore, dict[str, Any], bool]:
    """Create a new dataset at ``root`` at ``fps`` frames per second (the env's control rate), or, for an
    existing one (``append``), check that it is readable and recorded with this command's settings (both read
    only), then repair what a killed recording left.

    Returns (store, recording log, appended)."""
    if check_root(root, append):
        check_appendable(root)
        check_append(root, requested_log, features, streams, fps)
        message = repair(root)
        if message:
            logger.warning(message)
        previous = read_log(root)
        return EpisodeStore(repo_id, root), previous or requested_log, True
    store = EpisodeStore.create(
        repo_id,
        root,
        fps=fps,
        features=features,
        robot_type=settings.task,
        use_videos=requested_log["storage"] == "video",
    )
    write_camera_meta(root, streams)
    atomic_write_json(root / RECORD_LOG_FILE, requested_log)
    return store, requested_log, False


def _env_config_dict(env_cfg: Any) -> dict:
    """The env config's own settings (type + fields, without the derived feature maps), JSON-able. The
    appearance fields are left out at their neutral value (today's scene), so a log of the default appearance
    has the shape of one written before they existed; otherwise they are stored as dicts of their fields."""
    import dataclasses

    out: dict[str, Any] = {"type": env_cfg.type}
    for f in dataclasses.fields(env_cfg):
        if f.name.startswith("feature"):
            continue
        value = getattr(env_cfg, f.name)
        if f.name in APPEARANCE_NEUTRAL_ENV_VALUES:
            if value == APPEARANCE_NEUTRAL_ENV_VALUES[f.name]:
                continue
            value = dataclasses.asdict(value)
        out[f.name] = value
    return json.loads(json.dumps(out, default=str))


def _jsonable(settings: RecordSettings) -> dict:
    from dataclasses import asdict

    d = asdict(settings)
    d["image_size"] = list(settings.image_size)
    d["appearance"] = settings.appearance.as_dict()  # {} for today's scene
    if not settings.expert_options:  # the expert's defaults: a log of the shape from before the option
        del d["expert_options"]
    return d

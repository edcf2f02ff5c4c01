"""Where a multiview LeRobotDataset says which camera stream is which, and from where it looks.

``lpaf-record`` writes ``<dataset root>/meta/lpaf_cameras.json``; the multiview transform and any other
reader (sweep, heatmap) read it back with :func:`read_camera_meta`. The file maps each image feature key to
its role and camera pose::

    {
      "observation.images.global":     {"role": "reference", "azimuth_deg": 0.0,   "elevation_deg": 55.0,
                                        "distance_m": 0.9, "fovy_deg": 45.0},
      "observation.images.global_p45": {"role": "auxiliary", "azimuth_deg": 45.0, ...},
      "observation.images.wrist":      {"role": "wrist", "fovy_deg": 70.0}
    }

A dataset without the file (lerobot/pusht, aloha...) simply has no camera metadata: the policy then falls
back to its config (first image feature = reference, no auxiliary streams).

Which scene the dataset shows (the lerobot_lpaf envs' landmark, ``lpaf-record --landmark`` / ``--no-landmark``)
is in ``lpaf-record``'s recording log ``meta/lpaf_record.json`` (:func:`read_scene_landmark`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

CAMERA_META_FILE = "meta/lpaf_cameras.json"
# lpaf-record's recording log (written and read by lerobot_lpaf.tools.record_dataset).
RECORD_LOG_FILE = "meta/lpaf_record.json"
ROLES = ("reference", "auxiliary", "wrist")


@dataclass(frozen=True)
class CameraStreamMeta:
    """Role and pose of one camera stream. Angles in degrees, distances in metres; None where not given."""

    role: str
    azimuth_deg: float | None = None
    elevation_deg: float | None = None
    distance_m: float | None = None
    fovy_deg: float | None = None

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"camera role must be one of {ROLES}, found {self.role!r}")


def write_camera_meta(root: str | Path, streams: dict[str, CameraStreamMeta]) -> Path:
    """Write ``meta/lpaf_cameras.json`` under a dataset root atomically (temp file + rename)."""
    path = Path(root) / CAMERA_META_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({k: asdict(v) for k, v in streams.items()}, indent=2, sort_keys=True))
    tmp.replace(path)
    return path


def read_camera_meta(root: str | Path | None) -> dict[str, CameraStreamMeta]:
    """Read the camera metadata of a dataset root; an empty dict when the dataset has none."""
    if root is None:
        return {}
    path = Path(root) / CAMERA_META_FILE
    if not path.is_file():
        return {}
    try:
        raw = json.loads(path.read_text())
        return {key: CameraStreamMeta(**value) for key, value in raw.items()}
    except (json.JSONDecodeError, TypeError, ValueError) as err:
        raise ValueError(f"{path} is not valid lpaf camera metadata: {err}") from err


def recorded_landmark(log: dict[str, Any]) -> bool | None:
    """Whether a recording log (``meta/lpaf_record.json``) shows the scene with the landmark: its
    ``settings.landmark``; False for a log written before the flag existed (the scene had no landmark then);
    None for a log without settings."""
    settings = log.get("settings")
    if not isinstance(settings, dict):
        return None
    return bool(settings.get("landmark", False))


def read_scene_landmark(root: str | Path | None) -> bool | None:
    """Whether the dataset at ``root`` was recorded on the scene with the landmark (:func:`recorded_landmark` of its
    ``meta/lpaf_record.json``); None when not known: no root, a dataset not recorded by ``lpaf-record``, or a log
    that is not valid JSON (``lpaf-record --append`` reports that one)."""
    if root is None:
        return None
    path = Path(root) / RECORD_LOG_FILE
    if not path.is_file():
        return None
    try:
        log = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    return recorded_landmark(log) if isinstance(log, dict) else None

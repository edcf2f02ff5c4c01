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

A camera placed with ``lpaf-record --aux-camera`` also records its look-at offset and roll; one whose pose is
drawn per episode from ranges has ``"per_episode_pose": true``, its ranged parameters in ``ranges`` (and None
in their own fields)::

      "observation.images.global_orbit": {"role": "auxiliary", "per_episode_pose": true,
                                          "azimuth_deg": null, "elevation_deg": null, "distance_m": 0.9, ...,
                                          "ranges": {"azimuth_deg": [-90.0, 90.0], "elevation_deg": [35.0, 75.0]}}

and the pose each episode drew is in the recording log ``meta/lpaf_record.json``, in the episode's entry
(``"camera_poses": {stream: pose}``, committed with the episode; :func:`read_episode_camera_poses`). In the same
way, a recording whose appearance is drawn per episode (``lpaf-record --appearance`` with ranges; the spec is the
log's ``settings.appearance``) has each episode's starting appearance in its entry (``"appearance": {field:
value}``; :func:`read_episode_appearances`).

A dataset without the file (lerobot/pusht, aloha...) simply has no camera metadata: the policy then falls
back to its config (first image feature = reference, no auxiliary streams).

Which scene the dataset shows (the lerobot_lpaf envs' landmark, ``lpaf-record --landmark`` / ``--no-landmark``)
is in ``lpaf-record``'s recording log ``meta/lpaf_record.json`` (:func:`read_scene_landmark`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

CAMERA_META_FILE = "meta/lpaf_cameras.json"
# lpaf-record's recording log (written and read by lerobot_lpaf.tools.record.dataset).
RECORD_LOG_FILE = "meta/lpaf_record.json"
ROLES = ("reference", "auxiliary", "wrist")


# Fields added after the first format: written only when not at their default, so that a dataset recorded
# without them reads the same in every version.
_OPTIONAL_FIELDS = ("target_offset_m", "roll_deg", "per_episode_pose", "ranges")


@dataclass(frozen=True)
class CameraStreamMeta:
    """Role and pose of one camera stream. Angles in degrees, distances in metres; None where not given (a
    ``target_offset_m`` / ``roll_deg`` of None is the default pose: looking at the table centre, no roll).

    ``per_episode_pose``: the stream's pose is drawn anew for every episode; ``ranges`` holds the ranged
    parameters (name -> ``[lo, hi]``; ``target_offset_m`` -> ``[[x lo, x hi], [y lo, y hi]]``), whose own fields
    are None, and each episode's pose is in the recording log (:func:`read_episode_camera_poses`). False: one
    pose for the whole dataset (the fields above)."""

    role: str
    azimuth_deg: float | None = None
    elevation_deg: float | None = None
    distance_m: float | None = None
    fovy_deg: float | None = None
    target_offset_m: tuple[float, float] | None = None
    roll_deg: float | None = None
    per_episode_pose: bool = False
    ranges: dict[str, list] | None = None

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"camera role must be one of {ROLES}, found {self.role!r}")
        if self.target_offset_m is not None:  # JSON gives a list: compare equal to the tuple written
            object.__setattr__(self, "target_offset_m", tuple(float(c) for c in self.target_offset_m))
        if self.ranges is not None:
            object.__setattr__(self, "ranges", json.loads(json.dumps(self.ranges)))
        if bool(self.per_episode_pose) != bool(self.ranges):
            raise ValueError(
                f"per_episode_pose={self.per_episode_pose!r} needs ranges exactly when it is true, found "
                f"ranges={self.ranges!r}"
            )

    def curriculum_azimuth(self, reference_deg: float) -> float | None:
        """The azimuth the auxiliary-view curriculum places this stream at: its azimuth, or for an azimuth drawn
        per episode the azimuth of its range farthest from the reference (``reference + 180`` when the range
        holds it), i.e. the hardest view the stream shows, so that no view enters training before the group of
        its angular distance; None when unknown."""
        if self.azimuth_deg is not None:
            return self.azimuth_deg
        bounds = (self.ranges or {}).get("azimuth_deg")
        if bounds is None:
            return None
        lo, hi = (float(b) for b in bounds)
        opposite = reference_deg + 180.0 + 360.0 * math.ceil((lo - reference_deg - 180.0) / 360.0)
        if opposite <= hi:
            return opposite
        return max((lo, hi), key=lambda a: abs((a - reference_deg + 180.0) % 360.0 - 180.0))

    def as_json(self) -> dict[str, Any]:
        """The stream's entry in ``lpaf_cameras.json`` (the later fields only when not at their default)."""
        defaults = {f.name: f.default for f in fields(self)}
        return {k: v for k, v in asdict(self).items() if k not in _OPTIONAL_FIELDS or v != defaults[k]}


def write_camera_meta(root: str | Path, streams: dict[str, CameraStreamMeta]) -> Path:
    """Write ``meta/lpaf_cameras.json`` under a dataset root atomically (temp file + rename)."""
    path = Path(root) / CAMERA_META_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({k: v.as_json() for k, v in streams.items()}, indent=2, sort_keys=True))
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


def read_episode_camera_poses(root: str | Path | None) -> dict[int, dict[str, dict[str, Any]]]:
    """The pose of every per-episode stream (``per_episode_pose``) in every recorded episode: episode index ->
    stream key -> pose (``azimuth_deg``, ``elevation_deg``, ``distance_m``, ``fovy_deg``, ``target_offset_m``,
    ``roll_deg``), from the episodes of the recording log ``meta/lpaf_record.json``. Empty when the dataset has
    no log or no per-episode stream."""
    return _per_episode(root, "camera_poses")


def read_episode_appearances(root: str | Path | None) -> dict[int, dict[str, Any]]:
    """The appearance every recorded episode started with, where it was drawn per episode (``lpaf-record
    --appearance`` with ranges): episode index -> the fields of :class:`~lerobot_lpaf.envs.appearance.Appearance`
    (colours as lists), from the episodes of the recording log ``meta/lpaf_record.json``. Empty when the
    dataset has no log or its appearance was the same in every episode (the log's ``settings.appearance``)."""
    return _per_episode(root, "appearance")


def _per_episode(root: str | Path | None, key: str) -> dict[int, dict[str, Any]]:
    """Episode index -> ``key`` of each episode entry of the recording log that has it (empty: no log)."""
    if root is None:
        return {}
    path = Path(root) / RECORD_LOG_FILE
    if not path.is_file():
        return {}
    episodes = json.loads(path.read_text()).get("episodes", [])
    return {int(e["episode_index"]): dict(e[key]) for e in episodes if e.get(key)}


def recorded_landmark(log: dict[str, Any]) -> bool | None:
    """Whether a recording log (``meta/lpaf_record.json``) shows the scene with the landmark: its
    ``settings.landmark``; False for a log written before the flag existed (the scene had no landmark then);
    None for a log without settings or of a task without a landmark (``landmark: null``: metaworld_mv)."""
    settings = log.get("settings")
    if not isinstance(settings, dict):
        return None
    if "landmark" in settings and settings["landmark"] is None:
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

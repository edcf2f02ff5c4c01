"""The resumable results stores of ``lpaf-sweep``: env settings and cell keys, ``results.json`` entries of the
viewpoint grid and ``remounts.json`` entries of the random remounts (one entry per chunk of episodes).

Both files are rewritten atomically (temp file + rename) after every evaluated cell, so a killed sweep loses
no finished cell; a re-run skips the cells whose key is already stored."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lerobot_lpaf.envs.camera import CameraDrift
from lerobot_lpaf.envs.configs import APPEARANCE_NEUTRAL_ENV_VALUES
from lerobot_lpaf.tools.common.io import atomic_write_text
from lerobot_lpaf.tools.common.stats import wilson_interval
from lerobot_lpaf.tools.evaluate.grid import Viewpoint

RESULTS_JSON = "results.json"
RESULTS_FORMAT = "lpaf-sweep/1"
REMOUNTS_JSON = "remounts.json"
REMOUNTS_FORMAT = "lpaf-sweep-remounts/1"
# Env-config fields that are derived from the others and carry no setting of their own.
_DERIVED_ENV_FIELDS = ("features", "features_map")


# Env-config fields added after results were stored, and the value at which the env is exactly the env from
# before the field existed (same scene XML, same camera): left out of the settings at that value, so that the
# resume keys and the results of earlier sweeps stay valid. That value is not always the default: ``landmark`` is
# True by default, and its neutral value is False (the symmetric table of the sweeps from before the field), so a
# cell on the landmark scene names ``"landmark": true`` whether or not the flag was passed. The appearance fields
# (``appearance``, ``appearance_ranges``, ``light_drift``) at today's scene are left out the same way.
_NEUTRAL_ENV_VALUES: dict[str, Any] = {
    "landmark": False,
    "camera_target_offset": (0.0, 0.0),
    "camera_roll": 0.0,
    "camera_target_offset_range": None,
    "camera_roll_range": None,
    "camera_drift": CameraDrift(),
    **APPEARANCE_NEUTRAL_ENV_VALUES,
}


def env_settings(env_cfg: Any) -> dict[str, Any]:
    """The env config as a JSON-able dict (type + every field but the derived feature maps and the fields at
    their neutral value, ``_NEUTRAL_ENV_VALUES``)."""
    out: dict[str, Any] = {"type": env_cfg.type}
    for f in dataclasses.fields(env_cfg):
        if f.name in _DERIVED_ENV_FIELDS:
            continue
        if f.name in _NEUTRAL_ENV_VALUES and getattr(env_cfg, f.name) == _NEUTRAL_ENV_VALUES[f.name]:
            continue
        value = getattr(env_cfg, f.name)
        out[f.name] = dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value
    return json.loads(json.dumps(out, default=str))


def cell_key(policy_id: dict, env: dict, vp: Viewpoint, n_episodes: int, seed: int) -> str:
    """Stable key of one evaluated (policy, viewpoint) cell. ``env`` already holds the viewpoint."""
    payload = {
        "policy": policy_id,
        "env": env,
        "viewpoint": vp.key_dict(),
        "n": n_episodes,
        "seed": seed,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]


class ResultStore:
    """A JSON file of entries (key -> cell entry), rewritten atomically (temp file + rename) on every put.

    Args:
        path: ``results.json`` (format ``lpaf-sweep/1``) or ``remounts.json`` (``lpaf-sweep-remounts/1``).
        fmt: the format string the file must carry."""

    def __init__(self, path: Path, fmt: str = RESULTS_FORMAT):
        self.path = path
        self.format = fmt
        self.entries: dict[str, dict] = {}
        if path.is_file():
            try:
                raw = json.loads(path.read_text())
            except json.JSONDecodeError as err:
                raise ValueError(
                    f"{path} is not valid JSON ({err}); move it away to start a new sweep"
                ) from err
            if raw.get("format") != fmt:
                raise ValueError(f"{path}: expected format {fmt!r}, found {raw.get('format')!r}")
            self.entries = {e["key"]: e for e in raw["entries"]}

    def get(self, key: str) -> dict | None:
        return self.entries.get(key)

    def put(self, entry: dict) -> None:
        self.entries[entry["key"]] = entry
        self.path.parent.mkdir(parents=True, exist_ok=True)
        body = {"format": self.format, "entries": list(self.entries.values())}
        atomic_write_text(self.path, json.dumps(body, indent=2))


# What makes two store entries the same evaluation, the policy's folder aside: the same label and weights, the
# same env and camera cell (or chunk of remount episodes) and the same episode seeds.
_SAME_EVALUATION = (
    "label",
    "policy_weights_sha256",
    "oracle",
    "kind",
    "env",
    "azimuth_deg",
    "elevation_deg",
    "distance_m",
    "fovy_deg",
    "target_offset_m",
    "roll_deg",
    "start_seed",
    "seeds",
)


def current_entries(entries: Sequence[dict]) -> list[dict]:
    """The ``entries`` of a results store whose policy is still the one on disk, each evaluation once.

    - An entry whose ``policy_path`` now holds other weights (the policy was trained again into the same folder)
      is left out, so that a report never pools the episodes of two checkpoints under one label. Entries whose
      path no longer exists, or that carry no weights digest (a Hub id), are kept.
    - Of entries that are the same evaluation of the same weights from two folders (a run folder moved or
      copied, evaluated again under its new path: the store keys cells by path), only the last evaluated is
      kept, so that its episodes are not counted twice."""
    from lerobot_lpaf.tools.evaluate.rollout import policy_identity

    digests: dict[str, str | None] = {}
    kept = []
    for e in entries:
        path, digest = e.get("policy_path"), e.get("policy_weights_sha256")
        if path is None or digest is None or not Path(path).is_dir():
            kept.append(e)
            continue
        if path not in digests:
            digests[path] = policy_identity(path)["weights_sha256"]
        if digests[path] in (None, digest):
            kept.append(e)
    last: dict[str, int] = {}
    for i, e in enumerate(kept):
        if e.get("policy_weights_sha256") is None:
            continue
        same = json.dumps({k: e.get(k) for k in _SAME_EVALUATION}, sort_keys=True, default=str)
        j = last.get(same)
        if j is None or str(e.get("evaluated_at", "")) >= str(kept[j].get("evaluated_at", "")):
            last[same] = i
    chosen = set(last.values())
    return [e for i, e in enumerate(kept) if e.get("policy_weights_sha256") is None or i in chosen]


def _episode_stats(per_episode: list[dict]) -> dict[str, Any]:
    successes = [bool(e["success"]) for e in per_episode]
    n = len(successes)
    k = sum(successes)
    low, high = wilson_interval(k, n)
    max_rewards = [float(e["max_reward"]) for e in per_episode]
    sum_rewards = [float(e["sum_reward"]) for e in per_episode]
    return {
        "n_episodes": n,
        "n_success": k,
        "success_rate": k / n if n else float("nan"),
        "ci95_low": low,
        "ci95_high": high,
        "mean_max_reward": sum(max_rewards) / n if n else float("nan"),
        "mean_sum_reward": sum(sum_rewards) / n if n else float("nan"),
        "seeds": [e["seed"] for e in per_episode],
        "successes": successes,
        "max_rewards": max_rewards,
    }


def _policy_fields(label: str, policy_id: dict, policy_type: str, env: dict) -> dict:
    """The fields of a results.json or remounts.json entry that say which policy ran in which env (and, for an
    oracle label, which exact homography it was given)."""
    return {
        "label": label,
        "policy_path": policy_id["path"],
        "policy_weights_sha256": policy_id["weights_sha256"],
        "policy_type": policy_type,
        **({"oracle": policy_id["oracle"]} if "oracle" in policy_id else {}),
        "env_type": env["type"],
        "env": env,
    }


def make_entry(
    *,
    key: str,
    label: str,
    policy_id: dict,
    policy_type: str,
    env: dict,
    vp: Viewpoint,
    effective_elevation: float,
    seed: int,
    per_episode: list[dict],
    eval_s: float,
    video_paths: list[str],
    pose: dict | None = None,
    appearance: dict | None = None,
    appearances: list[dict] | None = None,
) -> dict:
    """One results.json entry from ``eval_policy``'s ``per_episode`` list. ``pose``: the cell's effective
    camera pose (``grid.pose_of``) for distance_m, fovy_deg, target_offset_m and roll_deg (None if
    not given, as in entries from before these dimensions existed). ``appearance``: the cell's fixed appearance
    dimensions (``grid.appearance_of``: headlight_intensity, light_intensity, light_azimuth_deg,
    light_elevation_deg, n_distractors), stored as fields of the entry; ``appearances``: the appearance each
    episode started with where the env draws it per episode (stored as ``appearances``, one per seed)."""
    pose = pose or {}
    stats = _episode_stats(per_episode)
    looks = dict(appearance or {})
    if appearances is not None:
        _check_seeds("appearances", appearances, stats["seeds"])
        looks["appearances"] = appearances
    return {
        "key": key,
        **_policy_fields(label, policy_id, policy_type, env),
        "azimuth_deg": float(vp.azimuth_deg),
        "elevation_deg": float(effective_elevation),
        "distance_m": pose.get("distance_m"),
        "fovy_deg": pose.get("fovy_deg"),
        "target_offset_m": pose.get("target_offset_m"),
        "roll_deg": pose.get("roll_deg"),
        **looks,
        **{k: stats[k] for k in ("n_episodes", "n_success", "success_rate", "ci95_low", "ci95_high")},
        "mean_max_reward": stats["mean_max_reward"],
        "mean_sum_reward": stats["mean_sum_reward"],
        "seeds": stats["seeds"],
        "successes": stats["successes"],
        "max_rewards": stats["max_rewards"],
        "eval_s": eval_s,
        "video_paths": video_paths,
        "evaluated_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "seed": seed,
    }


def _check_seeds(what: str, per_seed: list[dict], seeds: list[int]) -> None:
    if [p["seed"] for p in per_seed] != seeds:
        raise ValueError(f"{what} are for seeds {[p['seed'] for p in per_seed]}, episodes {seeds}")


def remount_key(policy_id: dict, env: dict, start_seed: int, n_episodes: int) -> str:
    """Stable key of one chunk of remount episodes: ``n_episodes`` episodes of seeds ``start_seed`` on, in the
    env ``env`` (whose ``camera_*_range`` fields are the remount ranges). The pose of each episode is a function
    of its seed and these ranges only, so a chunk's key does not depend on how many remounts the run asks for:
    raising ``--remount.n`` reuses the chunks already evaluated."""
    payload = {"policy": policy_id, "env": env, "remount_start_seed": start_seed, "n": n_episodes}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]


def make_remount_entry(
    *,
    key: str,
    label: str,
    policy_id: dict,
    policy_type: str,
    env: dict,
    ranges: dict,
    start_seed: int,
    poses: list[dict],
    per_episode: list[dict],
    eval_s: float,
    video_paths: list[str],
    appearances: list[dict] | None = None,
) -> dict:
    """One remounts.json entry (a chunk of remount episodes): per-episode seeds, successes and camera poses, and
    where the env draws the appearance per episode (``--appearance`` with ranges) the appearance each episode
    started with (``appearances``)."""
    stats = _episode_stats(per_episode)
    _check_seeds("remount poses", poses, stats["seeds"])
    looks = {}
    if appearances is not None:
        _check_seeds("appearances", appearances, stats["seeds"])
        looks["appearances"] = appearances
    return {
        "key": key,
        "kind": "remount",
        **_policy_fields(label, policy_id, policy_type, env),
        "ranges": ranges,
        "start_seed": start_seed,
        **stats,
        "poses": poses,
        **looks,
        "eval_s": eval_s,
        "video_paths": video_paths,
        "evaluated_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }

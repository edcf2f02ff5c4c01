"""The resumable results store of ``lpaf-sweep``: env settings and cell keys, ``results.json`` entries."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path
from typing import Any

from lerobot_lpaf.tools.io import atomic_write_text
from lerobot_lpaf.tools.stats import wilson_interval
from lerobot_lpaf.tools.sweep_grid import Viewpoint

RESULTS_JSON = "results.json"
RESULTS_FORMAT = "lpaf-sweep/1"
# Env-config fields that are derived from the others and carry no setting of their own.
_DERIVED_ENV_FIELDS = ("features", "features_map")


# before the field existed (same scene XML): left out of the settings at that value, so that the resume keys
# and the results of earlier sweeps stay valid.
_NEUTRAL_ENV_VALUES: dict[str, Any] = {"landmark": False}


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
        "viewpoint": dataclasses.asdict(vp),
        "n": n_episodes,
        "seed": seed,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:20]


class ResultStore:
    """``results.json``: a dict key -> cell entry, rewritten atomically (temp file + rename) on every put."""

    def __init__(self, path: Path):
        self.path = path
        self.entries: dict[str, dict] = {}
        if path.is_file():
            try:
                raw = json.loads(path.read_text())
            except json.JSONDecodeError as err:
                raise ValueError(
                    f"{path} is not valid JSON ({err}); move it away to start a new sweep"
                ) from err
            if raw.get("format") != RESULTS_FORMAT:
                raise ValueError(f"{path}: expected format {RESULTS_FORMAT!r}, found {raw.get('format')!r}")
            self.entries = {e["key"]: e for e in raw["entries"]}

    def get(self, key: str) -> dict | None:
        return self.entries.get(key)

    def put(self, entry: dict) -> None:
        self.entries[entry["key"]] = entry
        self.path.parent.mkdir(parents=True, exist_ok=True)
        body = {"format": RESULTS_FORMAT, "entries": list(self.entries.values())}
        atomic_write_text(self.path, json.dumps(body, indent=2))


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
) -> dict:
    """One results.json entry from ``eval_policy``'s ``per_episode`` list."""
    successes = [bool(e["success"]) for e in per_episode]
    n = len(successes)
    k = sum(successes)
    low, high = wilson_interval(k, n)
    max_rewards = [float(e["max_reward"]) for e in per_episode]
    sum_rewards = [float(e["sum_reward"]) for e in per_episode]
    return {
        "key": key,
        "label": label,
        "policy_path": policy_id["path"],
        "policy_weights_sha256": policy_id["weights_sha256"],
        "policy_type": policy_type,
        "env_type": env["type"],
        "env": env,
        "azimuth_deg": float(vp.azimuth_deg),
        "elevation_deg": float(effective_elevation),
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
        "eval_s": eval_s,
        "video_paths": video_paths,
        "evaluated_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "seed": seed,
    }

"""``lpaf-sweep``: success rate of one or several policies over a grid of global-camera viewpoints.

Every (policy, viewpoint) cell is evaluated with lerobot-eval's own code path: the env is built by
``lerobot.envs.factory.make_env`` from the env config with the global camera moved, the policy by
``lerobot.policies.make_policy`` and its *saved* processors by ``make_pre_post_processors`` with the same
device / rename overrides lerobot-eval passes, env processors by ``make_env_pre_post_processors``, and the
rollouts by ``lerobot.scripts.lerobot_eval.eval_policy`` with ``start_seed=seed``, so episode ``i`` of every
viewpoint and every policy starts from the same initial state (seed ``seed + i``).

Outputs in ``--output-dir``:
    results.json            every evaluated cell (also cells of earlier runs with other settings), rewritten
                            atomically after each cell; a re-run skips cells whose key is already there.
    results.csv             this run's cells, one row per (policy, viewpoint).
    table.md                success per |azimuth| bin [0,30], (30,60], (60,90] (pooled episodes, 95% Wilson).
    success_vs_azimuth.png  one curve per policy, shaded 95% Wilson intervals.
    videos/<label>/<view>/  optional rollout videos (``--max-videos``).

Example::

    lpaf-sweep --policy.path=outputs/train/lpaf/checkpoints/last/pretrained_model \\
        --policy.path=outputs/train/act/checkpoints/last/pretrained_model --labels=lpaf,act \\
        --env.type=pusht3d --n-episodes=50 --output-dir=outputs/sweep/pusht3d
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import hashlib
import io
import json
import logging
import math
import os
import re
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lerobot_lpaf.tools.cli import HelpFormatter
from lerobot_lpaf.tools.io import atomic_save_figure, atomic_write_text
from lerobot_lpaf.tools.stats import wilson_interval

RESULTS_JSON = "results.json"
RESULTS_CSV = "results.csv"
TABLE_MD = "table.md"
PLOT_PNG = "success_vs_azimuth.png"
RESULTS_FORMAT = "lpaf-sweep/1"
DEFAULT_AZIMUTHS = tuple(float(a) for a in range(-90, 91, 10))
# Closed upper bounds of the |azimuth| bins of the table: [0, 30], (30, 60], (60, 90].
AZIMUTH_BINS = ((0.0, 30.0), (30.0, 60.0), (60.0, 90.0))
# Env-config fields that are derived from the others and carry no setting of their own.
_DERIVED_ENV_FIELDS = ("features", "features_map")

logger = logging.getLogger("lpaf-sweep")


# ----------------------------------------------------------------------------------------------------------
# Argument helpers
# ----------------------------------------------------------------------------------------------------------


def parse_float_list(text: str, option: str) -> list[float]:
    """Parse ``"a,b,c"`` or a range ``"start:stop:step"`` (stop included) into floats.

    Raises:
        ValueError: naming ``option``, what was expected and what was found.
    """
    text = text.strip()
    if not text:
        raise ValueError(
            f"{option}: expected a comma list of numbers or start:stop:step, found an empty string"
        )
    if ":" in text:
        parts = text.split(":")
        try:
            start, stop, step = (float(p) for p in parts)
        except ValueError:
            raise ValueError(f"{option}: expected start:stop:step (three numbers), found {text!r}") from None
        if step <= 0 or stop < start:
            raise ValueError(f"{option}: expected start <= stop and step > 0, found {text!r}")
        n = int(math.floor((stop - start) / step + 1e-9)) + 1
        return [round(start + i * step, 6) for i in range(n)]
    values = []
    for part in text.split(","):
        try:
            values.append(float(part))
        except ValueError:
            raise ValueError(
                f"{option}: expected a comma list of numbers (e.g. -90,-45,0,45,90), found {part!r} in {text!r}"
            ) from None
    if len(set(values)) != len(values):
        raise ValueError(f"{option}: found duplicated values in {text!r}")
    return values


def split_paths(values: Iterable[str]) -> list[str]:
    """Flatten repeated ``--policy.path`` options, each possibly a comma list."""
    paths = [p.strip() for v in values for p in v.split(",") if p.strip()]
    if len(set(paths)) != len(paths):
        raise ValueError(f"--policy.path: the same policy is given twice in {paths}")
    return paths


def derive_label(path: str) -> str:
    """A readable label for a checkpoint path or Hub id.

    ``outputs/train/act_run/checkpoints/005000/pretrained_model`` -> ``act_run@005000``;
    ``user/model`` -> ``user/model``.
    """
    p = Path(path)
    parts = [x for x in p.parts if x not in ("", "/")]
    if parts and parts[-1] == "pretrained_model":
        parts = parts[:-1]
    if len(parts) >= 3 and parts[-2] == "checkpoints":
        return f"{parts[-3]}@{parts[-1]}"
    if not p.exists():  # Hub id
        return path
    return parts[-1] if parts else path


def make_labels(paths: Sequence[str], labels: str | None) -> list[str]:
    if labels:
        out = [x.strip() for x in labels.split(",")]
        if len(out) != len(paths) or any(not x for x in out):
            raise ValueError(
                f"--labels: expected {len(paths)} non-empty labels (one per policy), found {out}"
            )
    else:
        out = [derive_label(p) for p in paths]
    if len(set(out)) != len(out):
        # Disambiguate identical derived labels with their position.
        out = [f"{lab}#{i}" for i, lab in enumerate(out)]
    return out


def policy_identity(path: str) -> dict[str, Any]:
    """What identifies a policy in the resume key: absolute local path (+ weights digest) or Hub id."""
    p = Path(path)
    if p.is_dir():
        weights = p / "model.safetensors"
        digest = None
        if weights.is_file():
            h = hashlib.sha256()
            with open(weights, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
            digest = h.hexdigest()[:16]
        return {"path": str(p.resolve()), "weights_sha256": digest}
    return {"path": path, "weights_sha256": None}


# ----------------------------------------------------------------------------------------------------------
# Viewpoints and env configs
# ----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Viewpoint:
    """A global-camera viewpoint; ``elevation_deg=None`` keeps the env config's elevation."""

    azimuth_deg: float
    elevation_deg: float | None = None

    @property
    def name(self) -> str:
        az = f"az{self.azimuth_deg:+g}"
        return az if self.elevation_deg is None else f"{az}_el{self.elevation_deg:g}"


# Env-config fields added after results were stored, and the value at which the env is exactly the env from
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


# Env-config field names of the global camera's azimuth / elevation, in order of preference.
_AZIMUTH_FIELDS = ("camera_azimuth", "camera_azimuth_deg", "azimuth_deg")
_ELEVATION_FIELDS = ("camera_elevation", "camera_elevation_deg", "elevation_deg")


def _find_field(env_cfg: Any, candidates: Sequence[str]) -> str:
    names = {f.name for f in dataclasses.fields(env_cfg)}
    for c in candidates:
        if c in names:
            return c
    raise ValueError(
        f"env type {env_cfg.type!r}: the env config has none of the camera fields {list(candidates)} "
        f"(fields: {sorted(names)}); lpaf-sweep can only move the camera of envs that expose it"
    )


def with_viewpoint(env_cfg: Any, vp: Viewpoint) -> Any:
    """A copy of ``env_cfg`` whose global camera looks from ``vp``."""
    changes = {_find_field(env_cfg, _AZIMUTH_FIELDS): float(vp.azimuth_deg)}
    if vp.elevation_deg is not None:
        changes[_find_field(env_cfg, _ELEVATION_FIELDS)] = float(vp.elevation_deg)
    return dataclasses.replace(env_cfg, **changes)


def viewpoint_of(env_cfg: Any) -> tuple[float, float]:
    """(azimuth, elevation) in degrees the env config's global camera looks from."""
    return (
        float(getattr(env_cfg, _find_field(env_cfg, _AZIMUTH_FIELDS))),
        float(getattr(env_cfg, _find_field(env_cfg, _ELEVATION_FIELDS))),
    )


def make_base_env_config(env_type: str, overrides: Sequence[str]) -> Any:
    """Build the registered env config ``env_type`` from ``--env.<field>=<value>`` overrides via draccus,
    the parser lerobot-eval uses, so values mean exactly what they mean there."""
    import draccus
    from lerobot.envs.configs import EnvConfig

    try:
        cls = EnvConfig.get_choice_class(env_type)
    except KeyError:
        raise ValueError(
            f"--env.type: expected one of {sorted(EnvConfig.get_known_choices())}, found {env_type!r}"
        ) from None
    args = []
    for o in overrides:
        if not o.startswith("--env."):
            raise ValueError(
                f"unrecognized argument {o!r} (env settings are passed as --env.<field>=<value>)"
            )
        args.append("--" + o[len("--env.") :])
    return draccus.parse(config_class=cls, args=args)


# ----------------------------------------------------------------------------------------------------------
# Results store (resumable)
# ----------------------------------------------------------------------------------------------------------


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


# ----------------------------------------------------------------------------------------------------------
# Reports: csv, markdown table, plot
# ----------------------------------------------------------------------------------------------------------

CSV_COLUMNS = (
    "label",
    "policy_path",
    "env_type",
    "azimuth_deg",
    "elevation_deg",
    "n_episodes",
    "n_success",
    "success_rate",
    "ci95_low",
    "ci95_high",
    "mean_max_reward",
    "seed",
    "seeds",
)


def write_csv(entries: Sequence[dict], path: Path) -> None:
    rows = []
    for e in entries:
        row = {c: e[c] for c in CSV_COLUMNS if c != "seeds"}
        row["seeds"] = " ".join(str(s) for s in e["seeds"])
        rows.append(row)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(CSV_COLUMNS))
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def azimuth_bin(azimuth_deg: float) -> int | None:
    """Index of the |azimuth| bin ([0,30], (30,60], (60,90]) or None beyond 90 degrees."""
    a = abs(azimuth_deg)
    for i, (low, high) in enumerate(AZIMUTH_BINS):
        if (a >= low if i == 0 else a > low) and a <= high:
            return i
    return None


def _bin_name(i: int) -> str:
    low, high = AZIMUTH_BINS[i]
    return f"[{low:g}, {high:g}]" if i == 0 else f"({low:g}, {high:g}]"


def bin_table(entries: Sequence[dict]) -> list[dict]:
    """Pool episodes per (label, elevation, |azimuth| bin): rows with successes, episodes, rate, Wilson CI."""
    pooled: dict[tuple, list[int]] = {}
    order: list[tuple] = []
    for e in entries:
        b = azimuth_bin(e["azimuth_deg"])
        if b is None:
            continue
        k = (e["label"], e["elevation_deg"], b)
        if k not in pooled:
            pooled[k] = [0, 0, 0]
            order.append(k)
        pooled[k][0] += e["n_success"]
        pooled[k][1] += e["n_episodes"]
        pooled[k][2] += 1
    rows = []
    label_rank = {lab: i for i, lab in reversed(list(enumerate(k[0] for k in order)))}
    for k in sorted(order, key=lambda t: (label_rank[t[0]], t[1], t[2])):
        s, n, cells = pooled[k]
        low, high = wilson_interval(s, n)
        rows.append(
            {
                "label": k[0],
                "elevation_deg": k[1],
                "bin": _bin_name(k[2]),
                "n_viewpoints": cells,
                "n_episodes": n,
                "n_success": s,
                "success_rate": s / n if n else float("nan"),
                "ci95_low": low,
                "ci95_high": high,
            }
        )
    return rows


def markdown_table(entries: Sequence[dict], title: str) -> str:
    rows = bin_table(entries)
    several_elevations = len({r["elevation_deg"] for r in rows}) > 1
    head = ["policy"] + (["elevation"] if several_elevations else []) + ["\\|azimuth\\| bin", "viewpoints"]
    head += ["successes / episodes", "success rate", "95% Wilson CI"]
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["label"]] + ([f"{r['elevation_deg']:g}"] if several_elevations else [])
        cells += [r["bin"], str(r["n_viewpoints"]), f"{r['n_success']} / {r['n_episodes']}"]
        cells += [
            f"{100 * r['success_rate']:.1f}%",
            f"[{100 * r['ci95_low']:.1f}%, {100 * r['ci95_high']:.1f}%]",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def plot_success(entries: Sequence[dict], path: Path, title: str) -> None:
    """Success rate vs azimuth, one curve per (policy, elevation), shaded 95% Wilson intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves: dict[tuple, list[dict]] = {}
    for e in entries:
        curves.setdefault((e["label"], e["elevation_deg"]), []).append(e)
    several_elevations = len({k[1] for k in curves}) > 1
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    for (label, elevation), es in curves.items():
        es = sorted(es, key=lambda x: x["azimuth_deg"])
        az = [x["azimuth_deg"] for x in es]
        name = f"{label} (el {elevation:g})" if several_elevations else label
        (line,) = ax.plot(az, [100 * x["success_rate"] for x in es], marker="o", ms=3, label=name)
        ax.fill_between(
            az,
            [100 * x["ci95_low"] for x in es],
            [100 * x["ci95_high"] for x in es],
            color=line.get_color(),
            alpha=0.2,
            linewidth=0,
        )
    ax.axvline(0.0, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("global camera azimuth (deg)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_save_figure(fig, path)


def write_reports(entries: Sequence[dict], output_dir: Path, title: str) -> None:
    write_csv(entries, output_dir / RESULTS_CSV)
    atomic_write_text(output_dir / TABLE_MD, markdown_table(entries, title))
    if entries:
        plot_success(entries, output_dir / PLOT_PNG, title)


# ----------------------------------------------------------------------------------------------------------
# Evaluation through lerobot-eval's code
# ----------------------------------------------------------------------------------------------------------


@dataclass
class LoadedPolicy:
    label: str
    path: str
    identity: dict
    policy: Any
    preprocessor: Any
    postprocessor: Any


def load_policy_config(path: str, device: str | None) -> Any:
    """The policy's saved config, as lerobot-eval reads it (``PreTrainedConfig.from_pretrained``)."""
    from lerobot.configs.policies import PreTrainedConfig

    local = Path(path)
    if local.exists() and not (local / "config.json").is_file():
        raise ValueError(
            f"--policy.path: expected a pretrained_model directory with config.json, model.safetensors and "
            f"processor files, found a {'directory' if local.is_dir() else 'file'} without config.json: {path}"
        )
    try:
        cfg = PreTrainedConfig.from_pretrained(path)
    except Exception as err:  # noqa: BLE001 - re-raised with the path and what is expected
        raise ValueError(
            f"--policy.path: expected a pretrained_model directory (config.json, model.safetensors, processor "
            f"files) or a Hub id in the local HF cache, could not load {path!r}: {err}"
        ) from err
    if device:
        cfg.device = device
    cfg.pretrained_path = local if local.exists() else path
    return cfg


def load_policy(path: str, label: str, cfg: Any, env_cfg: Any, rename_map: dict) -> LoadedPolicy:
    """Load a policy like lerobot-eval does: ``make_policy`` with the env config, then the saved processors
    with the device / rename overrides lerobot-eval passes."""
    from lerobot.policies import make_policy, make_pre_post_processors

    policy = make_policy(cfg=cfg, env_cfg=env_cfg, rename_map=rename_map)
    policy.eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=cfg,
        pretrained_path=str(cfg.pretrained_path),
        preprocessor_overrides={
            "device_processor": {"device": str(policy.config.device)},
            "rename_observations_processor": {"rename_map": rename_map},
        },
    )
    return LoadedPolicy(label, path, policy_identity(path), policy, preprocessor, postprocessor)


def evaluate_cell(
    lp: LoadedPolicy,
    env_cfg: Any,
    n_episodes: int,
    seed: int,
    batch_size: int,
    use_async_envs: bool,
    max_videos: int,
    videos_dir: Path | None,
    rollout_progress: bool = False,
) -> dict:
    """Run ``n_episodes`` rollouts of one policy in one env config with lerobot-eval's ``eval_policy``."""
    import torch
    from lerobot.envs import close_envs, make_env, make_env_pre_post_processors
    from lerobot.scripts import lerobot_eval
    from lerobot.utils.random_utils import set_seed

    set_seed(seed)
    envs = make_env(env_cfg, n_envs=min(batch_size, n_episodes), use_async_envs=use_async_envs)
    try:
        vec_envs = [v for suite in envs.values() for v in suite.values()]
        if len(vec_envs) != 1:
            raise ValueError(f"env {env_cfg.type!r} made {len(vec_envs)} tasks; lpaf-sweep expects one task")
        env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=lp.policy.config)
        device_type = torch.device(str(lp.policy.config.device)).type
        amp = torch.autocast(device_type=device_type) if lp.policy.config.use_amp else nullcontext()
        # lerobot-eval's per-rollout bars (written to sys.stderr) go to a buffer unless asked for; logging keeps
        # its own stream, and the buffer is shown if the rollouts fail.
        captured = io.StringIO()
        quiet = nullcontext() if rollout_progress else contextlib.redirect_stderr(captured)
        try:
            with torch.no_grad(), amp, quiet:
                info = lerobot_eval.eval_policy(
                    env=vec_envs[0],
                    policy=lp.policy,
                    env_preprocessor=env_pre,
                    env_postprocessor=env_post,
                    preprocessor=lp.preprocessor,
                    postprocessor=lp.postprocessor,
                    n_episodes=n_episodes,
                    max_episodes_rendered=max_videos,
                    videos_dir=videos_dir if max_videos > 0 else None,
                    start_seed=seed,
                )
        except BaseException:
            sys.stderr.write(captured.getvalue())
            raise
    finally:
        close_envs(envs)
    return info


# ----------------------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpaf-sweep",
        description=(
            "Evaluate one or several policies over a grid of global-camera viewpoints with lerobot-eval's "
            "rollout code, and write results.json / results.csv, a markdown table by |azimuth| bin and a "
            "success-vs-azimuth plot. Resumable: re-running skips cells already in results.json. "
            "Env settings other than the viewpoint are passed as --env.<field>=<value> (as in lerobot-eval)."
        ),
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "--policy.path",
        dest="policy_paths",
        action="append",
        required=True,
        metavar="PATH",
        help="policy to evaluate: a local pretrained_model directory or a Hub id (from the local HF cache). "
        "Repeat the option or give a comma list to compare several policies.",
    )
    p.add_argument(
        "--labels",
        default=None,
        help="comma list of policy names for tables and the plot, one per policy "
        "(default: derived from the path, e.g. run_name@step).",
    )
    p.add_argument(
        "--env.type", dest="env_type", required=True, help="LeRobot env type, e.g. pusht3d or buttons3d."
    )
    p.add_argument(
        "--azimuths",
        default="-90:90:10",
        help="global-camera azimuths in degrees: comma list (-90,-45,0,45,90) or start:stop:step (stop included).",
    )
    p.add_argument(
        "--elevations",
        default=None,
        help="global-camera elevations in degrees (comma list or start:stop:step); default: the env config's.",
    )
    p.add_argument(
        "--n-episodes",
        type=int,
        default=50,
        help="episodes per (policy, viewpoint). Episode i uses seed+i at every viewpoint and for every policy.",
    )
    p.add_argument(
        "--seed", type=int, default=1000, help="seed of the first episode, as lerobot-eval's --seed."
    )
    p.add_argument(
        "--eval.batch_size",
        dest="batch_size",
        type=int,
        default=1,
        help="number of envs stepped together in a gymnasium vector env (as lerobot-eval's --eval.batch_size).",
    )
    p.add_argument(
        "--eval.use_async_envs",
        dest="use_async_envs",
        action="store_true",
        help="step the vector env's workers in subprocesses (AsyncVectorEnv) instead of in-process.",
    )
    p.add_argument(
        "--policy.device",
        dest="device",
        default=None,
        help="torch device of the policies (cpu, cuda, cuda:1...); default: the checkpoint's, falling back to "
        "what is available.",
    )
    p.add_argument(
        "--rename_map",
        default="{}",
        help="JSON dict renaming env observation keys to the policy's, e.g. '{\"observation.images.global\": "
        "\"observation.images.top\"}' (as lerobot-eval's --rename_map).",
    )
    p.add_argument("--output-dir", required=True, type=Path, help="where results, table, plot and videos go.")
    p.add_argument(
        "--max-videos",
        type=int,
        default=0,
        help="rollout videos saved per (policy, viewpoint) under <output-dir>/videos (0: none).",
    )
    p.add_argument("--force", action="store_true", help="re-evaluate cells already in results.json.")
    p.add_argument(
        "--rollout-progress",
        action="store_true",
        help="also show lerobot-eval's per-rollout progress bars (hidden by default under the sweep's bar).",
    )
    return p


def _parse(argv: Sequence[str] | None) -> tuple[argparse.Namespace, argparse.ArgumentParser, list[str]]:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    bad = [r for r in rest if not r.startswith("--env.")]
    if bad:
        parser.error(f"unrecognized arguments: {' '.join(bad)} (env settings are --env.<field>=<value>)")
    for name, value, low in (("--n-episodes", args.n_episodes, 1), ("--eval.batch_size", args.batch_size, 1)):
        if value < low:
            parser.error(f"{name}: expected an integer >= {low}, found {value}")
    if args.max_videos < 0:
        parser.error(f"--max-videos: expected an integer >= 0, found {args.max_videos}")
    return args, parser, rest


def run_sweep(
    argv: Sequence[str] | None = None,
    progress: Callable[[Iterable], Iterable] | None = None,
) -> list[dict]:
    """Run the sweep described by ``argv`` (the CLI's arguments); returns this run's entries."""
    args, parser, env_overrides = _parse(argv)

    from lerobot.utils.import_utils import register_third_party_plugins

    import lerobot_lpaf  # noqa: F401  (registers the lpaf policy and the pusht3d / buttons3d envs)

    register_third_party_plugins()
    try:
        paths = split_paths(args.policy_paths)
        labels = make_labels(paths, args.labels)
        azimuths = parse_float_list(args.azimuths, "--azimuths")
        elevations = parse_float_list(args.elevations, "--elevations") if args.elevations else [None]
        rename_map = json.loads(args.rename_map)
        if not isinstance(rename_map, dict):
            raise ValueError(f"--rename_map: expected a JSON object, found {args.rename_map!r}")
        base_env = make_base_env_config(args.env_type, env_overrides)
        viewpoints = [Viewpoint(a, e) for e in elevations for a in azimuths]
        env_cfgs = {vp: with_viewpoint(base_env, vp) for vp in viewpoints}
        policy_cfgs = [load_policy_config(p, args.device) for p in paths]
    except (ValueError, json.JSONDecodeError) as err:
        parser.error(str(err))

    from tqdm import tqdm

    output_dir: Path = args.output_dir
    if output_dir.exists() and not output_dir.is_dir():
        parser.error(f"--output-dir: expected a directory, found a file at {output_dir}")
    output_dir.mkdir(parents=True, exist_ok=True)
    store = ResultStore(output_dir / RESULTS_JSON)
    title = f"{args.env_type}: success vs global-camera azimuth ({args.n_episodes} episodes per viewpoint)"

    run_entries: list[dict] = []
    cells = [(i, vp) for i in range(len(paths)) for vp in viewpoints]
    bar = tqdm(total=len(cells), desc="lpaf-sweep (policy, viewpoint)", unit="cell", dynamic_ncols=True)
    n_done = n_skipped = 0
    loaded: LoadedPolicy | None = None
    for i, vp in cells:
        env_cfg = env_cfgs[vp]
        env = env_settings(env_cfg)
        identity = policy_identity(paths[i]) if loaded is None or loaded.path != paths[i] else loaded.identity
        key = cell_key(identity, env, vp, args.n_episodes, args.seed)
        existing = store.get(key)
        bar.set_postfix_str(f"{labels[i]} {vp.name}")
        if existing is not None and not args.force:
            existing = {**existing, "label": labels[i]}
            run_entries.append(existing)
            n_skipped += 1
            bar.update(1)
            continue
        if loaded is None or loaded.path != paths[i]:
            loaded = None  # free the previous policy first
            loaded = load_policy(paths[i], labels[i], policy_cfgs[i], base_env, rename_map)
        videos_dir = output_dir / "videos" / re.sub(r"[^A-Za-z0-9_.@+-]", "_", labels[i]) / vp.name
        t0 = time.perf_counter()
        info = evaluate_cell(
            loaded,
            env_cfg,
            args.n_episodes,
            args.seed,
            args.batch_size,
            args.use_async_envs,
            args.max_videos,
            videos_dir,
            args.rollout_progress,
        )
        entry = make_entry(
            key=key,
            label=labels[i],
            policy_id=identity,
            policy_type=loaded.policy.config.type,
            env=env,
            vp=vp,
            effective_elevation=viewpoint_of(env_cfg)[1],
            seed=args.seed,
            per_episode=info["per_episode"],
            eval_s=time.perf_counter() - t0,
            video_paths=info.get("video_paths", []),
        )
        store.put(entry)
        run_entries.append(entry)
        n_done += 1
        write_reports(run_entries, output_dir, title)
        bar.update(1)
        bar.set_postfix_str(f"{labels[i]} {vp.name} success {entry['n_success']}/{entry['n_episodes']}")
    bar.close()
    write_reports(run_entries, output_dir, title)
    print(markdown_table(run_entries, title))
    print(
        f"lpaf-sweep: {n_done} cells evaluated, {n_skipped} already in {output_dir / RESULTS_JSON}; "
        f"wrote {RESULTS_CSV}, {TABLE_MD}, {PLOT_PNG} in {output_dir}"
    )
    return run_entries


def main(argv: Sequence[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        run_sweep(argv)
    except KeyboardInterrupt:
        print(
            "lpaf-sweep: interrupted; finished cells are saved, re-run the same command to resume.",
            file=sys.stderr,
        )
        sys.exit(130)


if __name__ == "__main__":
    main()

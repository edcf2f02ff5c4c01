"""Random remounts for ``lpaf-sweep``: N episodes, each with the global camera at a pose drawn from stated
ranges, the same poses for every policy.

A remount evaluation is the env config with its per-episode randomisation fields (``camera_azimuth_range``,
``camera_elevation_range``, ``camera_distance_range``, ``camera_fovy_range``, ``camera_roll_range``,
``camera_target_offset_range``) set to the ``--remount.*`` ranges, evaluated with lerobot-eval's rollouts:
episode ``i`` has seed ``seed + i``, and the env draws its camera pose from that seed alone
(:class:`lerobot_lpaf.envs.camera.PoseRanges`), so every policy meets episode ``i`` from the same camera and the
same initial state. The episodes are evaluated in chunks of ``--remount.chunk`` (each chunk a resumable
cell of ``remounts.json``); each entry lists the pose of every episode.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from typing import Any, NamedTuple

from lerobot_lpaf.envs.camera import check_camera_range, check_target_offset_radius


class RemountRange(NamedTuple):
    """A ``--remount.<name>`` range: the PoseRanges field, the env-config range field, the unit, whether one
    number R means [-R, R], and what the option takes (its ``--help``)."""

    field: str
    env_field: str
    unit: str
    symmetric: bool
    help: str


# --remount.<name> -> RemountRange (a new one is one entry here, with its --help).
REMOUNT_OPTIONS: dict[str, RemountRange] = {
    "azimuth": RemountRange(
        "azimuth_deg",
        "camera_azimuth_range",
        "degrees",
        True,
        "azimuth range in degrees, lo,hi within [-360, 360] (e.g. -180,180: the full circle) or R for [-R, R].",
    ),
    "elevation": RemountRange(
        "elevation_deg",
        "camera_elevation_range",
        "degrees",
        False,
        "elevation range in degrees, within (0, 90).",
    ),
    "distance": RemountRange(
        "distance_m", "camera_distance_range", "metres", False, "distance range in metres, within (0.4, 5]."
    ),
    "fovy": RemountRange(
        "fovy_deg",
        "camera_fovy_range",
        "degrees",
        False,
        "vertical field-of-view range in degrees, within (5, 150).",
    ),
    "roll": RemountRange(
        "roll_deg",
        "camera_roll_range",
        "degrees",
        True,
        "roll range in degrees, lo,hi within [-180, 180] or R for [-R, R].",
    ),
}
# --remount.target_offset, the look-at disc (a radius, not a range).
TARGET_OFFSET_HELP = (
    "look-at radius in metres: the look-at point is drawn uniformly over the disc of radius R around the env's "
    "look-at offset (R <= 0.25)."
)
DEFAULT_CHUNK = 25


@dataclass(frozen=True)
class RemountSpec:
    """``n`` remount episodes in chunks of ``chunk``; each range ``(lo, hi)`` or None (the env config's fixed
    value, or its own range); ``target_offset_radius_m``: look-at points uniform over a disc of that radius
    around the env's look-at offset."""

    n: int
    azimuth_deg: tuple[float, float] | None = None
    elevation_deg: tuple[float, float] | None = None
    distance_m: tuple[float, float] | None = None
    fovy_deg: tuple[float, float] | None = None
    roll_deg: tuple[float, float] | None = None
    target_offset_radius_m: float | None = None
    chunk: int = DEFAULT_CHUNK

    def ranges(self) -> dict[str, Any]:
        """The ranges that are set, JSON-able (Pose field -> [lo, hi] or radius)."""
        out: dict[str, Any] = {}
        for spec in REMOUNT_OPTIONS.values():
            value = getattr(self, spec.field)
            if value is not None:
                out[spec.field] = list(value)
        if self.target_offset_radius_m is not None:
            out["target_offset_radius_m"] = self.target_offset_radius_m
        return out

    def describe(self) -> str:
        """e.g. ``azimuth [-90, 90] deg, target offset r <= 0.05 m``."""
        parts = []
        for name, spec in REMOUNT_OPTIONS.items():
            value = getattr(self, spec.field)
            if value is not None:
                parts.append(
                    f"{name} [{value[0]:g}, {value[1]:g}] {'deg' if spec.unit == 'degrees' else 'm'}"
                )
        if self.target_offset_radius_m is not None:
            parts.append(f"target offset r <= {self.target_offset_radius_m:g} m")
        return ", ".join(parts) or "the env's camera pose"

    def chunks(self, seed: int) -> list[tuple[int, int]]:
        """(start seed, episodes) of each chunk: episodes ``seed .. seed + n - 1``."""
        return [(seed + start, min(self.chunk, self.n - start)) for start in range(0, self.n, self.chunk)]


def _parse_bounds(option: str, text: str, symmetric: bool) -> tuple[float, float]:
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) == 1 and symmetric:
        return (-abs(values[0]), abs(values[0]))
    if len(values) != 2:
        expected = "lo,hi or one number R for [-R, R]" if symmetric else "lo,hi (two numbers)"
        raise ValueError(f"{option}: expected {expected}, found {text!r}")
    return (values[0], values[1])


def parse_remount(args: argparse.Namespace, look_drawn: bool = False) -> RemountSpec | None:
    """The remount spec of the parsed ``--remount.*`` options; None when ``--remount.n`` is 0. With
    ``look_drawn`` (``--appearance`` draws the scene's look per episode) no camera range is needed: the N episodes
    keep the env's camera pose and differ in their look.

    Raises:
        ValueError: naming the option, what was expected and what was found."""
    given = {name: getattr(args, f"remount_{name}") for name in (*REMOUNT_OPTIONS, "target_offset")}
    given = {k: v for k, v in given.items() if v is not None}
    if args.remount_n < 0:
        raise ValueError(f"--remount.n: expected an integer >= 0, found {args.remount_n}")
    if args.remount_chunk < 1:
        raise ValueError(f"--remount.chunk: expected an integer >= 1, found {args.remount_chunk}")
    if args.remount_n == 0:
        if given:
            options = ", ".join(f"--remount.{k}" for k in given)
            raise ValueError(
                f"{options} given without --remount.n: expected --remount.n > 0 remount episodes"
            )
        return None
    if not given and not look_drawn:
        raise ValueError(
            f"--remount.n={args.remount_n}: expected at least one range to draw the camera poses from "
            f"({', '.join(f'--remount.{name}' for name in (*REMOUNT_OPTIONS, 'target_offset'))})"
        )
    fields: dict[str, Any] = {}
    for name, spec in REMOUNT_OPTIONS.items():
        if name in given:
            option = f"--remount.{name}"
            bounds = _parse_bounds(option, given[name], spec.symmetric)
            fields[spec.field] = check_camera_range(option, spec.field, bounds)
    if "target_offset" in given:
        try:
            radius = float(given["target_offset"])
        except ValueError:
            raise ValueError(
                f"--remount.target_offset: expected a radius in metres, found {given['target_offset']!r}"
            ) from None
        fields["target_offset_radius_m"] = check_target_offset_radius("--remount.target_offset", radius)
    return RemountSpec(n=args.remount_n, chunk=args.remount_chunk, **fields)


def remount_env_config(env_cfg: Any, spec: RemountSpec) -> Any:
    """A copy of ``env_cfg`` that draws each episode's camera from the remount ranges (validated by the env
    config, e.g. the offset disc must fit around the env's own look-at offset)."""
    changes: dict[str, Any] = {}
    for option in REMOUNT_OPTIONS.values():
        if getattr(spec, option.field) is not None:
            changes[option.env_field] = getattr(spec, option.field)
    if spec.target_offset_radius_m is not None:
        changes["camera_target_offset_range"] = spec.target_offset_radius_m
    names = {f.name for f in dataclasses.fields(env_cfg)}
    missing = sorted(set(changes) - names)
    if missing:
        raise ValueError(
            f"env type {env_cfg.type!r} has no camera randomisation fields {missing}: lpaf-sweep's remounts "
            "need an env with the lerobot-lpaf camera fields (pusht3d, buttons3d)"
        )
    return dataclasses.replace(env_cfg, **changes)


def remount_poses(env_cfg: Any, start_seed: int, n: int) -> list[dict]:
    """The camera pose of each episode of seeds ``start_seed .. start_seed + n - 1`` in ``env_cfg``: what the
    env itself draws at reset (the same ``PoseRanges.sample``), as JSON-able dicts with the seed."""
    base, ranges = env_cfg.camera_pose, env_cfg.camera_ranges
    return [{"seed": s, **ranges.sample(base, s).as_dict()} for s in range(start_seed, start_seed + n)]

"""The viewpoint grid of ``lpaf-sweep``: grid options, viewpoints over every pose dimension of the global
camera (azimuth over the full circle, elevation, distance, field of view, look-at offset, roll) and over
appearance dimensions of the scene (headlight and directional-light intensity, the light's direction, the number
of distractor objects; :mod:`lerobot_lpaf.envs.appearance`), and the env configs that look from them."""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

DEFAULT_AZIMUTHS = tuple(float(a) for a in range(-90, 91, 10))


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


class GridDimension(NamedTuple):
    """A pose dimension a grid can sweep: its ``lpaf-sweep`` option, the env-config field it sets, its axis
    label, and what the option takes (its ``--help``)."""

    option: str
    env_field: str
    label: str
    help: str


# The pose dimensions a grid can sweep: Viewpoint field -> GridDimension (a new one is one entry here, with its
# --help). The look-at offset is swept per axis; its env field is the pair camera_target_offset.
GRID_DIMENSIONS: dict[str, GridDimension] = {
    "azimuth_deg": GridDimension(
        "--azimuths",
        "camera_azimuth",
        "azimuth (deg)",
        "global-camera azimuths in degrees; the full circle is valid, e.g. -180:150:30 (180 is -180) "
        "(default: -90:90:10).",
    ),
    "elevation_deg": GridDimension(
        "--elevations",
        "camera_elevation",
        "elevation (deg)",
        "global-camera elevations in degrees, in (0, 90); default: the env config's.",
    ),
    "distance_m": GridDimension(
        "--distances",
        "camera_distance",
        "distance (m)",
        "global-camera distances from the look-at point in metres, in (0.4, 5]; default: the env config's.",
    ),
    "fovy_deg": GridDimension(
        "--fovys",
        "camera_fovy",
        "vertical field of view (deg)",
        "global-camera vertical fields of view in degrees, in (5, 150); default: the env config's.",
    ),
    "target_x_m": GridDimension(
        "--target-offsets-x",
        "camera_target_offset",
        "look-at offset x (m)",
        "x coordinates (metres, to the right of the reference view) of the camera's look-at point on the table, "
        "each in [-0.25, 0.25]; crossed with --target-offsets-y; default: the env config's.",
    ),
    "target_y_m": GridDimension(
        "--target-offsets-y",
        "camera_target_offset",
        "look-at offset y (m)",
        "y coordinates (metres, away from the reference view) of the camera's look-at point, each in "
        "[-0.25, 0.25]; default: the env config's.",
    ),
    "roll_deg": GridDimension(
        "--rolls",
        "camera_roll",
        "roll (deg)",
        "global-camera rolls about the line of sight in degrees, in [-180, 180] (positive turns the picture "
        "clockwise); default: the env config's.",
    ),
    # Appearance dimensions: fields of the env config's ``appearance`` (an Appearance) of the same name.
    "headlight_intensity": GridDimension(
        "--headlight-intensities",
        "appearance",
        "headlight intensity (x default)",
        "appearance: intensities of the headlight (the light at the camera), factors of today's in [0, 3]; "
        "default: the env's (--appearance / --env.appearance.headlight_intensity, else 1).",
    ),
    "light_intensity": GridDimension(
        "--light-intensities",
        "appearance",
        "light intensity (x default)",
        "appearance: intensities of the scene's directional light, factors of today's in [0, 3], e.g. "
        "0.4,0.7,1,1.5; default: the env's (else 1).",
    ),
    "light_azimuth_deg": GridDimension(
        "--light-azimuths",
        "appearance",
        "light azimuth (deg)",
        "appearance: where the directional light comes from around the table, degrees in [-360, 360] (camera "
        "convention); no effect at light elevation 90 (today's): cross with --light-elevations or set "
        "--appearance light_elevation_deg=45; default: the env's (else 0).",
    ),
    "light_elevation_deg": GridDimension(
        "--light-elevations",
        "appearance",
        "light elevation (deg)",
        "appearance: elevations of the directional light above the table, degrees in (0, 90] (90 = straight "
        "down); default: the env's (else 90).",
    ),
    "n_distractors": GridDimension(
        "--distractor-counts",
        "appearance",
        "distractor objects",
        "appearance: numbers of distractor objects on the table, ints in [0, 8], e.g. 0,2,4 (placed from each "
        "episode's seed); default: the env's (else 0).",
    ),
}
# The appearance dimensions (the others are the global camera's pose).
APPEARANCE_DIMS = tuple(d for d, spec in GRID_DIMENSIONS.items() if spec.env_field == "appearance")
# Short names of the dimensions in viewpoint names (video folders).
_SHORT = {
    "elevation_deg": "el",
    "distance_m": "d",
    "fovy_deg": "fov",
    "target_x_m": "tx",
    "target_y_m": "ty",
    "roll_deg": "roll",
    "headlight_intensity": "hl",
    "light_intensity": "li",
    "light_azimuth_deg": "laz",
    "light_elevation_deg": "lel",
    "n_distractors": "nd",
}


def parse_dimension_values(dim: str, text: str) -> list[float] | list[int]:
    """The values of grid dimension ``dim`` in ``text`` (:func:`parse_float_list`); an appearance dimension's
    are validated here, naming its option (ints for ``n_distractors``).

    Raises:
        ValueError: naming the option, the allowed range and the value found."""
    from lerobot_lpaf.envs.appearance import _KINDS, check_appearance_value

    option = GRID_DIMENSIONS[dim].option
    values = parse_float_list(text, option)
    if dim not in APPEARANCE_DIMS:
        return values
    kind = _KINDS[dim]
    if kind == "count":
        bad = [v for v in values if not float(v).is_integer()]
        if bad:
            raise ValueError(f"{option}: expected integers (numbers of distractor objects), found {bad[0]:g}")
        values = [int(v) for v in values]
    return [check_appearance_value(option, kind, v) for v in values]


@dataclass(frozen=True)
class Viewpoint:
    """A global-camera viewpoint (and scene appearance) of the grid; a dimension at None keeps the env config's
    value.

    ``target_x_m`` / ``target_y_m`` set one coordinate of the look-at offset each (the other stays); the
    appearance dimensions (``APPEARANCE_DIMS``) one field each of the env config's fixed appearance."""

    azimuth_deg: float
    elevation_deg: float | None = None
    distance_m: float | None = None
    fovy_deg: float | None = None
    target_x_m: float | None = None
    target_y_m: float | None = None
    roll_deg: float | None = None
    headlight_intensity: float | None = None
    light_intensity: float | None = None
    light_azimuth_deg: float | None = None
    light_elevation_deg: float | None = None
    n_distractors: int | None = None

    @property
    def name(self) -> str:
        parts = [f"az{self.azimuth_deg:+g}"]
        parts += [f"{_SHORT[k]}{getattr(self, k):g}" for k in _SHORT if getattr(self, k) is not None]
        return "_".join(parts)

    def key_dict(self) -> dict[str, float | None]:
        """What the resume key holds of the viewpoint: azimuth and elevation (as before the other dimensions
        existed, so earlier sweeps keep their keys) and the other dimensions that are set."""
        out = {"azimuth_deg": self.azimuth_deg, "elevation_deg": self.elevation_deg}
        out.update(
            {f.name: getattr(self, f.name) for f in fields(self)[2:] if getattr(self, f.name) is not None}
        )
        return out


def make_grid(values: dict[str, Sequence[float] | None]) -> list[Viewpoint]:
    """Every combination of the given dimension values (Viewpoint field -> values, None = the env's);
    azimuth varies fastest, as in the original azimuth x elevation grid."""
    if not values.get("azimuth_deg"):
        raise ValueError("a grid needs at least one azimuth")
    grid = [{}]
    for dim in reversed(list(GRID_DIMENSIONS)):  # the first dimension ends up varying fastest
        options = values.get(dim) or [None]
        grid = [{**cell, dim: v} for cell in grid for v in options]
    return [Viewpoint(**cell) for cell in grid]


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
    """A copy of ``env_cfg`` whose global camera looks from ``vp`` and whose scene has ``vp``'s appearance
    dimensions (validated by the env config).

    Raises:
        ValueError: a bad value (naming the env field), or an appearance dimension that the env config also
            draws per episode (its ``appearance_ranges``: the range would replace the grid's value)."""
    changes: dict[str, Any] = {_find_field(env_cfg, _AZIMUTH_FIELDS): float(vp.azimuth_deg)}
    if vp.elevation_deg is not None:
        changes[_find_field(env_cfg, _ELEVATION_FIELDS)] = float(vp.elevation_deg)
    for dim in ("distance_m", "fovy_deg", "roll_deg"):
        if getattr(vp, dim) is not None:
            changes[_find_field(env_cfg, (GRID_DIMENSIONS[dim].env_field,))] = float(getattr(vp, dim))
    if vp.target_x_m is not None or vp.target_y_m is not None:
        name = _find_field(env_cfg, ("camera_target_offset",))
        x, y = getattr(env_cfg, name)
        changes[name] = (
            float(x if vp.target_x_m is None else vp.target_x_m),
            float(y if vp.target_y_m is None else vp.target_y_m),
        )
    looks = {dim: getattr(vp, dim) for dim in APPEARANCE_DIMS if getattr(vp, dim) is not None}
    if looks:
        name = _find_field(env_cfg, ("appearance",))
        ranges = getattr(env_cfg, "appearance_ranges", None)
        ranged = sorted(dim for dim in looks if ranges is not None and getattr(ranges, dim) is not None)
        if ranged:
            options = ", ".join(GRID_DIMENSIONS[d].option for d in ranged)
            raise ValueError(
                f"{options}: {', '.join(ranged)} is also drawn per episode (--appearance {ranged[0]}=lo..hi or "
                f"--env.appearance_ranges.{ranged[0]}), which would replace the grid's values: give one of them"
            )
        changes[name] = getattr(env_cfg, name).replace(**looks)
    return dataclasses.replace(env_cfg, **changes)


def viewpoint_of(env_cfg: Any) -> tuple[float, float]:
    """(azimuth, elevation) in degrees the env config's global camera looks from."""
    return (
        float(getattr(env_cfg, _find_field(env_cfg, _AZIMUTH_FIELDS))),
        float(getattr(env_cfg, _find_field(env_cfg, _ELEVATION_FIELDS))),
    )


def pose_of(env_cfg: Any) -> dict[str, Any]:
    """The fixed global-camera pose of ``env_cfg`` as entry fields (None where the env has no such field)."""
    azimuth, elevation = viewpoint_of(env_cfg)
    offset = getattr(env_cfg, "camera_target_offset", None)
    return {
        "azimuth_deg": azimuth,
        "elevation_deg": elevation,
        "distance_m": getattr(env_cfg, "camera_distance", None),
        "fovy_deg": getattr(env_cfg, "camera_fovy", None),
        "target_offset_m": None if offset is None else [float(offset[0]), float(offset[1])],
        "roll_deg": getattr(env_cfg, "camera_roll", None),
    }


def appearance_of(env_cfg: Any) -> dict[str, Any]:
    """The fixed appearance dimensions of ``env_cfg`` as entry fields (``APPEARANCE_DIMS``; None where the env
    has no appearance). Per-episode ranges draw over them: see ``lerobot_lpaf.tools.common.appearance``."""
    appearance = getattr(env_cfg, "appearance", None)
    return {dim: None if appearance is None else getattr(appearance, dim) for dim in APPEARANCE_DIMS}


# The dimensions of an entry, in table / plot order (the grid dimensions: the camera pose, then the appearance).
ENTRY_DIMS = tuple(GRID_DIMENSIONS)


@functools.cache
def has_appearance_axis(env_type: str | None) -> bool:
    """Whether env type ``env_type``'s config has the appearance fields (``--env.appearance``); True for an
    unknown or unrecorded type (results from before entries named it were our table tasks'). The appearance
    parts of lpaf-reproduce run only where it is True."""
    from lerobot.envs.configs import EnvConfig

    try:
        cls = EnvConfig.get_choice_class(env_type) if env_type else None
    except (KeyError, ValueError):
        cls = None
    return cls is None or "appearance" in {f.name for f in fields(cls)}


def entry_value(entry: dict, dim: str) -> float | None:
    """The value of dimension ``dim`` (a ``GRID_DIMENSIONS`` key) in a results entry; None where the entry does
    not record a pose dimension (entries from before that dimension existed) and for the appearance dimensions
    of an env without them (metaworld_mv). An entry without an appearance dimension was evaluated before entries
    recorded it: its env settings' appearance (``--env.appearance.*``), else today's scene, the default value."""
    if dim in ("target_x_m", "target_y_m"):
        offset = entry.get("target_offset_m")
        return None if offset is None else float(offset[0 if dim == "target_x_m" else 1])
    value = entry.get(dim)
    if value is None and dim in APPEARANCE_DIMS:
        if not has_appearance_axis(entry.get("env_type")):
            return None  # metaworld_mv: no appearance to name
        from lerobot_lpaf.envs.appearance import Appearance

        env = entry.get("env")
        stored = env.get("appearance") if isinstance(env, dict) else None
        value = stored.get(dim) if isinstance(stored, dict) else None
        if value is None:
            value = getattr(Appearance(), dim)
    return None if value is None else float(value)


def dim_label(dim: str) -> str:
    """What a dimension is, for axis labels and table heads, e.g. ``distance (m)``."""
    return GRID_DIMENSIONS[dim].label


def axis_label(dim: str) -> str:
    """A plot's axis label for dimension ``dim``: ``global camera distance (m)``, ``light intensity (x
    default)``."""
    return dim_label(dim) if dim in APPEARANCE_DIMS else f"global camera {dim_label(dim)}"

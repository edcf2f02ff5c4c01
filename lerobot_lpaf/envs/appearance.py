"""The appearance axis of the table scenes: lights, surface colours and distractor objects, fixed, drawn per
episode from the episode seed, and (the lights) drifting within an episode. It mirrors the camera rig of
:mod:`lerobot_lpaf.envs.camera`: :class:`Appearance` is one appearance (frozen, validated), :class:`AppearanceRanges`
its per-episode randomisation, :class:`LightDrift` the change of the lights after every env step, and the
``check_*`` functions raise ValueError naming the field, the allowed range and the value found.

What each field changes (its default is today's scene, see :mod:`lerobot_lpaf.envs.scene`):

- ``headlight_intensity`` / ``headlight_rgb``: MuJoCo's headlight (a light at every camera, looking along it):
  its ambient (0.45) and diffuse (0.5) terms are ``default * intensity * rgb`` (``model.vis.headlight``).
- ``light_intensity`` / ``light_rgb``: the scene's directional light ``top``: diffuse ``0.35 * intensity * rgb``.
- ``light_azimuth_deg`` / ``light_elevation_deg``: where the directional light comes from, in the camera's
  convention (azimuth 0 = from the front (-y) side, positive counter-clockwise seen from above; elevation above
  the table plane, 90 = straight down, today's; the azimuth does not matter at 90).
- ``table_rgb``, ``floor_rgb``, ``wall_rgb``: the colours of the materials ``table``, ``floor`` and ``wall`` (the
  walls without the landmark colour: the landmark keeps its own, since it is the scene's azimuth cue).
- ``n_distractors``: that many small boxes and cylinders of random colours standing on the table, placed from
  the episode seed (:func:`place_distractors`) clear of each other and of what the task needs to see at the
  start of an episode: the pusher, the buttons (buttons3d), the T block and the T's goal (pusht3d). They are
  **non-colliding** (contype = conaffinity = 0): the task's dynamics and rewards are exactly those without
  them, and the pusher or block moved later in the episode may pass through one. Their colours keep away from
  the task's colours (button palette, block, goal, pusher, landmark) and from the table's.

Everything is applied by writing the compiled model (``model.vis.headlight``, ``light_*``, ``mat_rgba``,
``geom_*``), not by rebuilding the XML, so nothing else of the scene changes. Distractor geoms exist in the XML
only when distractors can be requested (``n_distractors`` or its range above 0): the default scene is today's
XML, and with the default appearance, no ranges and no drift the env does not write any of these fields, so it
renders byte-identically to the code from before this module.

Draws: the per-episode appearance comes from ``numpy.random.default_rng([episode_seed, APPEARANCE_RNG_SALT])``,
always :data:`N_APPEARANCE_DRAWS` uniform numbers in the order of :data:`APPEARANCE_FIELDS` (three per
colour), so changing one range leaves the others' draws as they were; the distractors from
``[episode_seed, DISTRACTOR_RNG_SALT]``; the light drift from ``[episode_seed, LIGHT_DRIFT_RNG_SALT]``. None of
them is the task's generator or the camera's: an episode's task layout and camera are those without appearance.

:func:`parse_appearance_spec` reads the CLI spelling tools can expose (``light_intensity=0.5,table_rgb=0.8/0.2/0.2``,
ranges ``light_intensity=0.3..1.2``, drift ``drift.light_intensity=0.02``). No mujoco import at module level:
the env configs import this module at plugin import.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from lerobot_lpaf.envs.camera import _as_float, _is_pair, _wrap, check_drift

RGB = tuple[float, float, float]

# Today's scene (the literals of scene.build_scene_xml; tests check that the compiled model has them).
HEADLIGHT_AMBIENT = 0.45
HEADLIGHT_DIFFUSE = 0.5
LIGHT_DIFFUSE = 0.35
DEFAULT_TABLE_RGB: RGB = (0.93, 0.93, 0.90)
DEFAULT_FLOOR_RGB: RGB = (0.30, 0.32, 0.36)
DEFAULT_WALL_RGB: RGB = (0.45, 0.30, 0.20)
LIGHT_NAME = "top"  # the scene's directional light
MATERIALS = {"table_rgb": "table", "floor_rgb": "floor", "wall_rgb": "wall"}

# Valid values (closed unless said otherwise).
INTENSITY_RANGE = (0.0, 3.0)  # a factor of today's light; 0 = off, above ~2 most surfaces saturate
RGB_RANGE = (0.0, 1.0)  # each channel
LIGHT_AZIMUTH_RANGE_DEG = (-360.0, 360.0)
LIGHT_ELEVATION_RANGE_DEG = (0.0, 90.0)  # (open, closed]: 0 would light the table edge-on
MAX_DISTRACTORS = 8

# Salts of the per-episode generators (independent of the task's, the camera's and each other).
APPEARANCE_RNG_SALT = 0x0A99EA2
DISTRACTOR_RNG_SALT = 0x0D157AC
LIGHT_DRIFT_RNG_SALT = 0x0119D7

# Fields in the order of the per-episode draws (a colour takes three numbers, the others one).
APPEARANCE_FIELDS = (
    "headlight_intensity",
    "headlight_rgb",
    "light_intensity",
    "light_rgb",
    "light_azimuth_deg",
    "light_elevation_deg",
    "table_rgb",
    "floor_rgb",
    "wall_rgb",
    "n_distractors",
)
_KINDS = {
    "headlight_intensity": "intensity",
    "headlight_rgb": "rgb",
    "light_intensity": "intensity",
    "light_rgb": "rgb",
    "light_azimuth_deg": "azimuth",
    "light_elevation_deg": "elevation",
    "table_rgb": "rgb",
    "floor_rgb": "rgb",
    "wall_rgb": "rgb",
    "n_distractors": "count",
}
N_APPEARANCE_DRAWS = sum(3 if kind == "rgb" else 1 for kind in _KINDS.values())


# --- validation -------------------------------------------------------------------------------------------------
def check_appearance_value(label: str, kind: str, value: object) -> Any:
    """Validate one appearance value; returns it normalised (float, an RGB tuple of floats or an int).

    Args:
        label: how the message names the field (e.g. ``Appearance.light_intensity``,
            ``--env.appearance.light_intensity``).
        kind: ``intensity``, ``rgb``, ``azimuth``, ``elevation`` or ``count`` (see :data:`_KINDS`).
        value: the value to check.
    The message names the field, the allowed range and the value found."""
    if kind == "rgb":
        if not (
            isinstance(value, Sequence | np.ndarray)
            and not isinstance(value, (str, bytes))
            and len(value) == 3
        ):
            raise ValueError(f"{label} must be an RGB colour [r, g, b], each in [0, 1], found {value!r}")
        lo, hi = RGB_RANGE
        out = []
        for i, c in enumerate(value):
            c = _as_float(f"{label}[{i}]", c)
            if not lo <= c <= hi:
                raise ValueError(f"{label}[{i}] must be in [{lo:g}, {hi:g}] (an RGB channel), found {c:g}")
            out.append(c)
        return tuple(out)
    if kind == "count":
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValueError(
                f"{label} must be an int in [0, {MAX_DISTRACTORS}] (distractor objects), found {value!r}"
            )
        if not 0 <= int(value) <= MAX_DISTRACTORS:
            raise ValueError(
                f"{label} must be in [0, {MAX_DISTRACTORS}] (distractor objects), found {int(value)}"
            )
        return int(value)
    value = _as_float(label, value)
    if kind == "intensity":
        lo, hi = INTENSITY_RANGE
        ok, expected = lo <= value <= hi, f"[{lo:g}, {hi:g}] (a factor of the default light; 0 = off)"
    elif kind == "azimuth":
        lo, hi = LIGHT_AZIMUTH_RANGE_DEG
        ok, expected = lo <= value <= hi, f"[{lo:g}, {hi:g}] degrees"
    elif kind == "elevation":
        lo, hi = LIGHT_ELEVATION_RANGE_DEG
        ok = lo < value <= hi
        expected = f"({lo:g}, {hi:g}] degrees (above the table plane; 90 = straight down)"
    else:
        raise KeyError(f"unknown appearance kind {kind!r}")
    if not ok:
        raise ValueError(f"{label} must be in {expected}, found {value:g}")
    return value


def check_appearance_range(label: str, kind: str, bounds: object) -> Any:
    """Validate a per-episode range ``(lo, hi)`` of an appearance field (None = fixed): both bounds valid
    values, ``lo <= hi`` (for a colour, channel by channel: ``(lo_rgb, hi_rgb)``)."""
    if bounds is None:
        return None
    if not _is_pair(bounds):
        raise ValueError(f"{label} must be a pair (lo, hi) or None, found {bounds!r}")
    lo = check_appearance_value(f"{label} (lower bound)", kind, bounds[0])
    hi = check_appearance_value(f"{label} (upper bound)", kind, bounds[1])
    if kind == "rgb":
        if any(a > b for a, b in zip(lo, hi, strict=True)):
            raise ValueError(
                f"{label} must have lower bound <= upper bound in every channel, found ({list(lo)}, {list(hi)})"
            )
    elif lo > hi:
        raise ValueError(f"{label} must have lower bound <= upper bound, found ({lo:g}, {hi:g})")
    return (lo, hi)


def _from_mapping(label: str, cls: type, value: object, check) -> Any:
    if value is None:
        return cls()
    if isinstance(value, Mapping):
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(value) - set(names))
        if unknown:
            raise ValueError(f"{label}: unknown fields {unknown}; expected some of {names}")
        return cls(**{name: check(f"{label}.{name}", name, v) for name, v in value.items()})
    if not isinstance(value, cls):
        raise ValueError(f"{label} must be a {cls.__name__}, a dict of its fields or None, found {value!r}")
    return value


# --- one appearance ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Appearance:
    """The look of the scene (module docstring); the defaults are today's scene.

    Args:
        headlight_intensity: factor of the headlight's ambient and diffuse light, in [0, 3].
        headlight_rgb: colour of the headlight, each channel in [0, 1].
        light_intensity: factor of the directional light's diffuse light, in [0, 3].
        light_rgb: colour of the directional light.
        light_azimuth_deg: where the directional light comes from, around the table, in [-360, 360].
        light_elevation_deg: its angle above the table plane, in (0, 90]; 90 = straight down.
        table_rgb, floor_rgb, wall_rgb: colours of the table top, the floor and the (non-landmark) walls.
        n_distractors: distractor objects on the table, an int in [0, 8].
    """

    # Factor of the headlight's ambient and diffuse light (a light at the camera), in [0, 3]; 1 = default.
    headlight_intensity: float = 1.0
    # Colour of the headlight, [r, g, b] each in [0, 1].
    headlight_rgb: RGB = (1.0, 1.0, 1.0)
    # Factor of the scene's directional light, in [0, 3]; 1 = default.
    light_intensity: float = 1.0
    # Colour of the directional light, [r, g, b] each in [0, 1].
    light_rgb: RGB = (1.0, 1.0, 1.0)
    # Where the directional light comes from around the table, degrees in [-360, 360] (camera convention:
    # 0 = from the front, positive counter-clockwise seen from above).
    light_azimuth_deg: float = 0.0
    # Angle of the directional light above the table plane, degrees in (0, 90]; 90 = straight down (default).
    light_elevation_deg: float = 90.0
    # Colour of the table top, [r, g, b] each in [0, 1].
    table_rgb: RGB = DEFAULT_TABLE_RGB
    # Colour of the floor around the table.
    floor_rgb: RGB = DEFAULT_FLOOR_RGB
    # Colour of the walls (not the landmark wall, which keeps its colour).
    wall_rgb: RGB = DEFAULT_WALL_RGB
    # Distractor objects on the table (non-colliding boxes and cylinders placed from the episode seed), 0..8.
    n_distractors: int = 0

    def __post_init__(self) -> None:
        for name in APPEARANCE_FIELDS:
            value = check_appearance_value(f"Appearance.{name}", _KINDS[name], getattr(self, name))
            object.__setattr__(self, name, value)

    def replace(self, **changes: Any) -> Appearance:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """JSON-able dict (colours as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    def light_direction(self) -> np.ndarray:
        """Unit direction the directional light shines along (towards the table), (3,); (0, 0, -1) at
        elevation 90."""
        az, el = math.radians(self.light_azimuth_deg), math.radians(self.light_elevation_deg)
        towards_light = np.array([math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)])
        towards_light[np.abs(towards_light) < 1e-12] = 0.0  # exactly today's (0, 0, -1) at 90 degrees
        return -towards_light + 0.0  # + 0.0: no negative zeros


def check_appearance(label: str, value: object) -> Appearance:
    """An Appearance from an Appearance, a mapping of its fields (validated with ``label.<field>`` in the
    messages) or None (the default)."""
    return _from_mapping(
        label, Appearance, value, lambda lab, name, v: check_appearance_value(lab, _KINDS[name], v)
    )


@dataclass(frozen=True)
class AppearanceRanges:
    """Per-episode randomisation of the appearance; every field None = the fixed :class:`Appearance`.

    Each field is a range ``(lo, hi)`` of the Appearance field of the same name, drawn uniformly for every
    episode from its seed (module docstring): a colour's range is ``(lo_rgb, hi_rgb)``, each channel drawn in
    its own interval; ``n_distractors`` an inclusive range of ints. The draws always take
    :data:`N_APPEARANCE_DRAWS` numbers, so a range's draws do not depend on which other ranges are set."""

    # Per-episode headlight intensity factor [lo, hi]; None = fixed.
    headlight_intensity: tuple[float, float] | None = None
    # Per-episode headlight colour [[r, g, b], [r, g, b]] (lower, upper bound per channel); None = fixed.
    headlight_rgb: tuple[RGB, RGB] | None = None
    # Per-episode directional-light intensity factor [lo, hi]; None = fixed.
    light_intensity: tuple[float, float] | None = None
    # Per-episode directional-light colour [[r, g, b], [r, g, b]]; None = fixed.
    light_rgb: tuple[RGB, RGB] | None = None
    # Per-episode directional-light azimuth [lo, hi], degrees; None = fixed.
    light_azimuth_deg: tuple[float, float] | None = None
    # Per-episode directional-light elevation [lo, hi], degrees in (0, 90]; None = fixed.
    light_elevation_deg: tuple[float, float] | None = None
    # Per-episode table colour [[r, g, b], [r, g, b]]; None = fixed.
    table_rgb: tuple[RGB, RGB] | None = None
    # Per-episode floor colour [[r, g, b], [r, g, b]]; None = fixed.
    floor_rgb: tuple[RGB, RGB] | None = None
    # Per-episode wall colour [[r, g, b], [r, g, b]]; None = fixed.
    wall_rgb: tuple[RGB, RGB] | None = None
    # Per-episode number of distractors [lo, hi], ints in [0, 8], both included; None = fixed.
    n_distractors: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        for name in APPEARANCE_FIELDS:
            bounds = check_appearance_range(f"AppearanceRanges.{name}", _KINDS[name], getattr(self, name))
            object.__setattr__(self, name, bounds)

    @property
    def any(self) -> bool:
        return any(getattr(self, name) is not None for name in APPEARANCE_FIELDS)

    @property
    def ranged(self) -> tuple[str, ...]:
        """The fields drawn per episode."""
        return tuple(name for name in APPEARANCE_FIELDS if getattr(self, name) is not None)

    def as_dict(self) -> dict[str, Any]:
        """The ranged fields, JSON-able: name -> [lo, hi] (a colour as [[r, g, b], [r, g, b]])."""
        return {
            name: [list(b) if isinstance(b, tuple) else b for b in getattr(self, name)]
            for name in self.ranged
        }

    def sample(self, base: Appearance, episode_seed: int) -> Appearance:
        """The appearance of episode ``episode_seed``: ``base`` with the ranged fields drawn."""
        if not self.any:
            return base
        unit = iter(
            np.random.default_rng([int(episode_seed), APPEARANCE_RNG_SALT]).uniform(size=N_APPEARANCE_DRAWS)
        )
        changes: dict[str, Any] = {}
        for name in APPEARANCE_FIELDS:
            kind = _KINDS[name]
            draws = [float(next(unit)) for _ in range(3 if kind == "rgb" else 1)]
            bounds = getattr(self, name)
            if bounds is None:
                continue
            lo, hi = bounds
            if kind == "rgb":
                changes[name] = tuple(a + u * (b - a) for a, b, u in zip(lo, hi, draws, strict=True))
            elif kind == "count":
                changes[name] = lo + min(hi - lo, int(draws[0] * (hi - lo + 1)))
            else:
                changes[name] = lo + draws[0] * (hi - lo)
        return base.replace(**changes)


def check_appearance_ranges(label: str, value: object) -> AppearanceRanges:
    """AppearanceRanges from an AppearanceRanges, a mapping of its fields or None (no randomisation)."""
    return _from_mapping(
        label, AppearanceRanges, value, lambda lab, name, v: check_appearance_range(lab, _KINDS[name], v)
    )


def distractor_slots(appearance: Appearance, ranges: AppearanceRanges) -> int:
    """How many distractor objects the scene must hold: the most any episode can ask for."""
    most = appearance.n_distractors
    if ranges.n_distractors is not None:
        most = max(most, ranges.n_distractors[1])
    return most


# --- drift of the lights ----------------------------------------------------------------------------------------
# Drifted fields in the order of the random walk's normal draws (a colour takes three).
LIGHT_DRIFT_FIELDS = (
    "light_intensity",
    "headlight_intensity",
    "light_azimuth_deg",
    "light_elevation_deg",
    "light_rgb",
    "headlight_rgb",
)
N_LIGHT_DRIFT_DRAWS = 10
# Where a drifting elevation stops: inside the valid range, clear of its open bound.
LIGHT_DRIFT_MIN_ELEVATION_DEG = 1.0


@dataclass
class LightDrift:
    """Change of the lights during an episode (all zero: none). After every env step each light field of the
    :class:`Appearance` changes by its value here: with ``kind="random_walk"`` (default) a Gaussian step of that
    standard deviation (>= 0), drawn from ``numpy.random.default_rng([episode_seed, LIGHT_DRIFT_RNG_SALT])``
    (10 normal draws per step, in the order of :data:`LIGHT_DRIFT_FIELDS`, a colour one per channel), so the
    same episode seed gives the same lights; with ``kind="linear"`` exactly that signed amount (a steady
    dimming, a sun going round). The appearance stays valid: intensities stop at [0, 3], colour channels at
    [0, 1], the elevation at [1, 90] degrees; the azimuth wraps round."""

    # "random_walk" (Gaussian steps with the standard deviations below, from the episode seed) or "linear"
    # (the values below added at every step).
    kind: str = "random_walk"
    # Change of the directional light's intensity factor per env step.
    light_intensity: float = 0.0
    # Change of the headlight's intensity factor per env step.
    headlight_intensity: float = 0.0
    # Change of the directional light's azimuth per env step, degrees.
    light_azimuth_deg: float = 0.0
    # Change of the directional light's elevation per env step, degrees.
    light_elevation_deg: float = 0.0
    # Change of each channel of the directional light's colour per env step.
    light_rgb: float = 0.0
    # Change of each channel of the headlight's colour per env step.
    headlight_rgb: float = 0.0

    @property
    def active(self) -> bool:
        return any(getattr(self, name) != 0.0 for name in LIGHT_DRIFT_FIELDS)


def check_light_drift(label: str, drift: object) -> LightDrift:
    """Validate a light drift (a LightDrift, a mapping of its fields, or None = no drift)."""
    return check_drift(label, drift, LightDrift, LIGHT_DRIFT_FIELDS)


def light_drift_rng(episode_seed: int) -> np.random.Generator:
    """The light-drift generator of episode ``episode_seed``."""
    return np.random.default_rng([int(episode_seed), LIGHT_DRIFT_RNG_SALT])


def drift_appearance(
    appearance: Appearance, drift: LightDrift, rng: np.random.Generator | None
) -> Appearance:
    """The appearance one env step after ``appearance`` under ``drift`` (``rng``: the episode's light-drift
    generator, used by the random walk; it draws 10 numbers per step whatever the values)."""
    if drift.kind == "random_walk":
        if rng is None:
            raise ValueError("a random-walk light drift needs the episode's generator")
        unit = rng.standard_normal(N_LIGHT_DRIFT_DRAWS)
    else:
        unit = np.ones(N_LIGHT_DRIFT_DRAWS)
    steps = unit * np.array(
        [drift.light_intensity, drift.headlight_intensity, drift.light_azimuth_deg, drift.light_elevation_deg]
        + [drift.light_rgb] * 3
        + [drift.headlight_rgb] * 3
    )

    def clamp(value: float, lo: float, hi: float) -> float:
        return min(hi, max(lo, float(value)))

    def rgb(colour: RGB, delta: np.ndarray) -> RGB:
        return tuple(clamp(c + d, *RGB_RANGE) for c, d in zip(colour, delta, strict=True))

    return appearance.replace(
        light_intensity=clamp(appearance.light_intensity + steps[0], *INTENSITY_RANGE),
        headlight_intensity=clamp(appearance.headlight_intensity + steps[1], *INTENSITY_RANGE),
        light_azimuth_deg=_wrap(appearance.light_azimuth_deg + steps[2], LIGHT_AZIMUTH_RANGE_DEG[1]),
        light_elevation_deg=clamp(
            appearance.light_elevation_deg + steps[3],
            LIGHT_DRIFT_MIN_ELEVATION_DEG,
            LIGHT_ELEVATION_RANGE_DEG[1],
        ),
        light_rgb=rgb(appearance.light_rgb, steps[4:7]),
        headlight_rgb=rgb(appearance.headlight_rgb, steps[7:10]),
    )


# --- distractors ------------------------------------------------------------------------------------------------
DISTRACTOR_KINDS = ("box", "cylinder")
DISTRACTOR_HALF_SIDE_M = (0.010, 0.020)  # box half sides / cylinder radius, drawn uniformly
DISTRACTOR_HALF_HEIGHT_M = (0.008, 0.022)
# Minimum gap (px = mm) between a distractor's footprint and the task's objects, other distractors and the
# inner faces of the walls (at 7 and 505 px).
DISTRACTOR_CLEARANCE_PX = 15.0
DISTRACTOR_AREA_PX = (7.0 + DISTRACTOR_CLEARANCE_PX, 505.0 - DISTRACTOR_CLEARANCE_PX)
# Minimum RGB distance of a distractor's colour from every colour it must not be mistaken for.
DISTRACTOR_MIN_COLOUR_DISTANCE = 0.3
DISTRACTOR_PLACEMENT_TRIES = 2000
DISTRACTOR_HIDDEN_Z_M = -0.5  # unused distractor geoms wait under the floor, transparent


def distractor_geom_name(slot: int, kind: str) -> str:
    return f"distractor{slot}_{kind}"


@dataclass(frozen=True)
class Distractor:
    """One distractor object standing on the table.

    Args:
        kind: ``box`` or ``cylinder``.
        xy_px: centre in gym-pusht pixels.
        half_size_m: box half sides (x, y) or cylinder (radius, radius), metres.
        half_height_m: half its height (it stands on the table top).
        yaw_rad: rotation about the vertical, world frame (counter-clockwise seen from above).
        rgb: colour.
    """

    kind: str
    xy_px: tuple[float, float]
    half_size_m: tuple[float, float]
    half_height_m: float
    yaw_rad: float
    rgb: RGB

    def footprint(self):
        """Its outline on the table in gym-pusht pixels (a shapely polygon)."""
        from shapely.geometry import Point, Polygon

        if self.kind == "cylinder":
            return Point(self.xy_px).buffer(self.half_size_m[0] * 1000.0, quad_segs=16)
        hx, hy = (s * 1000.0 for s in self.half_size_m)
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        corners = []
        for dx, dy in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)):  # world axes (y up), then pixel y down
            wx, wy = c * dx - s * dy, s * dx + c * dy
            corners.append((self.xy_px[0] + wx, self.xy_px[1] - wy))
        return Polygon(corners)


def _colour(rng: np.random.Generator, avoid: np.ndarray) -> RGB:
    rgb = rng.uniform(size=3)
    for _ in range(200):
        if avoid.size == 0 or np.linalg.norm(avoid - rgb, axis=1).min() >= DISTRACTOR_MIN_COLOUR_DISTANCE:
            break
        rgb = rng.uniform(size=3)
    return tuple(float(c) for c in rgb)


def place_distractors(
    n: int, episode_seed: int, keep_out: Sequence[Any] = (), avoid_rgb: Sequence[Sequence[float]] = ()
) -> list[Distractor]:
    """The ``n`` distractors of episode ``episode_seed`` (a pure function of its arguments).

    Args:
        n: how many, in [0, 8].
        episode_seed: the episode seed (draws from ``[episode_seed, DISTRACTOR_RNG_SALT]``).
        keep_out: shapely geometries in gym-pusht pixels that no distractor may come within
            ``DISTRACTOR_CLEARANCE_PX`` of (the task's objects at the start of the episode).
        avoid_rgb: colours a distractor's colour keeps ``DISTRACTOR_MIN_COLOUR_DISTANCE`` away from.
    Returns:
        The distractors, each inside the walls and clear of ``keep_out`` and of the others by the clearance.
    Raises:
        RuntimeError: when no place is found after ``DISTRACTOR_PLACEMENT_TRIES`` tries for one of them (not
            seen with the tasks' layouts: 8 distractors use a few percent of the table).
    """
    from shapely import union_all

    n = check_appearance_value("n_distractors", "count", n)
    rng = np.random.default_rng([int(episode_seed), DISTRACTOR_RNG_SALT])
    avoid = np.array([list(c)[:3] for c in avoid_rgb], dtype=np.float64).reshape(-1, 3)
    blocked = union_all(list(keep_out)) if keep_out else None
    lo, hi = DISTRACTOR_AREA_PX
    placed: list[Distractor] = []
    for i in range(n):
        kind = DISTRACTOR_KINDS[int(rng.integers(len(DISTRACTOR_KINDS)))]
        side = float(rng.uniform(*DISTRACTOR_HALF_SIDE_M))
        half_size = (
            (side, side) if kind == "cylinder" else (side, float(rng.uniform(*DISTRACTOR_HALF_SIDE_M)))
        )
        half_height = float(rng.uniform(*DISTRACTOR_HALF_HEIGHT_M))
        yaw = float(rng.uniform(0.0, math.pi)) if kind == "box" else 0.0
        rgb = _colour(rng, avoid)
        for _ in range(DISTRACTOR_PLACEMENT_TRIES):
            xy = rng.uniform(lo, hi, size=2)
            candidate = Distractor(kind, (float(xy[0]), float(xy[1])), half_size, half_height, yaw, rgb)
            shape = candidate.footprint()
            minx, miny, maxx, maxy = shape.bounds
            if minx < lo or miny < lo or maxx > hi or maxy > hi:
                continue
            if blocked is not None and shape.distance(blocked) < DISTRACTOR_CLEARANCE_PX:
                continue
            if any(shape.distance(other.footprint()) < DISTRACTOR_CLEARANCE_PX for other in placed):
                continue
            placed.append(candidate)
            break
        else:
            raise RuntimeError(
                f"no place for distractor {i + 1} of {n} in episode {episode_seed} after "
                f"{DISTRACTOR_PLACEMENT_TRIES} tries: the table is too full; ask for fewer distractors"
            )
    return placed


def distractors_xml(slots: int) -> str:
    """MJCF (world-body children) of ``slots`` distractor slots, each a box and a cylinder geom, non-colliding,
    transparent and under the floor until :meth:`AppearanceRig.show_distractors` uses them. Their sizes in the
    XML are the largest drawn, so MuJoCo's bounding radii cover every draw."""
    side, height = DISTRACTOR_HALF_SIDE_M[1], DISTRACTOR_HALF_HEIGHT_M[1]
    sizes = {"box": f"{side:.6g} {side:.6g} {height:.6g}", "cylinder": f"{side:.6g} {height:.6g}"}
    return "\n".join(
        f'    <geom name="{distractor_geom_name(i, kind)}" type="{kind}" pos="0 0 {DISTRACTOR_HIDDEN_Z_M}" '
        f'size="{sizes[kind]}" rgba="1 1 1 0" contype="0" conaffinity="0"/>'
        for i in range(slots)
        for kind in DISTRACTOR_KINDS
    )


# --- applying it to a compiled scene ----------------------------------------------------------------------------
class AppearanceRig:
    """Writes appearances and distractors into a compiled table scene's model (no recompilation).

    Args:
        model: the scene's ``mujoco.MjModel`` (with the light ``top``, the materials ``table``, ``floor``,
            ``wall`` and ``slots`` distractor slots, :func:`distractors_xml`).
        slots: the number of distractor slots in the model.
    After :meth:`apply` the light frames in ``data`` are stale until ``mj_camlight`` (or ``mj_forward``) runs.
    """

    def __init__(self, model: Any, slots: int = 0) -> None:
        from lerobot_lpaf.envs._gl import mujoco

        self.model = model
        self.slots = int(slots)
        self.light_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_LIGHT, LIGHT_NAME)
        self.material_ids = {
            name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, material)
            for name, material in MATERIALS.items()
        }
        if self.light_id < 0 or min(self.material_ids.values()) < 0:
            raise ValueError(
                f"the scene has no light {LIGHT_NAME!r} or not all the materials {sorted(MATERIALS.values())}"
            )
        self.distractor_geom_ids = [
            {
                kind: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, distractor_geom_name(i, kind))
                for kind in DISTRACTOR_KINDS
            }
            for i in range(self.slots)
        ]

    def apply(self, appearance: Appearance) -> None:
        """Write the lights and colours of ``appearance`` (not the distractors: :meth:`show_distractors`)."""
        model = self.model
        head = appearance.headlight_intensity * np.asarray(appearance.headlight_rgb)
        model.vis.headlight.ambient[:] = HEADLIGHT_AMBIENT * head
        model.vis.headlight.diffuse[:] = HEADLIGHT_DIFFUSE * head
        model.light_diffuse[self.light_id] = (
            LIGHT_DIFFUSE * appearance.light_intensity * np.asarray(appearance.light_rgb)
        )
        model.light_dir[self.light_id] = appearance.light_direction()
        for name, mat_id in self.material_ids.items():
            model.mat_rgba[mat_id, :3] = getattr(appearance, name)

    def show_distractors(self, distractors: Sequence[Distractor]) -> None:
        """Put ``distractors`` into the first slots (each as its box or cylinder geom) and hide the rest."""
        if len(distractors) > self.slots:
            raise ValueError(f"{len(distractors)} distractors for a scene with {self.slots} distractor slots")
        from lerobot_lpaf.envs.scene import px_to_world

        model = self.model
        for slot, ids in enumerate(self.distractor_geom_ids):
            shown = distractors[slot] if slot < len(distractors) else None
            for kind, gid in ids.items():
                if shown is None or shown.kind != kind:
                    model.geom_pos[gid] = [0.0, 0.0, DISTRACTOR_HIDDEN_Z_M]
                    model.geom_rgba[gid, 3] = 0.0
                    continue
                x, y = px_to_world(np.asarray(shown.xy_px))
                model.geom_pos[gid] = [x, y, shown.half_height_m]
                half = shown.yaw_rad / 2
                model.geom_quat[gid] = [math.cos(half), 0.0, 0.0, math.sin(half)]
                if kind == "box":
                    model.geom_size[gid] = [*shown.half_size_m, shown.half_height_m]
                else:
                    model.geom_size[gid] = [shown.half_size_m[0], shown.half_height_m, 0.0]
                model.geom_rgba[gid] = [*shown.rgb, 1.0]


# --- the tools' CLI spelling ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AppearanceSpec:
    """What an appearance option asks for: the fixed appearance, its per-episode ranges and the light drift."""

    appearance: Appearance = field(default_factory=Appearance)
    ranges: AppearanceRanges = field(default_factory=AppearanceRanges)
    drift: LightDrift = field(default_factory=LightDrift)

    def __post_init__(self) -> None:
        object.__setattr__(self, "appearance", check_appearance("AppearanceSpec.appearance", self.appearance))
        object.__setattr__(self, "ranges", check_appearance_ranges("AppearanceSpec.ranges", self.ranges))
        object.__setattr__(self, "drift", check_light_drift("AppearanceSpec.drift", self.drift))

    @property
    def is_default(self) -> bool:
        """True when it asks for today's scene (no change, no range, no drift)."""
        return self.appearance == Appearance() and not self.ranges.any and not self.drift.active

    def env_config_kwargs(self) -> dict[str, Any]:
        """The env config fields it sets (``lerobot_lpaf.envs.configs.TableTopEnvConfig``), for
        ``EnvConfig(**kwargs)`` or ``dataclasses.replace(env_cfg, **kwargs)``; also the env's own kwargs."""
        return {"appearance": self.appearance, "appearance_ranges": self.ranges, "light_drift": self.drift}

    def as_dict(self) -> dict[str, Any]:
        """JSON-able: the fields of the appearance that differ from the default, the ranges and the active
        drift (empty when :attr:`is_default`)."""
        default = Appearance().as_dict()
        out: dict[str, Any] = {}
        fixed = {k: v for k, v in self.appearance.as_dict().items() if v != default[k]}
        if fixed:
            out["appearance"] = fixed
        if self.ranges.any:
            out["ranges"] = self.ranges.as_dict()
        if self.drift.active:
            out["drift"] = asdict(self.drift)
        return out


APPEARANCE_OPTION = "--appearance"
APPEARANCE_EXAMPLE = (
    "light_intensity=0.5,table_rgb=0.8/0.2/0.2 or light_intensity=0.3..1.2,n_distractors=0..4,"
    "drift.light_intensity=0.02"
)


def _spec_number(label: str, raw: str) -> float:
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{label}: expected a number, found {raw!r} (e.g. {APPEARANCE_EXAMPLE})") from None
    if not math.isfinite(value):
        raise ValueError(f"{label}: expected a finite number, found {raw!r}")
    return value


def _spec_value(label: str, kind: str, raw: str) -> Any:
    if kind == "rgb":
        parts = raw.split("/")
        if len(parts) != 3:
            raise ValueError(
                f"{label}: expected a colour r/g/b (each in [0, 1], e.g. 0.8/0.2/0.2), found {raw!r}"
            )
        return tuple(_spec_number(label, p.strip()) for p in parts)
    if kind == "count":
        try:
            return int(raw)
        except ValueError:
            raise ValueError(f"{label}: expected an int in [0, {MAX_DISTRACTORS}], found {raw!r}") from None
    return _spec_number(label, raw)


def parse_appearance_spec(texts: str | Sequence[str], option: str = APPEARANCE_OPTION) -> AppearanceSpec:
    """Parse the tools' appearance option(s) into an :class:`AppearanceSpec`.

    Spelling: ``KEY=VALUE`` items separated by commas, in one or several options (repeatable), KEY an
    :class:`Appearance` field (``headlight_intensity``, ``headlight_rgb``, ``light_intensity``, ``light_rgb``,
    ``light_azimuth_deg``, ``light_elevation_deg``, ``table_rgb``, ``floor_rgb``, ``wall_rgb``,
    ``n_distractors``) or ``drift.<LightDrift field>`` (``drift.kind=linear``, ``drift.light_intensity=0.02``).
    A VALUE is a number, a colour ``r/g/b`` or an int for ``n_distractors``; ``lo..hi`` is a range drawn per
    episode (colours ``r/g/b..r/g/b``, channel by channel), e.g.::

        --appearance light_intensity=0.5,table_rgb=0.8/0.2/0.2
        --appearance light_intensity=0.3..1.2,light_azimuth_deg=-90..90,light_elevation_deg=40..90
        --appearance n_distractors=0..4 --appearance drift.light_intensity=0.02

    Raises:
        ValueError: naming the option, the key, the allowed range and the value found.
    """
    items = [texts] if isinstance(texts, str) else list(texts)
    fixed: dict[str, Any] = {}
    ranges: dict[str, Any] = {}
    drift: dict[str, Any] = {}
    seen: set[str] = set()
    for text in items:
        for item in (part.strip() for part in text.split(",")):
            if not item:
                continue
            key, eq, raw = (s.strip() for s in item.partition("="))
            drift_key = key[len("drift.") :] if key.startswith("drift.") else None
            if not eq or (key not in _KINDS and drift_key not in ("kind", *LIGHT_DRIFT_FIELDS)):
                raise ValueError(
                    f"{option}: unknown or malformed {item!r}; expected KEY=VALUE with KEY one of "
                    f"{', '.join(APPEARANCE_FIELDS)} or drift.<{'|'.join(('kind', *LIGHT_DRIFT_FIELDS))}> "
                    f"(e.g. {APPEARANCE_EXAMPLE})"
                )
            if key in seen:
                raise ValueError(f"{option}: {key} is given twice")
            seen.add(key)
            label = f"{option} {key}"
            if drift_key == "kind":
                drift["kind"] = raw
            elif drift_key is not None:
                drift[drift_key] = _spec_number(label, raw)
            else:
                kind = _KINDS[key]
                bounds = raw.split("..")
                if len(bounds) == 1:
                    fixed[key] = check_appearance_value(label, kind, _spec_value(label, kind, raw))
                elif len(bounds) == 2:
                    pair = tuple(_spec_value(label, kind, b.strip()) for b in bounds)
                    ranges[key] = check_appearance_range(label, kind, pair)
                else:
                    raise ValueError(f"{label}: expected a value or a range lo..hi, found {raw!r}")
    return AppearanceSpec(
        appearance=Appearance(**fixed),
        ranges=AppearanceRanges(**ranges),
        drift=check_light_drift(f"{option} drift", drift),
    )

"""Global-camera poses around a look-at point on the table, their per-episode randomisation and drift, and the
MuJoCo maths to apply and project them. :class:`CameraPose` is the one place where pose maths live.

Convention (azimuth 0 = the reference view used for training):

- World frame: x to the right of the reference view, y away from it, z up; the table top is the plane z = 0
  and its centre (gym-pusht pixel (256, 256)) is the world origin.
- The camera orbits a look-at point ``(x, y, 0)`` on the table, by default the table centre
  (``target_offset_m = (0, 0)``), like MuJoCo's free camera (``lookat``, ``distance``, ``azimuth``,
  ``elevation``): an offset moves the whole rig sideways, so the table shifts in the image.
- ``azimuth_deg = 0``: the camera stands on the -y side of the look-at point (in front of the table) looking
  towards +y, so the image looks like gym-pusht's top-down drawing seen at an angle (pixel x to the right,
  pixel y down). Every azimuth of the full circle is valid ([-360, 360]; 180 = behind the table).
- Positive azimuth turns the camera counter-clockwise around the table seen from above (right-hand rule about
  +z): at +90 the camera is on the +x side looking towards -x.
- ``elevation_deg``: angle of the line of sight above the table plane (90 would be straight down).
- ``distance_m``: distance from the look-at point to the camera; ``fovy_deg``: MuJoCo's vertical field of view.
- ``roll_deg``: rotation of the camera about its line of sight. 0 = the image's up direction points away from
  the table (image x axis horizontal); positive turns the camera counter-clockwise as seen from behind it, so
  the picture turns clockwise.

Poses are applied at run time by writing ``model.cam_pos`` / ``model.cam_quat`` / ``model.cam_fovy`` and
recomputing camera frames (``mj_kinematics`` + ``mj_camlight``): no recompilation. The default pose (zero
offset, zero roll) gives exactly the numbers, hence the images, of the poses from before offset and roll
existed.

Per-episode randomisation (:class:`PoseRanges`, the env's own camera; :class:`PoseSpace`, lpaf-record's auxiliary
cameras) and drift during an episode (:class:`CameraDrift`) derive only from the episode seed. No mujoco import at module level: the env configs import this module at plugin import.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

# Valid ranges (see `check_camera_value` for which bounds are open).
AZIMUTH_RANGE_DEG = (-360.0, 360.0)  # closed: the full circle, either way round
ELEVATION_RANGE_DEG = (0.0, 90.0)  # open: 0 looks along the table top, 90 makes the view direction vertical
DISTANCE_RANGE_M = (0.4, 5.0)  # (open, closed]: nearer than 0.4 m the camera is inside the walled table area
FOVY_RANGE_DEG = (5.0, 150.0)  # open
ROLL_RANGE_DEG = (-180.0, 180.0)  # closed
# Each coordinate of the look-at offset, metres (closed): the look-at point stays on the walled table top
# (inner faces of the walls at 0.249 m).
TARGET_OFFSET_LIMIT_M = 0.25

# Defaults: frame the whole walled workspace, corners included, at every azimuth.
DEFAULT_ELEVATION_DEG = 55.0
DEFAULT_DISTANCE_M = 0.9
DEFAULT_FOVY_DEG = 45.0

# Vertical field of view of the wrist camera (rides on the pusher, looks ahead and down), degrees.
DEFAULT_WRIST_FOVY_DEG = 50.0

# The default look-at point: the table centre.
TABLE_CENTRE = np.zeros(3)

# Salts of the per-episode generators: the camera sample and the drift are independent of the task's
# initial-state sample and of each other. (The camera salt is the one of the first per-episode ranges, so
# configs that only randomise azimuth / elevation / distance / fovy draw the same poses as before.)
CAMERA_RNG_SALT = 0x0CA3E7A
DRIFT_RNG_SALT = 0x0D81F7
# Salt of the per-episode draws of :class:`PoseSpace` (lpaf-record's auxiliary cameras with ranges).
POSE_SPACE_RNG_SALT = 0x05EACE

# Where a drifting pose stops: inside the valid ranges, clear of their open bounds.
DRIFT_LIMITS = {
    "elevation_deg": (1.0, 89.0),
    "distance_m": (0.41, DISTANCE_RANGE_M[1]),
    "fovy_deg": (6.0, 149.0),
}

POSE_FIELDS = ("azimuth_deg", "elevation_deg", "distance_m", "fovy_deg", "target_offset_m", "roll_deg")


def _as_float(label: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{label} must be a real number, found {value!r} ({type(value).__name__})")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{label} must be a finite number, found {value}")
    return value


def check_camera_value(label: str, kind: str, value: object) -> float:
    """Validate one scalar camera parameter; returns it as float or raises ValueError.

    Args:
        label: how the message names the parameter (e.g. ``CameraPose.elevation_deg``,
            ``--env.camera_elevation``).
        kind: which range applies: ``azimuth_deg``, ``elevation_deg``, ``distance_m``, ``fovy_deg``,
            ``roll_deg`` or ``target_offset_m`` (one coordinate of the look-at offset).
        value: the value to check.
    The message names the parameter, the expected range and the value found."""
    value = _as_float(label, value)
    if kind == "azimuth_deg":
        lo, hi = AZIMUTH_RANGE_DEG
        ok, expected = lo <= value <= hi, f"[{lo:g}, {hi:g}] degrees"
    elif kind == "elevation_deg":
        lo, hi = ELEVATION_RANGE_DEG
        ok, expected = lo < value < hi, f"the open interval ({lo:g}, {hi:g}) degrees (above the table plane)"
    elif kind == "distance_m":
        lo, hi = DISTANCE_RANGE_M
        ok = lo < value <= hi
        expected = f"({lo:g}, {hi:g}] metres (nearer puts the camera inside or below the table workspace)"
    elif kind == "fovy_deg":
        lo, hi = FOVY_RANGE_DEG
        ok, expected = lo < value < hi, f"the open interval ({lo:g}, {hi:g}) degrees"
    elif kind == "roll_deg":
        lo, hi = ROLL_RANGE_DEG
        ok, expected = lo <= value <= hi, f"[{lo:g}, {hi:g}] degrees"
    elif kind == "target_offset_m":
        lim = TARGET_OFFSET_LIMIT_M
        ok = -lim <= value <= lim
        expected = f"[{-lim:g}, {lim:g}] metres (the look-at point stays on the table top)"
    else:
        raise KeyError(f"unknown camera parameter kind {kind!r}")
    if not ok:
        raise ValueError(f"{label} must be in {expected}, found {value:g}")
    return value


def _is_pair(value: object) -> bool:
    return (
        not isinstance(value, (str, bytes)) and isinstance(value, Sequence | np.ndarray) and len(value) == 2
    )


def check_target_offset(label: str, value: object) -> tuple[float, float]:
    """Validate a look-at offset ``(x, y)`` in metres, each coordinate in [-0.25, 0.25]."""
    if not _is_pair(value):
        raise ValueError(f"{label} must be a pair (x, y) of metres, found {value!r}")
    return (
        check_camera_value(f"{label}[0]", "target_offset_m", value[0]),
        check_camera_value(f"{label}[1]", "target_offset_m", value[1]),
    )


def check_camera_range(label: str, kind: str, bounds: object) -> tuple[float, float] | None:
    """Validate a per-episode randomisation range ``(lo, hi)`` of scalar camera parameter ``kind``.

    None means "no randomisation". Both bounds must be valid values and ``lo <= hi``."""
    if bounds is None:
        return None
    if not _is_pair(bounds):
        raise ValueError(f"{label} must be a pair (lo, hi) or None, found {bounds!r}")
    lo = check_camera_value(f"{label}[0]", kind, bounds[0])
    hi = check_camera_value(f"{label}[1]", kind, bounds[1])
    if lo > hi:
        raise ValueError(f"{label} must have lo <= hi, found ({lo:g}, {hi:g})")
    return (lo, hi)


def check_target_offset_radius(
    label: str, radius: object, centre: tuple[float, float] = (0.0, 0.0)
) -> float | None:
    """Validate the per-episode look-at randomisation radius (metres) around ``centre``; None = fixed.

    The whole disc must keep the look-at point on the table: ``|centre_x| + radius <= 0.25`` (and y)."""
    if radius is None:
        return None
    radius = _as_float(label, radius)
    room = TARGET_OFFSET_LIMIT_M - max(abs(centre[0]), abs(centre[1]))
    if not 0.0 <= radius <= room + 1e-12:
        raise ValueError(
            f"{label} must be in [0, {room:g}] metres (a disc around the look-at offset "
            f"({centre[0]:g}, {centre[1]:g}) that stays within +-{TARGET_OFFSET_LIMIT_M:g} m), found {radius:g}"
        )
    return radius


@dataclass(frozen=True)
class CameraPose:
    """A global camera orbiting a look-at point on the table (see module docstring).

    Args:
        azimuth_deg: angle around the look-at point, counter-clockwise seen from above; 0 = reference view;
            in [-360, 360].
        elevation_deg: angle of the line of sight above the table plane, in (0, 90).
        distance_m: distance from the look-at point, in (0.4, 5]. The default frames the whole walled
            workspace (including its corners) at every azimuth with the default fovy.
        fovy_deg: vertical field of view, in (5, 150).
        target_offset_m: the look-at point ``(x, y)`` on the table, metres from its centre, each in
            [-0.25, 0.25].
        roll_deg: rotation about the line of sight, in [-180, 180]; positive turns the camera
            counter-clockwise as seen from behind it (the picture turns clockwise).
    """

    azimuth_deg: float
    elevation_deg: float = DEFAULT_ELEVATION_DEG
    distance_m: float = DEFAULT_DISTANCE_M
    fovy_deg: float = DEFAULT_FOVY_DEG
    target_offset_m: tuple[float, float] = (0.0, 0.0)
    roll_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("azimuth_deg", "elevation_deg", "distance_m", "fovy_deg", "roll_deg"):
            object.__setattr__(
                self, name, check_camera_value(f"CameraPose.{name}", name, getattr(self, name))
            )
        object.__setattr__(
            self, "target_offset_m", check_target_offset("CameraPose.target_offset_m", self.target_offset_m)
        )

    def replace(self, **changes: Any) -> CameraPose:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def look_at(self) -> np.ndarray:
        """The look-at point ``(x, y, 0)`` in world coordinates, (3,)."""
        return TABLE_CENTRE + np.array([self.target_offset_m[0], self.target_offset_m[1], 0.0])

    def _backward_axis(self) -> np.ndarray:
        az, el = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        return np.array([math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)])

    def position(self, target: np.ndarray | None = None) -> np.ndarray:
        """Camera position in world coordinates, (3,): ``distance_m`` from the look-at point (or ``target``)."""
        target = self.look_at() if target is None else np.asarray(target, dtype=np.float64)
        return target + self.distance_m * self._backward_axis()

    def rotation_matrix(self) -> np.ndarray:
        """(3, 3) matrix whose columns are the camera's x (image right), y (image up) and z (backwards) axes
        in world coordinates; MuJoCo cameras look along their -z axis."""
        az = math.radians(self.azimuth_deg)
        z_axis = self._backward_axis()
        x_axis = np.array([math.cos(az), math.sin(az), 0.0])  # = normalize(cross(world_up, z_axis))
        y_axis = np.cross(z_axis, x_axis)
        if self.roll_deg != 0.0:  # turn the image axes about z (right-hand rule): x towards the old y
            c, s = math.cos(math.radians(self.roll_deg)), math.sin(math.radians(self.roll_deg))
            x_axis, y_axis = c * x_axis + s * y_axis, c * y_axis - s * x_axis
        return np.stack([x_axis, y_axis, z_axis], axis=1)

    def quaternion(self) -> np.ndarray:
        """MuJoCo orientation quaternion (w, x, y, z) of the camera frame, (4,)."""
        from lerobot_lpaf.envs._gl import mujoco  # the env modules' mujoco (chooses the GL backend)

        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.rotation_matrix().reshape(-1))
        return quat

    def as_dict(self) -> dict[str, Any]:
        """JSON-able dict of the pose (the offset as a list)."""
        return {
            "azimuth_deg": self.azimuth_deg,
            "elevation_deg": self.elevation_deg,
            "distance_m": self.distance_m,
            "fovy_deg": self.fovy_deg,
            "target_offset_m": list(self.target_offset_m),
            "roll_deg": self.roll_deg,
        }


def _clamp_offset(x: float, y: float) -> tuple[float, float]:
    lim = TARGET_OFFSET_LIMIT_M
    return (min(lim, max(-lim, float(x))), min(lim, max(-lim, float(y))))


@dataclass(frozen=True)
class PoseRanges:
    """Per-episode randomisation of the global camera pose; every field None = fixed pose.

    Args:
        azimuth_deg, elevation_deg, distance_m, fovy_deg, roll_deg: ``(lo, hi)``: that parameter is drawn
            uniformly in [lo, hi] instead of the fixed value.
        target_offset_radius_m: the look-at point is drawn uniformly over the disc of this radius (metres)
            around the fixed look-at offset.
    Draws come from ``numpy.random.default_rng([episode_seed, CAMERA_RNG_SALT])`` in the order azimuth,
    elevation, distance, fovy, roll, offset, each only when its range is set, so a config that randomises
    only the first four draws the same poses as before roll and offset existed."""

    azimuth_deg: tuple[float, float] | None = None
    elevation_deg: tuple[float, float] | None = None
    distance_m: tuple[float, float] | None = None
    fovy_deg: tuple[float, float] | None = None
    roll_deg: tuple[float, float] | None = None
    target_offset_radius_m: float | None = None

    @property
    def any(self) -> bool:
        return any(getattr(self, f.name) is not None for f in fields(self))

    def sample(self, base: CameraPose, episode_seed: int) -> CameraPose:
        """The pose of episode ``episode_seed``: ``base`` with the randomised parameters drawn."""
        if not self.any:
            return base
        rng = np.random.default_rng([int(episode_seed), CAMERA_RNG_SALT])
        changes: dict[str, Any] = {}
        for name in ("azimuth_deg", "elevation_deg", "distance_m", "fovy_deg", "roll_deg"):
            bounds = getattr(self, name)
            if bounds is not None:
                changes[name] = float(rng.uniform(bounds[0], bounds[1]))
        if self.target_offset_radius_m is not None:
            radius = self.target_offset_radius_m * math.sqrt(float(rng.uniform()))  # uniform over the disc
            angle = float(rng.uniform(0.0, 2 * math.pi))
            ox, oy = base.target_offset_m
            changes["target_offset_m"] = _clamp_offset(
                ox + radius * math.cos(angle), oy + radius * math.sin(angle)
            )
        return base.replace(**changes)


# A fixed value, or a closed range (lo, hi) drawn uniformly per episode.
PoseValue = float | tuple[float, float]
# The scalar fields of a pose, in the order :meth:`PoseSpace.draw` draws them (then offset x, offset y).
_SCALAR_POSE_FIELDS = ("azimuth_deg", "elevation_deg", "distance_m", "fovy_deg", "roll_deg")


def check_pose_value(label: str, kind: str, value: object) -> PoseValue:
    """Validate a pose parameter that is a fixed value or a range ``(lo, hi)`` with ``lo < hi``, each bound a
    valid value of ``kind`` (see :func:`check_camera_value`); returns it as float or a pair of floats."""
    if _is_pair(value):
        lo = check_camera_value(f"{label} (lower bound)", kind, value[0])
        hi = check_camera_value(f"{label} (upper bound)", kind, value[1])
        if not lo < hi:
            raise ValueError(
                f"{label} must be a range with lower bound < upper bound, found ({lo:g}, {hi:g}) (a fixed "
                "value is a single number)"
            )
        return (lo, hi)
    return check_camera_value(label, kind, value)


def _as_range(value: PoseValue) -> tuple[float, float]:
    return value if isinstance(value, tuple) else (value, value)


@dataclass(frozen=True)
class PoseSpace:
    """A global camera pose whose parameters are each a fixed value or a closed range ``(lo, hi)`` drawn anew
    for every episode (``lpaf-record --aux-camera``). Same fields, units and valid values as
    :class:`CameraPose`; ``target_offset_m`` is a pair whose two coordinates are each a value or a range.

    :meth:`draw` is a pure function of (episode seed, stream name): ``numpy.random.default_rng([episode_seed,
    POSE_SPACE_RNG_SALT, crc32(stream)])`` gives 7 uniform numbers, always all of them, in the order azimuth,
    elevation, distance, fovy, roll, offset x, offset y, and each ranged parameter is ``lo + u (hi - lo)``. So
    the draw does not depend on the task's initial state (the env's own generator), two streams with the same
    ranges draw different poses, and changing one range leaves the other parameters' draws as they were."""

    azimuth_deg: PoseValue
    elevation_deg: PoseValue = DEFAULT_ELEVATION_DEG
    distance_m: PoseValue = DEFAULT_DISTANCE_M
    fovy_deg: PoseValue = DEFAULT_FOVY_DEG
    target_offset_m: tuple[PoseValue, PoseValue] = (0.0, 0.0)
    roll_deg: PoseValue = 0.0

    def __post_init__(self) -> None:
        for name in _SCALAR_POSE_FIELDS:
            object.__setattr__(self, name, check_pose_value(f"PoseSpace.{name}", name, getattr(self, name)))
        offset = self.target_offset_m
        if not _is_pair(offset):
            raise ValueError(f"PoseSpace.target_offset_m must be a pair (x, y), found {offset!r}")
        checked = tuple(
            check_pose_value(f"PoseSpace.target_offset_m[{i}]", "target_offset_m", c)
            for i, c in enumerate(offset)
        )
        object.__setattr__(self, "target_offset_m", checked)

    @property
    def ranged(self) -> tuple[str, ...]:
        """The parameters drawn per episode (``target_offset_m`` when either coordinate is)."""
        out = [name for name in _SCALAR_POSE_FIELDS if isinstance(getattr(self, name), tuple)]
        if any(isinstance(c, tuple) for c in self.target_offset_m):
            out.append("target_offset_m")
        return tuple(out)

    @property
    def fixed(self) -> bool:
        """True when no parameter has a range: every episode sees the stream from :meth:`pose`."""
        return not self.ranged

    def pose(self) -> CameraPose:
        """The one pose of a fixed space. Raises ValueError when a parameter has a range."""
        if not self.fixed:
            raise ValueError(f"the pose has ranges ({', '.join(self.ranged)}): draw it per episode")
        return self._pose([0.0] * 7)

    def draw(self, episode_seed: int, stream: str) -> CameraPose:
        """The pose of stream ``stream`` in episode ``episode_seed`` (class docstring); :meth:`pose` when fixed."""
        rng = np.random.default_rng([int(episode_seed), POSE_SPACE_RNG_SALT, zlib.crc32(stream.encode())])
        return self._pose([float(u) for u in rng.uniform(size=7)])

    def _pose(self, unit: Sequence[float]) -> CameraPose:
        values = [getattr(self, name) for name in _SCALAR_POSE_FIELDS] + list(self.target_offset_m)
        drawn = []
        for value, u in zip(values, unit, strict=True):
            lo, hi = _as_range(value)
            drawn.append(lo + u * (hi - lo) if hi > lo else lo)
        az, el, dist, fovy, roll, ox, oy = drawn
        return CameraPose(az, el, dist, fovy, (ox, oy), roll)

    def ranges(self) -> dict[str, Any]:
        """The ranged parameters, JSON-able: name -> [lo, hi]; the offset as [[x lo, x hi], [y lo, y hi]] (a
        fixed coordinate as [v, v])."""
        out: dict[str, Any] = {
            name: list(getattr(self, name))
            for name in _SCALAR_POSE_FIELDS
            if isinstance(getattr(self, name), tuple)
        }
        if "target_offset_m" in self.ranged:
            out["target_offset_m"] = [list(_as_range(c)) for c in self.target_offset_m]
        return out


DRIFT_KINDS = ("random_walk", "linear")


@dataclass
class CameraDrift:
    """Motion of the global camera during an episode (all zero: none). After every env step each pose
    parameter changes by its value here: with ``kind="random_walk"`` (default) a Gaussian step of that
    standard deviation (>= 0), drawn from ``numpy.random.default_rng([episode_seed, DRIFT_RNG_SALT])`` (7
    normal draws per step: azimuth, elevation, distance, fovy, roll, offset x, offset y), so the same episode
    seed gives the same camera path; with ``kind="linear"`` exactly that signed amount (a steady pan). The
    pose stays valid: elevation stops at [1, 89] deg, distance at [0.41, 5] m, fovy at [6, 149] deg, each
    offset coordinate at +-0.25 m; azimuth and roll wrap round."""

    # "random_walk" (Gaussian steps with the standard deviations below, from the episode seed) or "linear"
    # (the values below added at every step).
    kind: str = "random_walk"
    # Azimuth change per env step, degrees.
    azimuth: float = 0.0
    # Elevation change per env step, degrees.
    elevation: float = 0.0
    # Distance change per env step, metres.
    distance: float = 0.0
    # Field-of-view change per env step, degrees.
    fovy: float = 0.0
    # Roll change per env step, degrees.
    roll: float = 0.0
    # Look-at change per env step, metres, along each of x and y.
    target_offset: float = 0.0

    @property
    def active(self) -> bool:
        return any(getattr(self, name) != 0.0 for name in _DRIFT_VALUES)


_DRIFT_VALUES = ("azimuth", "elevation", "distance", "fovy", "roll", "target_offset")


def check_drift(label: str, drift: object, cls: type, fields: tuple[str, ...]) -> Any:
    """Validate a drift dataclass ``cls`` (an instance, a mapping of its ``kind`` and ``fields``, or None = no
    drift): the kind one of ``DRIFT_KINDS``, each field a number, >= 0 for a random walk (a standard deviation).
    The camera's (:class:`CameraDrift`) and the light's (``envs.appearance.LightDrift``)."""
    if drift is None:
        return cls()
    if isinstance(drift, Mapping):
        unknown = sorted(set(drift) - {"kind", *fields})
        if unknown:
            raise ValueError(f"{label}: unknown fields {unknown}; expected some of {['kind', *fields]}")
        drift = cls(**drift)
    if not isinstance(drift, cls):
        raise ValueError(f"{label} must be a {cls.__name__}, a dict of its fields or None, found {drift!r}")
    if drift.kind not in DRIFT_KINDS:
        raise ValueError(f"{label}.kind must be one of {list(DRIFT_KINDS)}, found {drift.kind!r}")
    values = {name: _as_float(f"{label}.{name}", getattr(drift, name)) for name in fields}
    if drift.kind == "random_walk":
        for name, value in values.items():
            if value < 0:
                raise ValueError(
                    f"{label}.{name} must be >= 0 (a random walk's standard deviation per step), found {value:g}"
                )
    return cls(kind=drift.kind, **values)


def check_camera_drift(label: str, drift: object) -> CameraDrift:
    """Validate a camera drift (a CameraDrift, a mapping of its fields, or None = no drift)."""
    return check_drift(label, drift, CameraDrift, _DRIFT_VALUES)


def _wrap(value: float, half: float) -> float:
    """Bring an angle back into [-half, half] by whole turns."""
    while value > half:
        value -= 360.0
    while value < -half:
        value += 360.0
    return value


def drift_pose(pose: CameraPose, drift: CameraDrift, rng: np.random.Generator | None) -> CameraPose:
    """The pose one env step after ``pose`` under ``drift`` (``rng``: the episode's drift generator, used by
    the random walk; it draws 7 numbers per step whatever the values)."""
    if drift.kind == "random_walk":
        if rng is None:
            raise ValueError("a random-walk drift needs the episode's generator")
        unit = rng.standard_normal(7)
    else:
        unit = np.ones(7)
    steps = unit * np.array(
        [drift.azimuth, drift.elevation, drift.distance, drift.fovy, drift.roll] + [drift.target_offset] * 2
    )

    def clamp(name: str, value: float) -> float:
        lo, hi = DRIFT_LIMITS[name]
        return min(hi, max(lo, value))

    return pose.replace(
        azimuth_deg=_wrap(pose.azimuth_deg + steps[0], AZIMUTH_RANGE_DEG[1]),
        elevation_deg=clamp("elevation_deg", pose.elevation_deg + steps[1]),
        distance_m=clamp("distance_m", pose.distance_m + steps[2]),
        fovy_deg=clamp("fovy_deg", pose.fovy_deg + steps[3]),
        roll_deg=_wrap(pose.roll_deg + steps[4], ROLL_RANGE_DEG[1]),
        target_offset_m=_clamp_offset(pose.target_offset_m[0] + steps[5], pose.target_offset_m[1] + steps[6]),
    )


def drift_rng(episode_seed: int) -> np.random.Generator:
    """The drift generator of episode ``episode_seed``."""
    return np.random.default_rng([int(episode_seed), DRIFT_RNG_SALT])


def camera_frame(
    pose: CameraPose, frame: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Where ``pose`` puts a camera: position (3,) and MuJoCo quaternion (w, x, y, z) (4,).

    ``frame``: ``(origin, rotation)``, the rig's frame (look-at at its origin, the frame of this module's
    convention) in the model's world: position ``origin + rotation @ pose.position()``, orientation
    ``rotation @ pose.rotation_matrix()``. None: the rig's frame is the world (the table tasks)."""
    if frame is None:
        return pose.position(), pose.quaternion()
    from lerobot_lpaf.envs._gl import mujoco

    origin, rotation = frame
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (rotation @ pose.rotation_matrix()).reshape(-1))
    return origin + rotation @ pose.position(), quat


def apply_camera_pose(
    model: Any,
    data: Any,
    cam_id: int,
    pose: CameraPose,
    kinematics: bool = True,
    frame: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """Move camera ``cam_id`` (a camera of the world body, mode "fixed") to ``pose`` in place (``frame``: the
    rig's frame in the model's world, see :func:`camera_frame`).

    Writes ``model.cam_pos`` / ``cam_quat`` / ``cam_fovy`` and recomputes the camera frames in ``data``
    (``mj_kinematics`` + ``mj_camlight``, or with ``kinematics=False`` only ``mj_camlight``, which leaves every
    body frame as the last physics step left it); the physics state (qpos, qvel, ctrl) is not touched."""
    from lerobot_lpaf.envs._gl import mujoco

    model.cam_pos[cam_id], model.cam_quat[cam_id] = camera_frame(pose, frame)
    model.cam_fovy[cam_id] = pose.fovy_deg
    if kinematics:
        mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)


def project_points(
    cam_pos: np.ndarray, cam_mat: np.ndarray, fovy_deg: float, width: int, height: int, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Project world points into a MuJoCo camera image (pinhole model of MuJoCo's renderer).

    Args:
        cam_pos: (3,) camera position (``data.cam_xpos[i]``).
        cam_mat: (3, 3) or (9,) camera frame, columns = camera axes (``data.cam_xmat[i]``).
        fovy_deg: vertical field of view (``model.cam_fovy[i]``).
        width, height: image size in pixels.
        points: (N, 3) world points.
    Returns:
        uv: (N, 2) continuous pixel coordinates (column, row) with (0, 0) the top-left corner of the image
            and (width / 2, height / 2) its centre; depth: (N,) distance in front of the camera (> 0 when
            visible side).
    """
    rot = np.asarray(cam_mat, dtype=np.float64).reshape(3, 3)
    local = (np.atleast_2d(points) - np.asarray(cam_pos)) @ rot  # (N, 3) in camera axes
    depth = -local[:, 2]
    focal = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = width / 2 + focal * local[:, 0] / depth
        v = height / 2 - focal * local[:, 1] / depth
    return np.stack([u, v], axis=1), depth


def table_plane_corners(
    reference: CameraPose, pose: CameraPose, image_size: int, plane_z: float = float(TABLE_CENTRE[2])
) -> np.ndarray:
    """Where the table-plane points seen at the canonical points of the reference image appear in the image of
    ``pose``: the corners (normalised image coordinates, see ``lerobot_lpaf.policy.homography``) of the exact
    homography that rectifies the table plane of ``pose``'s picture onto the reference picture, (4, 2).
    ``plane_z``: the table top's height in the rig's frame (the env config's ``table_plane_z_m``).

    This uses both cameras' calibration: it is the ground truth the rectify fusion estimates without it (for
    tests and the oracle)."""
    from lerobot_lpaf.policy.homography import CANONICAL

    rot, pos = reference.rotation_matrix(), reference.position()
    focal = 0.5 * image_size / math.tan(math.radians(reference.fovy_deg) / 2)
    points = []
    for x, y in CANONICAL:  # the ray through each canonical point, to the table plane z = plane_z
        u, v = (x + 1) / 2 * image_size, (y + 1) / 2 * image_size
        ray = rot @ np.array([(u - image_size / 2) / focal, -(v - image_size / 2) / focal, -1.0])
        points.append(pos + (plane_z - pos[2]) / ray[2] * ray)
    uv, _ = project_points(
        pose.position(), pose.rotation_matrix(), pose.fovy_deg, image_size, image_size, np.array(points)
    )
    return uv / image_size * 2 - 1

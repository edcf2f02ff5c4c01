"""The global camera as our envs expose it: the ``camera_*`` fields of their LeRobot configs
(:class:`GlobalCameraFields`) and the env side (:class:`GlobalCameraRig`: the same arguments validated, the
per-episode pose draw and the drift during an episode). Used by the table tasks (``pusht3d``, ``buttons3d``) and
``metaworld_mv``; the pose maths and their MuJoCo application are :mod:`lerobot_lpaf.envs.camera`'s.

What azimuth 0 and a zero look-at offset are differs per env: each env config's docstring says it. No mujoco
import: the env configs import this module at plugin import.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from lerobot_lpaf.envs.camera import (
    DEFAULT_DISTANCE_M,
    DEFAULT_ELEVATION_DEG,
    DEFAULT_FOVY_DEG,
    CameraDrift,
    CameraPose,
    PoseRanges,
    check_camera_drift,
    check_camera_range,
    check_camera_value,
    check_target_offset,
    check_target_offset_radius,
    drift_pose,
    drift_rng,
)

# The scalar pose fields of the configs and env arguments -> the CameraPose / PoseRanges field of each (their
# ``*_range`` fields are the per-episode ranges of the same parameter).
SCALAR_CAMERA_FIELDS = {
    "camera_azimuth": "azimuth_deg",
    "camera_elevation": "elevation_deg",
    "camera_distance": "distance_m",
    "camera_fovy": "fovy_deg",
    "camera_roll": "roll_deg",
}


@dataclass
class GlobalCameraFields:
    """The global camera's fields of an env config (``--env.camera_*``), a base of the configs listed before
    ``EnvConfig`` (``class XEnvConfig(GlobalCameraFields, EnvConfig)``), so that these fields follow EnvConfig's
    own. An env with another default pose redeclares the field with its default; the config's
    ``__post_init__`` calls :meth:`check_global_camera`. The env's description (its config's docstring) says what
    azimuth 0 and the reference look-at point are."""

    # Height of the table top in the rig's frame (metres above the reference look-at point): the plane whose exact
    # homography the rectify oracle applies. Not a field (a fact of the scene); 0 for our table tasks, whose
    # look-at point is on the table.
    table_plane_z_m: ClassVar[float] = 0.0
    # Global camera azimuth around its look-at point, degrees in [-360, 360] (the full circle either way); 0 =
    # the env's reference view (its env type's description), positive = counter-clockwise seen from above.
    camera_azimuth: float = 0.0
    # Global camera elevation above the horizontal plane through its look-at point, degrees, in (0, 90).
    camera_elevation: float = DEFAULT_ELEVATION_DEG
    # Distance of the global camera from its look-at point, metres, in (0.4, 5].
    camera_distance: float = DEFAULT_DISTANCE_M
    # Vertical field of view of the global camera, degrees, in (5, 150).
    camera_fovy: float = DEFAULT_FOVY_DEG
    # Look-at point of the global camera, [x, y] metres from the env's reference look-at point (its env type's
    # description; x to the right of the azimuth-0 view, y away from its camera), each in [-0.25, 0.25]. The
    # camera orbits this point as it orbits the reference one at [0, 0] (MuJoCo's free-camera convention): an
    # offset moves the whole rig, so the scene shifts in the image.
    camera_target_offset: tuple[float, float] = (0.0, 0.0)
    # Roll of the global camera about its line of sight, degrees in [-180, 180]; 0 = image x axis horizontal,
    # positive turns the camera counter-clockwise as seen from behind it (the picture turns clockwise).
    camera_roll: float = 0.0
    # Per-episode azimuth randomisation [lo, hi] in degrees, drawn uniformly from the episode seed; None = fixed.
    camera_azimuth_range: tuple[float, float] | None = None
    # Per-episode elevation randomisation [lo, hi] in degrees; None = fixed.
    camera_elevation_range: tuple[float, float] | None = None
    # Per-episode distance randomisation [lo, hi] in metres; None = fixed.
    camera_distance_range: tuple[float, float] | None = None
    # Per-episode fovy randomisation [lo, hi] in degrees; None = fixed.
    camera_fovy_range: tuple[float, float] | None = None
    # Per-episode look-at randomisation: a radius in metres; the look-at point is drawn uniformly over the disc
    # of that radius around camera_target_offset (which must stay within +-0.25 m); None = fixed.
    camera_target_offset_range: float | None = None
    # Per-episode roll randomisation [lo, hi] in degrees; None = fixed.
    camera_roll_range: tuple[float, float] | None = None
    # Drift of the global camera during an episode (all zero = none): after every env step each pose
    # parameter moves by camera_drift.<parameter>, a Gaussian random walk with that standard deviation per
    # step (kind=random_walk, deterministic given the episode seed) or a steady change (kind=linear). E.g.
    # --env.camera_drift.azimuth=0.3 drifts the azimuth by about 0.3 * sqrt(steps) degrees.
    camera_drift: CameraDrift = field(default_factory=CameraDrift)

    def check_global_camera(self) -> None:
        """Validate the camera fields (the same checks and ranges as CameraPose, with messages naming the
        ``--env`` field); normalises the ranges, the offset and the drift in place."""
        for name, kind in SCALAR_CAMERA_FIELDS.items():
            check_camera_value(f"--env.{name}", kind, getattr(self, name))
            bounds = check_camera_range(f"--env.{name}_range", kind, getattr(self, f"{name}_range"))
            setattr(self, f"{name}_range", bounds)
        self.camera_target_offset = check_target_offset(
            "--env.camera_target_offset", self.camera_target_offset
        )
        self.camera_target_offset_range = check_target_offset_radius(
            "--env.camera_target_offset_range", self.camera_target_offset_range, self.camera_target_offset
        )
        self.camera_drift = check_camera_drift("--env.camera_drift", self.camera_drift)

    @property
    def camera_pose(self) -> CameraPose:
        """The (fixed part of the) global camera pose this config asks for."""
        return CameraPose(
            **{kind: getattr(self, name) for name, kind in SCALAR_CAMERA_FIELDS.items()},
            target_offset_m=self.camera_target_offset,
        )

    @property
    def camera_ranges(self) -> PoseRanges:
        """The per-episode randomisation this config asks for (``PoseRanges.sample(camera_pose, seed)`` is the
        pose of the episode of seed ``seed``)."""
        return PoseRanges(
            **{kind: getattr(self, f"{name}_range") for name, kind in SCALAR_CAMERA_FIELDS.items()},
            target_offset_radius_m=self.camera_target_offset_range,
        )

    def global_camera_kwargs(self) -> dict[str, Any]:
        """The camera fields as the env's ``gym.make`` keyword arguments (the same names)."""
        return {name: getattr(self, name) for name in GLOBAL_CAMERA_ARGUMENTS}


# The global camera's arguments of the envs: the names of the config fields.
GLOBAL_CAMERA_ARGUMENTS = tuple(f.name for f in dataclasses.fields(GlobalCameraFields))


class GlobalCameraRig:
    """The env side of the global camera: the fixed pose, its per-episode draw and its drift, validated from the
    env's ``camera_*`` arguments. MuJoCo-free: the env applies each pose
    (:func:`~lerobot_lpaf.envs.camera.apply_camera_pose`).

    Args:
        label: names the env in error messages (``<label>.camera_azimuth must be ...``).
        arguments: the env's arguments by name, at least every one of :data:`GLOBAL_CAMERA_ARGUMENTS`
            (an env's ``locals()`` at the start of its ``__init__``); ``camera_drift`` may be a
            :class:`~lerobot_lpaf.envs.camera.CameraDrift`, a dict of its fields or None (no drift).
    """

    def __init__(self, label: str, arguments: Mapping[str, Any]) -> None:
        missing = [name for name in GLOBAL_CAMERA_ARGUMENTS if name not in arguments]
        if missing:
            raise TypeError(f"GlobalCameraRig({label}) misses the arguments {missing}")
        # Validates every value (ValueError naming the argument, the range and the value found).
        pose = {
            kind: check_camera_value(f"{label}.{name}", kind, arguments[name])
            for name, kind in SCALAR_CAMERA_FIELDS.items()
        }
        offset = check_target_offset(f"{label}.camera_target_offset", arguments["camera_target_offset"])
        self.base_pose = CameraPose(**pose, target_offset_m=offset)
        self.ranges = PoseRanges(
            **{
                kind: check_camera_range(f"{label}.{name}_range", kind, arguments[f"{name}_range"])
                for name, kind in SCALAR_CAMERA_FIELDS.items()
            },
            target_offset_radius_m=check_target_offset_radius(
                f"{label}.camera_target_offset_range", arguments["camera_target_offset_range"], offset
            ),
        )
        self.drift = check_camera_drift(f"{label}.camera_drift", arguments["camera_drift"])
        self._drift_rng: np.random.Generator | None = None

    def episode_pose(self, episode_seed: int) -> CameraPose:
        """The pose of episode ``episode_seed`` (the per-episode draw); starts that episode's drift."""
        self._drift_rng = drift_rng(episode_seed) if self.drift.active else None
        return self.ranges.sample(self.base_pose, episode_seed)

    def drifted(self, pose: CameraPose) -> CameraPose | None:
        """The pose one env step after ``pose``, or None when the camera does not drift."""
        if not self.drift.active:
            return None
        return drift_pose(pose, self.drift, self._drift_rng)


def render_pose_views(
    poses: Mapping[str, CameraPose],
    current: CameraPose,
    set_pose: Callable[[CameraPose], None],
    render: Callable[[], np.ndarray],
) -> dict[str, np.ndarray]:
    """The current state seen from each of ``poses`` (name -> CameraPose): ``set_pose(pose)`` moves the env's
    global camera, ``render()`` takes its picture; the camera is back at ``current`` afterwards (also on an
    error). An env's ``render_global_views``."""
    views: dict[str, np.ndarray] = {}
    try:
        for name, pose in poses.items():
            if not isinstance(pose, CameraPose):
                raise TypeError(
                    f"render_global_views expects CameraPose values, found {type(pose)} for {name!r}"
                )
            set_pose(pose)
            views[name] = render()
    finally:
        set_pose(current)
    return views

"""Global-camera poses on a sphere around the table centre, and the MuJoCo maths to apply and project them.

Convention (azimuth 0 = the reference view used for training):

- World frame: x to the right of the reference view, y away from it, z up; the table top is the plane z = 0
  and its centre (gym-pusht pixel (256, 256)) is the world origin.
- ``azimuth_deg = 0``: the camera stands on the -y side of the table (in front of it) looking towards +y, so
  the image looks like gym-pusht's top-down drawing seen at an angle (pixel x to the right, pixel y down).
- Positive azimuth turns the camera counter-clockwise around the table seen from above (right-hand rule about
  +z): at +90 the camera is on the +x side looking towards -x.
- ``elevation_deg``: angle of the line of sight above the table plane (90 would be straight down).
- ``distance_m``: distance from the table centre to the camera; ``fovy_deg``: MuJoCo's vertical field of view.

The camera always looks at the table centre with the image's up direction pointing away from the table
(no roll). Poses are applied at run time by writing ``model.cam_pos`` / ``model.cam_quat`` / ``model.cam_fovy``
and recomputing camera frames (``mj_kinematics`` + ``mj_camlight``): no recompilation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

# Valid ranges (see `check_camera_value` for which bounds are open).
AZIMUTH_RANGE_DEG = (-360.0, 360.0)  # closed
ELEVATION_RANGE_DEG = (0.0, 90.0)  # open: 0 looks along the table top, 90 makes the view direction vertical
DISTANCE_RANGE_M = (0.4, 5.0)  # (open, closed]: nearer than 0.4 m the camera is inside the walled table area
FOVY_RANGE_DEG = (5.0, 150.0)  # open

# Defaults: frame the whole walled workspace, corners included, at every azimuth.
DEFAULT_ELEVATION_DEG = 55.0
DEFAULT_DISTANCE_M = 0.9
DEFAULT_FOVY_DEG = 45.0

# Vertical field of view of the wrist camera (rides on the pusher, looks ahead and down), degrees.
DEFAULT_WRIST_FOVY_DEG = 50.0

# The camera's look-at point: the table centre.
TABLE_CENTRE = np.zeros(3)


def _as_float(label: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{label} must be a real number, found {value!r} ({type(value).__name__})")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{label} must be a finite number, found {value}")
    return value


def check_camera_value(label: str, kind: str, value: object) -> float:
    """Validate one camera parameter; returns it as float or raises ValueError.

    Args:
        label: how the message names the parameter (e.g. ``CameraPose.elevation_deg``,
            ``--env.camera_elevation``).
        kind: which range applies: ``azimuth_deg``, ``elevation_deg``, ``distance_m`` or ``fovy_deg``.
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
    else:
        raise KeyError(f"unknown camera parameter kind {kind!r}")
    if not ok:
        raise ValueError(f"{label} must be in {expected}, found {value:g}")
    return value


def check_camera_range(label: str, kind: str, bounds: object) -> tuple[float, float] | None:
    """Validate a per-episode randomisation range ``(lo, hi)`` of camera parameter ``kind``.

    None means "no randomisation". Both bounds must be valid values and ``lo <= hi``."""
    if bounds is None:
        return None
    if isinstance(bounds, (str, bytes)) or not isinstance(bounds, Sequence | np.ndarray) or len(bounds) != 2:
        raise ValueError(f"{label} must be a pair (lo, hi) or None, found {bounds!r}")
    lo = check_camera_value(f"{label}[0]", kind, bounds[0])
    hi = check_camera_value(f"{label}[1]", kind, bounds[1])
    if lo > hi:
        raise ValueError(f"{label} must have lo <= hi, found ({lo:g}, {hi:g})")
    return (lo, hi)


@dataclass(frozen=True)
class CameraPose:
    """A global camera on a sphere around the table centre, looking at it (see module docstring).

    Args:
        azimuth_deg: angle around the table, counter-clockwise seen from above; 0 = reference view.
        elevation_deg: angle of the line of sight above the table plane, in (0, 90).
        distance_m: distance from the table centre, in (0.4, 5]. The default frames the whole walled
            workspace (including its corners) at every azimuth with the default fovy.
        fovy_deg: vertical field of view, in (5, 150).
    """

    azimuth_deg: float
    elevation_deg: float = DEFAULT_ELEVATION_DEG
    distance_m: float = DEFAULT_DISTANCE_M
    fovy_deg: float = DEFAULT_FOVY_DEG

    def __post_init__(self) -> None:
        for name in ("azimuth_deg", "elevation_deg", "distance_m", "fovy_deg"):
            object.__setattr__(
                self, name, check_camera_value(f"CameraPose.{name}", name, getattr(self, name))
            )

    def replace(self, **changes: float) -> CameraPose:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def position(self, target: np.ndarray = TABLE_CENTRE) -> np.ndarray:
        """Camera position in world coordinates, (3,)."""
        az, el = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        direction = np.array([math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)])
        return np.asarray(target, dtype=np.float64) + self.distance_m * direction

    def rotation_matrix(self) -> np.ndarray:
        """(3, 3) matrix whose columns are the camera's x (image right), y (image up) and z (backwards) axes
        in world coordinates; MuJoCo cameras look along their -z axis."""
        az, el = math.radians(self.azimuth_deg), math.radians(self.elevation_deg)
        z_axis = np.array([math.cos(el) * math.sin(az), -math.cos(el) * math.cos(az), math.sin(el)])
        x_axis = np.array([math.cos(az), math.sin(az), 0.0])  # = normalize(cross(world_up, z_axis))
        y_axis = np.cross(z_axis, x_axis)
        return np.stack([x_axis, y_axis, z_axis], axis=1)

    def quaternion(self) -> np.ndarray:
        """MuJoCo orientation quaternion (w, x, y, z) of the camera frame, (4,)."""
        from lerobot_lpaf.envs._gl import mujoco  # the env modules' mujoco (chooses the GL backend)

        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.rotation_matrix().reshape(-1))
        return quat


def apply_camera_pose(model: Any, data: Any, cam_id: int, pose: CameraPose) -> None:
    """Move camera ``cam_id`` (a camera of the world body, mode "fixed") to ``pose`` in place.

    Writes ``model.cam_pos`` / ``cam_quat`` / ``cam_fovy`` and recomputes the camera frames in ``data``
    (``mj_kinematics`` + ``mj_camlight``); the physics state (qpos, qvel, ctrl) is not touched."""
    from lerobot_lpaf.envs._gl import mujoco

    model.cam_pos[cam_id] = pose.position()
    model.cam_quat[cam_id] = pose.quaternion()
    model.cam_fovy[cam_id] = pose.fovy_deg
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

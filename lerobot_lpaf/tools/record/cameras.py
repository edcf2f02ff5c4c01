"""``lpaf-record --aux-camera``: auxiliary global cameras at any pose, fixed or drawn per episode from ranges.

Spelling (one option per camera, repeatable)::

    --aux-camera NAME:az=45,el=65,dist=1.0,fovy=40,offset=0.03/-0.02,roll=5     a fixed pose
    --aux-camera NAME:az=-90..90,el=35..75                                       drawn per episode

``az`` azimuth (deg), ``el`` elevation (deg), ``dist`` distance (m), ``fovy`` field of view (deg), ``roll`` (deg)
and ``offset`` the look-at point ``x/y`` (m) mean what :class:`~lerobot_lpaf.envs.camera.CameraPose`'s fields
mean. A value ``lo..hi`` is a range: every episode draws its own value, uniformly, from the episode seed and
the stream (:meth:`~lerobot_lpaf.envs.camera.PoseSpace.draw`, independent of the task's initial state). A key
left out is the reference camera's (its azimuth, ``--elevation`` / ``--distance`` / ``--fovy``, no offset, no
roll). The stream is stored as ``observation.images.global_<NAME>``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from lerobot_lpaf.tools.record.settings import REFERENCE_KEY

if TYPE_CHECKING:
    from lerobot_lpaf.envs.camera import PoseSpace

OPTION = "--aux-camera"
# Short key -> CameraPose field.
POSE_KEYS = {
    "az": "azimuth_deg",
    "el": "elevation_deg",
    "dist": "distance_m",
    "fovy": "fovy_deg",
    "offset": "target_offset_m",
    "roll": "roll_deg",
}
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_]*")
EXAMPLE = "high:az=45,el=65,dist=1.0,fovy=40,offset=0.03/-0.02,roll=5 or orbit:az=-90..90,el=35..75"


def aux_camera_key(name: str) -> str:
    """Feature key of the auxiliary camera ``NAME``: ``observation.images.global_<NAME>``."""
    return f"{REFERENCE_KEY}_{name}"


def _value(label: str, raw: str) -> float | tuple[float, float]:
    """A number, or a range ``lo..hi`` (two numbers)."""
    parts = raw.split("..")
    if len(parts) > 2:
        raise ValueError(f"{label}: expected a number or a range lo..hi, found {raw!r}")
    out = []
    for part in parts:
        try:
            number = float(part)
        except ValueError:
            raise ValueError(f"{label}: expected a number or a range lo..hi, found {raw!r}") from None
        if not math.isfinite(number):
            raise ValueError(f"{label}: expected finite numbers, found {raw!r}")
        out.append(number)
    return out[0] if len(out) == 1 else (out[0], out[1])


def parse_aux_camera(text: str, defaults: Mapping[str, float]) -> tuple[str, PoseSpace]:
    """Parse one ``--aux-camera`` value (module docstring) into (stream key, pose space).

    Args:
        text: ``NAME:key=value,...``.
        defaults: the reference camera's ``azimuth_deg``, ``elevation_deg``, ``distance_m`` and ``fovy_deg``,
            for the keys left out.
    Raises:
        ValueError: naming the option, the camera, the bad value and what is allowed (the camera module's own
            range checks).
    """
    from lerobot_lpaf.envs.camera import PoseSpace, check_pose_value

    name, sep, body = text.strip().partition(":")
    name = name.strip()
    if not sep or not NAME_PATTERN.fullmatch(name):
        raise ValueError(
            f"{OPTION}: expected NAME:KEY=VALUE,... with NAME of letters, digits and _ (e.g. {EXAMPLE}), "
            f"found {text!r}"
        )
    values: dict[str, Any] = {}
    for item in (part.strip() for part in body.split(",")):
        if not item:
            continue
        key, eq, raw = (s.strip() for s in item.partition("="))
        if not eq or key not in POSE_KEYS:
            raise ValueError(
                f"{OPTION} {name}: unknown or malformed {item!r}; expected KEY=VALUE with KEY one of "
                f"{', '.join(POSE_KEYS)} (e.g. {EXAMPLE})"
            )
        field = POSE_KEYS[key]
        if field in values:
            raise ValueError(f"{OPTION} {name}: {key} is given twice in {text!r}")
        label = f"{OPTION} {name}: {key}"
        if field == "target_offset_m":
            coords = raw.split("/")
            if len(coords) != 2:
                raise ValueError(
                    f"{label}: expected x/y in metres, each a number or a range lo..hi (e.g. offset=0.03/-0.02 "
                    f"or offset=-0.05..0.05/0), found {raw!r}"
                )
            values[field] = tuple(
                check_pose_value(f"{label} {axis}", field, _value(f"{label} {axis}", c.strip()))
                for axis, c in zip("xy", coords, strict=True)
            )
        else:
            values[field] = check_pose_value(label, field, _value(label, raw))
    space = PoseSpace(**{**dict(defaults), **values})
    return aux_camera_key(name), space


def parse_aux_cameras(texts: Sequence[str], defaults: Mapping[str, float]) -> dict[str, PoseSpace]:
    """Every ``--aux-camera`` value, stream key -> pose space, in the order given.

    Raises:
        ValueError: a bad value (:func:`parse_aux_camera`), a name given twice, or a fixed pose that is the
            reference camera's own.
    """
    from lerobot_lpaf.envs.camera import CameraPose

    reference = CameraPose(**defaults)
    out: dict[str, PoseSpace] = {}
    for text in texts:
        key, space = parse_aux_camera(text, defaults)
        if key in out:
            raise ValueError(f"{OPTION}: the name {key[len(REFERENCE_KEY) + 1 :]!r} is given twice ({key})")
        if space.fixed and space.pose() == reference:
            raise ValueError(f"{OPTION} {text!r}: this is the reference camera's pose already")
        out[key] = space
    return out

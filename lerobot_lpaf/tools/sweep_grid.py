"""The viewpoint grid of ``lpaf-sweep``: grid options, viewpoints and the env configs that look from them."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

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


@dataclass(frozen=True)
class Viewpoint:
    """A global-camera viewpoint; ``elevation_deg=None`` keeps the env config's elevation."""

    azimuth_deg: float
    elevation_deg: float | None = None

    @property
    def name(self) -> str:
        az = f"az{self.azimuth_deg:+g}"
        return az if self.elevation_deg is None else f"{az}_el{self.elevation_deg:g}"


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

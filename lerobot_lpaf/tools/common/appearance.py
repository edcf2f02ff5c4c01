"""The ``--appearance SPEC`` option of ``lpaf-record`` and ``lpaf-sweep``: the scene's appearance (lights, colours,
distractor objects; :mod:`lerobot_lpaf.envs.appearance`), fixed, drawn per episode from ranges, and drifting.

Spelling: that of :func:`~lerobot_lpaf.envs.appearance.parse_appearance_spec`, repeatable, e.g.::

    --appearance light_intensity=0.3..1.2,n_distractors=0..3 --appearance drift.light_intensity=0.02

It sets the env config fields ``appearance``, ``appearance_ranges`` and ``light_drift`` (what ``lerobot-eval``'s
``--env.appearance.*``, ``--env.appearance_ranges.*`` and ``--env.light_drift.*`` set). A bad spec raises
ValueError naming ``--appearance``, the key, the allowed range and the value found.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

from lerobot_lpaf.envs.appearance import (
    _KINDS,
    APPEARANCE_FIELDS,
    APPEARANCE_OPTION,
    LIGHT_DRIFT_FIELDS,
    Appearance,
    AppearanceSpec,
    LightDrift,
    parse_appearance_spec,
)

# How a comparison or a report names today's scene.
DEFAULT_APPEARANCE_TEXT = "none (today's scene)"

APPEARANCE_HELP = (
    "the scene's appearance, KEY=VALUE items separated by commas (repeatable): KEY one of "
    f"{', '.join(APPEARANCE_FIELDS)} (intensities are factors of today's light in [0, 3], colours r/g/b each in "
    "[0, 1], light azimuth / elevation in degrees (elevation 90 = straight down, today's), n_distractors an int "
    "in [0, 8]); a value lo..hi is drawn anew for every episode from its seed (the same draws for every run); "
    "drift.<light field>=X changes that light by a random walk of std X per step (drift.kind=linear: by X per "
    "step). E.g. --appearance light_intensity=0.3..1.2,n_distractors=0..3 --appearance drift.light_intensity=0.02. "
    "Default: today's scene."
)


def add_appearance_option(parser: argparse.ArgumentParser | Any, extra_help: str = "") -> None:
    """Add ``--appearance SPEC`` (repeatable, ``dest="appearance"``, default None) to ``parser`` (or a group)."""
    parser.add_argument(
        APPEARANCE_OPTION,
        dest="appearance",
        action="append",
        default=None,
        metavar="SPEC",
        help=APPEARANCE_HELP + (" " + extra_help if extra_help else ""),
    )


def parse_appearance_option(texts: Sequence[str] | None) -> AppearanceSpec:
    """The AppearanceSpec of the ``--appearance`` options given (None or none: the default appearance).

    Raises:
        ValueError: naming ``--appearance``, the key, the allowed range and the value found.
    """
    return parse_appearance_spec(list(texts or []), APPEARANCE_OPTION)


def _spell(kind: str, value: Any) -> str:
    if kind == "rgb":
        return "/".join(repr(float(c)) for c in value)
    if kind == "count":
        return str(int(value))
    return repr(float(value))


def format_appearance_spec(spec: AppearanceSpec) -> str:
    """``spec`` in the option's spelling, canonical (fields in the order of ``APPEARANCE_FIELDS``, only what
    differs from today's scene), e.g. ``light_intensity=0.3..1.2,n_distractors=0..3,drift.light_intensity=0.02``;
    an empty string for the default. :func:`parse_appearance_option` of it gives ``spec`` back (a fixed value of
    a field that is also ranged is left out: the range replaces it in every episode)."""
    default, items = Appearance(), []
    for name in APPEARANCE_FIELDS:
        kind, bounds = _KINDS[name], getattr(spec.ranges, name)
        if bounds is not None:
            items.append(f"{name}={_spell(kind, bounds[0])}..{_spell(kind, bounds[1])}")
        elif getattr(spec.appearance, name) != getattr(default, name):
            items.append(f"{name}={_spell(kind, getattr(spec.appearance, name))}")
    if spec.drift.active:
        if spec.drift.kind != LightDrift().kind:
            items.append(f"drift.kind={spec.drift.kind}")
        items += [
            f"drift.{name}={getattr(spec.drift, name)!r}"
            for name in LIGHT_DRIFT_FIELDS
            if getattr(spec.drift, name) != 0.0
        ]
    return ",".join(items)


def describe_appearance(spec: AppearanceSpec) -> str:
    """:func:`format_appearance_spec`, or ``none (today's scene)`` for the default."""
    return format_appearance_spec(spec) or DEFAULT_APPEARANCE_TEXT


def spec_from_dict(data: Mapping[str, Any] | None) -> AppearanceSpec:
    """The AppearanceSpec of :meth:`AppearanceSpec.as_dict` (as stored in a recording log); None or {}: the
    default appearance."""
    data = dict(data or {})
    return AppearanceSpec(
        appearance=data.get("appearance"), ranges=data.get("ranges"), drift=data.get("drift")
    )


def env_appearance_is_default(env_cfg: Any) -> bool:
    """True when ``env_cfg`` shows today's scene: no appearance change, no range, no drift (also for an env
    config without the appearance fields)."""
    from lerobot_lpaf.envs.configs import APPEARANCE_NEUTRAL_ENV_VALUES

    return all(
        getattr(env_cfg, name, neutral) == neutral for name, neutral in APPEARANCE_NEUTRAL_ENV_VALUES.items()
    )


def with_appearance(env_cfg: Any, spec: AppearanceSpec) -> Any:
    """A copy of ``env_cfg`` with the appearance ``spec`` (``env_cfg`` itself when the spec is the default).

    Raises:
        ValueError: the env config has no appearance fields, or already sets them (``--env.appearance*`` /
            ``--env.light_drift.*``): one spelling at a time.
    """
    if spec.is_default:
        return env_cfg
    kwargs = spec.env_config_kwargs()
    names = {f.name for f in dataclasses.fields(env_cfg)}
    missing = sorted(set(kwargs) - names)
    if missing:
        raise ValueError(
            f"{APPEARANCE_OPTION}: env type {env_cfg.type!r} has no appearance fields {missing}; it needs an "
            "env with the lerobot-lpaf appearance (pusht3d, buttons3d)"
        )
    if not env_appearance_is_default(env_cfg):
        raise ValueError(
            f"{APPEARANCE_OPTION} and --env.appearance.* / --env.appearance_ranges.* / --env.light_drift.* both "
            "set the appearance: give it one way"
        )
    return dataclasses.replace(env_cfg, **kwargs)


def episode_appearances(env_cfg: Any, seeds: Sequence[int]) -> list[dict[str, Any]] | None:
    """The appearance each episode of ``seeds`` starts with in ``env_cfg`` (what the env draws at reset: the
    same ``AppearanceRanges.sample``), JSON-able; None when the env draws no appearance per episode."""
    ranges = getattr(env_cfg, "appearance_ranges", None)
    if ranges is None or not ranges.any:
        return None
    return [{"seed": int(s), **ranges.sample(env_cfg.appearance, int(s)).as_dict()} for s in seeds]

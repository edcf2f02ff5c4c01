"""Processor pipelines of the ``lpaf_adapter`` policy: the base policy's own, with the auxiliary streams added.

The adapter feeds the base exactly what the base's processors make of an observation (its normalisation, its
tokenizer, its image steps). The only change is in the normalizer: the auxiliary camera streams are normalised
too, **with the reference camera's statistics**, since at deployment a moved camera's image arrives under the
reference key and gets the reference's statistics.

lerobot-train calls :func:`make_lpaf_adapter_pre_post_processors_from_pretrained` whenever the policy config has
a ``pretrained_path``: on the first run that is the base checkpoint (its saved pipelines, with lerobot's device,
``rename_map`` and normalizer overrides), later the adapter checkpoint itself; lerobot-eval does the same.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch
from lerobot.processor import load_pretrained_policy_processors

from .configuration_lpaf_adapter import LpafAdapterConfig


def reference_stats_for_auxiliary(
    config: LpafAdapterConfig, stats: dict[str, dict[str, Any]] | None
) -> dict[str, dict[str, Any]] | None:
    """``stats`` with every auxiliary stream given the reference stream's statistics (a copy; None stays None)."""
    if not stats or config.reference_image_key not in stats:
        return stats
    out = dict(stats)
    for key in config.auxiliary_image_keys or []:
        out[key] = copy.deepcopy(stats[config.reference_image_key])
    return out


def _with_reference_stats(
    config: LpafAdapterConfig, overrides: dict[str, Any] | None
) -> dict[str, Any] | None:
    """Normalizer overrides whose ``stats`` give the auxiliary streams the reference's statistics."""
    if not overrides or "normalizer_processor" not in overrides:
        return overrides
    overrides = dict(overrides)
    norm = dict(overrides["normalizer_processor"])
    if norm.get("stats"):
        norm["stats"] = reference_stats_for_auxiliary(config, norm["stats"])
    overrides["normalizer_processor"] = norm
    return overrides


def make_lpaf_adapter_pre_post_processors(
    config: LpafAdapterConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
    dataset_meta: Any | None = None,
) -> tuple[Any, Any]:
    """New pipelines from the base type's own processor factory, on the adapter's features (the base's + the
    auxiliary streams), with the auxiliary streams normalised with the reference's statistics."""
    from lerobot.policies.factory import make_pre_post_processors

    base_cfg = copy.copy(config.base_policy_config())
    base_cfg.input_features = dict(config.input_features or {})
    base_cfg.output_features = dict(config.output_features or {})
    return make_pre_post_processors(
        base_cfg, dataset_stats=reference_stats_for_auxiliary(config, dataset_stats)
    )


def make_lpaf_adapter_pre_post_processors_from_pretrained(
    *,
    config: LpafAdapterConfig,
    pretrained_path: str | Path,
    revision: str | None,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None,
    dataset_meta: Any | None,
    preprocessor_overrides: dict[str, Any] | None,
    postprocessor_overrides: dict[str, Any] | None,
    preprocessor_config_filename: str,
    postprocessor_config_filename: str,
) -> tuple[Any, Any]:
    """The pipelines saved at ``pretrained_path`` (the base's on the first run, then the adapter's) with
    lerobot's overrides, the normalizer's auxiliary streams on the reference's statistics."""
    return load_pretrained_policy_processors(
        pretrained_path,
        revision=revision,
        preprocessor_overrides=_with_reference_stats(config, preprocessor_overrides),
        postprocessor_overrides=postprocessor_overrides,
        preprocessor_config_filename=preprocessor_config_filename,
        postprocessor_config_filename=postprocessor_config_filename,
        trust_remote_code=config.trust_remote_code,
    )

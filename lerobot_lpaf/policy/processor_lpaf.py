"""Processor pipelines of the lpaf policy and its offline task tokenizer.

Pre-processing: rename -> add batch dim -> :class:`LpafTaskTokenizerStep` -> device -> normalize.
Post-processing: unnormalize -> cpu. The four default step names (``rename_observations_processor``,
``device_processor``, ``normalizer_processor``, ``unnormalizer_processor``) are kept so that lerobot-train
fine-tuning and lerobot-eval can override them.

The tokenizer needs no download: the task string (``complementary_data["task"]``, which lerobot-train takes
from the dataset and lerobot-eval from the env's ``task_description``) is lower-cased, split into words, and
each word hashed (CRC32, stable across processes) into ``vocab_size - 1`` ids; id 0 is padding.
"""

from __future__ import annotations

import logging
import re
import zlib
from dataclasses import dataclass, field
from typing import Any

import torch
from lerobot.configs import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.lerobot_types import EnvTransition, TransitionKey
from lerobot.processor import (
    NormalizerProcessorStep,
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStepRegistry,
    make_default_policy_processor_steps,
    make_policy_processor_pipelines,
)
from lerobot.utils.constants import OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS

from .configuration_lpaf import LpafConfig

_WORD = re.compile(r"[a-z0-9]+")


def task_words(text: str) -> tuple[str, ...]:
    """The words of a task string as the tokenizer reads them (lower case, letters and digits)."""
    return tuple(_WORD.findall(text.lower()))


def hash_words(text: str, vocab_size: int, max_length: int) -> tuple[list[int], list[bool]]:
    """Word ids (padded with 0 to ``max_length``) and the mask of real words for one task string."""
    ids = [1 + zlib.crc32(w.encode()) % (vocab_size - 1) for w in task_words(text)][:max_length]
    mask = [True] * len(ids) + [False] * (max_length - len(ids))
    return ids + [0] * (max_length - len(ids)), mask


@ProcessorStepRegistry.register("lpaf_task_tokenizer")
@dataclass
class LpafTaskTokenizerStep(ObservationProcessorStep):
    """Adds ``observation.language.tokens`` (B, L) int64 and ``observation.language.attention_mask`` (B, L)
    bool from the task string(s) of the transition. A transition without a task gets an all-padding row
    (the policy then sees an empty instruction) and a one-time warning.

    Attributes:
        vocab_size: Hashed vocabulary size (id 0 = padding).
        max_length: Words kept per task (padded / truncated).
        task_key: Key of the task in the complementary data.
    """

    vocab_size: int = 1024
    max_length: int = 16
    task_key: str = "task"
    _warned: bool = field(default=False, init=False, repr=False)

    def _tasks(self, transition: EnvTransition, batch_size: int) -> list[str]:
        comp = transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}
        task = comp.get(self.task_key)
        if task is None:
            if not self._warned:
                logging.warning("lpaf_task_tokenizer: no task in the transition; using an empty instruction.")
                self._warned = True
            return [""] * batch_size
        if isinstance(task, str):
            return [task] * batch_size
        if isinstance(task, (list, tuple)) and all(isinstance(t, str) for t in task):
            return list(task)
        raise TypeError(f"task must be a string or a list of strings, found {type(task).__name__}: {task!r}")

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        batch_size = next(
            (v.shape[0] for v in observation.values() if isinstance(v, torch.Tensor) and v.ndim), 1
        )
        rows = [
            hash_words(t, self.vocab_size, self.max_length) for t in self._tasks(self.transition, batch_size)
        ]
        new = dict(observation)
        new[OBS_LANGUAGE_TOKENS] = torch.tensor([r[0] for r in rows], dtype=torch.long)
        new[OBS_LANGUAGE_ATTENTION_MASK] = torch.tensor([r[1] for r in rows], dtype=torch.bool)
        return new

    def get_config(self) -> dict[str, Any]:
        return {"vocab_size": self.vocab_size, "max_length": self.max_length, "task_key": self.task_key}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        obs = features[PipelineFeatureType.OBSERVATION]
        for key in (OBS_LANGUAGE_TOKENS, OBS_LANGUAGE_ATTENTION_MASK):
            obs.setdefault(key, PolicyFeature(type=FeatureType.LANGUAGE, shape=(self.max_length,)))
        return features


def make_lpaf_pre_post_processors(
    config: LpafConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
    dataset_meta: Any | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Pre/post-processing pipelines of the lpaf policy (see module docstring).

    ``dataset_meta`` is accepted for lerobot's factory; the camera roles are resolved by the policy.
    """
    steps = make_default_policy_processor_steps(config, dataset_stats)
    # The auxiliary streams (training only) are normalised like the inference cameras.
    normalize = NormalizerProcessorStep(
        features={**config.input_features, **config.auxiliary_features, **config.output_features},
        norm_map=config.normalization_mapping,
        stats=dataset_stats,
    )
    input_steps = [
        steps.rename_observations,
        steps.add_batch_dim,
        LpafTaskTokenizerStep(vocab_size=config.language_vocab_size, max_length=config.language_max_tokens),
        steps.to_device,
        normalize,
    ]
    return make_policy_processor_pipelines(
        input_steps=input_steps, output_steps=[steps.unnormalize, steps.to_cpu]
    )

"""Configuration of the ``lpaf_adapter`` policy: an LPAF fusion module inserted into a policy you already have.

``lpaf_adapter`` wraps an existing checkpoint of an in-tree LeRobot policy (ACT, Diffusion Policy, SmolVLA, pi0,
pi0.5) trained on the reference camera. A fusion module (:mod:`lerobot_lpaf.policy.fusion`) goes between the
base's vision encoder and the rest of it (the default, ``rectify``, also resamples the reference camera's image
onto the reference view before the encoder), and trains in the two LPAF stages that follow the base's own
training:

2. ``training_stage="fusion"``: the base is frozen; the fusion learns to map the encoder features of an auxiliary
   view onto the reference-view features of the same frames (alignment loss, auxiliary views added by the
   ``curriculum``, as in ``lpaf``'s stage 2).
3. ``training_stage="joint"``: fusion + base train on the base's own loss with auxiliary views substituted for
   the reference image (the base's parameters train as its own recipe trains them; ``freeze_base``: fusion only).

The first run (``--policy.type=lpaf_adapter --policy.base_policy_path=<base>``) reads the base's config and
weights; the saved checkpoint holds both (``base_config`` and the weights under ``base.``), so that later
stages, ``lerobot-eval --policy.path`` and ``from_pretrained`` never read ``base_policy_path`` again.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import draccus
from lerobot.configs import NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.optim import AdamWConfig

from lerobot_lpaf.policy.configuration_fusion import FusionFields, check_choice

# lpaf's stages 2 and 3 (their index in lpaf's TRAINING_STAGES goes into the curriculum_position buffer).
ADAPTER_STAGES = ("fusion", "joint")
# The base policy types whose vision encoder the adapter knows how to hook (see vision_sites.py).
SUPPORTED_BASE_TYPES = ("act", "diffusion", "smolvla", "pi0", "pi05")
# Fields of a base config that make its constructor download pretrained weights, and the value that does not
# (the adapter's checkpoint holds every weight): torchvision ImageNet backbones of ACT / Diffusion Policy.
NO_DOWNLOAD_OVERRIDES = {
    "act": {"pretrained_backbone_weights": None},
    "diffusion": {"pretrained_backbone_weights": None},
}
PLACEHOLDER_PREFIX = "MISSING"


@PreTrainedConfig.register_subclass("lpaf_adapter")
@dataclass
class LpafAdapterConfig(FusionFields, PreTrainedConfig):
    """Configuration of the LPAF adapter: a base policy checkpoint + a fusion module on its vision features.

    Every field is documented by the comment above it; ``lerobot-train --policy.type=lpaf_adapter --help`` shows
    them. The fusion and multi-view fields are inherited from :class:`FusionFields`, shared with ``lpaf`` (:class:`~lerobot_lpaf.policy.LpafConfig`).
    """

    # The policy to adapt: a local checkpoint folder (.../pretrained_model) or a Hub id of an in-tree LeRobot
    # policy (act, diffusion, smolvla, pi0, pi05) trained on the reference camera. Read by the first adapter run
    # only: its config and weights are then saved inside the adapter's checkpoint.
    base_policy_path: str | None = None
    # The base policy's config.json as saved in this checkpoint (filled in when the base is first wrapped; do not
    # set it by hand).
    base_config: dict[str, Any] | None = None

    # Fusion module of the reference camera: rectify (ours, the default: a small CNN predicts the homography that
    # maps the reference camera's image, as the base's vision encoder receives it, onto the reference view, refined
    # photometrically against the mean reference image; the image is resampled before the encoder, then a
    # per-token MLP on its features), warp, mlp, mixer, attention, affine or none (on the encoder's features only;
    # see lerobot_lpaf.policy.fusion).
    fusion_type: str = "rectify"
    # Stage joint: loss = base loss + alignment_weight x alignment (0: the base's own loss only).
    alignment_weight: float = 0.0

    # fusion (stage 2: base frozen, alignment loss) or joint (stage 3: the base's loss through the fusion).
    training_stage: str = "fusion"
    # Stage joint: train the fusion module only (the base stays frozen).
    freeze_base: bool = False
    # The base's image feature that the auxiliary views replace (names after --rename_map). None: the base's
    # image feature that the dataset's meta/lpaf_cameras.json calls the reference, else the base's only image
    # feature.
    reference_image_key: str | None = None
    # Image features of the auxiliary global cameras (training only). None: lpaf_cameras.json.
    auxiliary_image_keys: list[str] | None = None
    # Azimuth (deg) of each auxiliary camera, in the order of auxiliary_image_keys. None: lpaf_cameras.json.
    auxiliary_view_angles: list[float] | None = None
    # Azimuth (deg) of the reference camera. None: lpaf_cameras.json, else 0.
    reference_view_angle: float | None = None
    # The auxiliary streams' features, kept out of ``input_features`` in config.json (which then lists only what
    # the base needs at inference, what lerobot-eval checks against the simulator).
    auxiliary_features: dict[str, PolicyFeature] = field(default_factory=dict)
    # Normalisation mode per feature type: the base's (copied from it when it is wrapped).
    normalization_mapping: dict[str, NormalizationMode] = field(default_factory=dict)

    # Learning rate. None: 1e-3 in stage fusion, the base's own preset in stage joint.
    optimizer_lr: float | None = None
    # AdamW weight decay (stage fusion; stage joint uses the base's optimizer preset).
    optimizer_weight_decay: float = 1e-4
    # Gradient clipping norm (stage fusion).
    optimizer_grad_clip_norm: float = 10.0

    def __post_init__(self) -> None:
        super().__post_init__()
        self.split_auxiliary_features()
        if self.base_config is None and self.has_base_path and self.pretrained_path is None:
            # The first run from a base checkpoint is a fine-tune of it for lerobot-train: it loads the base's
            # processors (with --rename_map, which LeRobot only accepts with a pretrained checkpoint) and names
            # the base as the model card's base model. LpafAdapterPolicy.from_pretrained tells the two apart.
            self.pretrained_path = Path(self.base_policy_path)
        try:
            self._check_fields()
        except ValueError as err:
            logging.getLogger(__name__).error(f"invalid lpaf_adapter policy config: {err}")
            raise

    def _check_fields(self) -> None:
        self.check_fusion_fields(self.fusion_type)
        self.check_multiview_fields()
        self.check_augmentation_fields(self.fusion_type)
        check_choice("training_stage", self.training_stage, ADAPTER_STAGES)
        if self.alignment_weight < 0:
            raise ValueError(f"`alignment_weight` must be >= 0, found {self.alignment_weight}.")
        if self.base_config is not None and self.base_config.get("type") not in SUPPORTED_BASE_TYPES:
            raise ValueError(unsupported_base_message(self.base_config.get("type")))

    @property
    def has_base_path(self) -> bool:
        """Whether ``base_policy_path`` names a checkpoint (not unset, not the stage config's placeholder)."""
        return bool(self.base_policy_path) and not str(self.base_policy_path).startswith(PLACEHOLDER_PREFIX)

    # ------------------------------------------------------------------------------------------------------
    # The base's config
    # ------------------------------------------------------------------------------------------------------
    def base_policy_config(self) -> PreTrainedConfig:
        """The base policy's config: decoded from ``base_config`` when this checkpoint holds it, else read from
        ``base_policy_path`` (cached). The adapter's device goes to the base too."""
        cached = self.__dict__.get("_base_cfg")
        if cached is not None:
            return cached
        if self.base_config is not None:
            cfg = decode_policy_config(self.base_config)
        elif self.has_base_path:
            cfg = PreTrainedConfig.from_pretrained(self.base_policy_path)
            if cfg.type == "lpaf_adapter":
                raise ValueError(
                    f"base_policy_path={self.base_policy_path} is an lpaf_adapter checkpoint: continue it with "
                    "--policy.path=<that checkpoint> instead of wrapping it again."
                )
            if cfg.type not in SUPPORTED_BASE_TYPES:
                raise ValueError(unsupported_base_message(cfg.type))
        else:
            raise ValueError(
                "lpaf_adapter needs the policy to adapt: pass --policy.base_policy_path=<checkpoint folder or Hub "
                "id of an act, diffusion, smolvla, pi0 or pi05 policy trained on the reference camera>."
            )
        cfg.device = self.device
        self.__dict__["_base_cfg"] = cfg
        return cfg

    # ------------------------------------------------------------------------------------------------------
    # What lerobot asks of a policy config (most of it is the base's)
    # ------------------------------------------------------------------------------------------------------
    @property
    def observation_delta_indices(self) -> list[int] | None:
        return self.base_policy_config().observation_delta_indices

    @property
    def action_delta_indices(self) -> list[int] | None:
        return self.base_policy_config().action_delta_indices

    @property
    def reward_delta_indices(self) -> list[int] | None:
        return self.base_policy_config().reward_delta_indices

    def get_optimizer_preset(self) -> Any:
        """Stage fusion: AdamW (lr 1e-3 unless ``optimizer_lr``); stage joint: the base's own optimizer preset
        (its learning rate replaced by ``optimizer_lr`` when set)."""
        if self.training_stage == "fusion":
            return AdamWConfig(
                lr=1e-3 if self.optimizer_lr is None else self.optimizer_lr,
                weight_decay=self.optimizer_weight_decay,
                grad_clip_norm=self.optimizer_grad_clip_norm,
            )
        preset = copy.deepcopy(self.base_policy_config().get_optimizer_preset())
        if self.optimizer_lr is not None:
            preset.lr = self.optimizer_lr
        return preset

    def get_scheduler_preset(self) -> Any:
        """Stage fusion: constant learning rate; stage joint: the base's own scheduler preset."""
        if self.training_stage == "fusion":
            return None
        return copy.deepcopy(self.base_policy_config().get_scheduler_preset())

    def validate_features(self) -> None:
        if self.base_config is None and not self.has_base_path:
            self.base_policy_config()  # raises the "pass --policy.base_policy_path" error
        if self.action_feature is None:
            raise ValueError(f"lpaf_adapter needs an 'action' output feature, found {self.output_features}.")

    # ------------------------------------------------------------------------------------------------------
    # Auxiliary streams: out of input_features in config.json, in them while training (as for lpaf)
    # ------------------------------------------------------------------------------------------------------
    def split_auxiliary_features(self) -> None:
        """Move the auxiliary streams from ``input_features`` to ``auxiliary_features``."""
        for key in self.auxiliary_image_keys or []:
            if key in (self.input_features or {}):
                self.auxiliary_features[key] = self.input_features.pop(key)

    def merge_auxiliary_features(self) -> None:
        """Move the auxiliary streams back into ``input_features`` (what lerobot-train's normalizer reads)."""
        if self.auxiliary_features:
            self.input_features = {**(self.input_features or {}), **self.auxiliary_features}
            self.auxiliary_features = {}

    def _save_pretrained(self, save_directory: Path) -> None:
        saved = copy.copy(self)
        saved.input_features = dict(self.input_features or {})
        saved.auxiliary_features = dict(self.auxiliary_features)
        saved.split_auxiliary_features()
        PreTrainedConfig._save_pretrained(saved, save_directory)


def unsupported_base_message(base_type: str | None) -> str:
    return (
        f"lpaf_adapter cannot adapt a {base_type!r} policy: it inserts the fusion after a vision encoder it knows, "
        f"and supports the base policy types {list(SUPPORTED_BASE_TYPES)}."
    )


def encode_policy_config(cfg: PreTrainedConfig) -> dict[str, Any]:
    """A policy config as its config.json holds it (with its ``type``), for ``base_config``."""
    encoded = draccus.encode(cfg, PreTrainedConfig)
    encoded.pop("trust_remote_code", None)
    encoded["pretrained_path"] = None  # the adapter's checkpoint holds the weights
    return encoded


def decode_policy_config(encoded: dict[str, Any]) -> PreTrainedConfig:
    """Rebuild a policy config from :func:`encode_policy_config`'s dict (its ``type`` picks the class)."""
    data = dict(encoded)
    policy_type = data.pop("type", None)
    if policy_type not in SUPPORTED_BASE_TYPES:
        raise ValueError(unsupported_base_message(policy_type))
    data.pop("trust_remote_code", None)
    return draccus.decode(PreTrainedConfig.get_choice_class(policy_type), data)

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

from lerobot_lpaf.policy.configuration_lpaf import (
    ALIGNMENT_LOSSES,
    CURRICULA,
    FUSION_TYPES,
    check_rectify_checks,
)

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


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"`{name}` must be one of {list(allowed)}, found {value!r}.")


@PreTrainedConfig.register_subclass("lpaf_adapter")
@dataclass
class LpafAdapterConfig(PreTrainedConfig):
    """Configuration of the LPAF adapter: a base policy checkpoint + a fusion module on its vision features.

    Every field is documented by the comment above it; ``lerobot-train --policy.type=lpaf_adapter --help`` shows
    them. The fusion fields mean what they mean for ``lpaf`` (:class:`~lerobot_lpaf.policy.LpafConfig`).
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
    # Hidden size of the mlp fusion (also inside warp and rectify), of the mixer's channel-mixing MLP and of the
    # attention fusion's q/k/v.
    fusion_hidden_dim: int = 64
    # Hidden size of the mixer's token-mixing MLP.
    fusion_token_hidden_dim: int = 64
    # warp and rectify fusions: hidden size of the pose predictor's head (warp: the turn predictor; rectify: the
    # corner regressor).
    fusion_pose_hidden_dim: int = 32
    # warp fusion: candidate turns over the full circle that the stage-2 search tries (36: every 10 deg).
    fusion_search_angles: int = 36
    # warp and rectify fusions: weight of the pose loss (the turn predictor's, the corner regressor's) in stage
    # fusion and in stage joint (warp: only when alignment_weight > 0, times alignment_weight; rectify: always).
    fusion_pose_weight: float = 1.0
    # warp fusion: the turn predictor also learns from the inputs resampled by a random extra turn of up to this
    # many degrees (0: off).
    fusion_pose_augment_deg: float = 45.0
    # rectify fusion: side (pixels) of the image its corner regressor and photometric refinement read (the
    # reference camera's image as the base's encoder receives it, in the base's normalisation, area-resized).
    fusion_rectify_size: int = 48
    # rectify fusion: channels of the regressor's convolutions.
    fusion_rectify_width: int = 32
    # rectify fusion: starting turns (evenly spaced over the full circle) of the training-time photometric
    # alignment that finds where each auxiliary camera's view lands in the reference view.
    fusion_align_starts: int = 8
    # rectify fusion: the regressor also learns from synthetic views (training images warped by a random
    # homography turned by up to this many degrees, scaled, shifted and skewed; 0: off).
    fusion_rectify_turn_deg: float = 180.0
    # rectify fusion: Levenberg-Marquardt iterations (at most; they stop when converged) of the refinement of an
    # estimate from one frame against the mean reference image (a running mean over stages fusion and joint, saved
    # with the checkpoint), at half fusion_rectify_size, from the regressor's corners: zero-mean normalised
    # cross-correlation, blind to the light's gain and bias (0: the regressor alone, unchecked).
    fusion_refine_iters: int = 30
    # rectify fusion, inference: iterations of a re-fit of each batch row's kept corners from themselves (the
    # camera stays put within an episode; reset() forgets them). 0: estimate every prediction anew.
    fusion_track_iters: int = 5
    # --- rectify fusion: confidence check and the cost of tracking (issue 21; see LpafConfig). Checkpoints
    # saved without these fields load with these defaults. ---
    # The least ZNCC score a fit needs to be trusted (else: the kept corners, the regressor's, the identity).
    fusion_min_score: float = 0.5
    # Inference: predictions between two re-fits of the kept corners while their score holds (0: only when it
    # drops).
    fusion_track_every: int = 20
    # Inference: re-fit the kept corners when their score falls this much below their first score after a fit.
    fusion_track_drop: float = 0.03
    # --- end of the rectify confidence/tracking block ---
    # Alignment loss between the base's reference-view features and the fused auxiliary-view features: cos or mse.
    alignment_loss: str = "cos"
    # Stage joint: loss = base loss + alignment_weight x alignment (0: the base's own loss only).
    alignment_weight: float = 0.0

    # fusion (stage 2: base frozen, alignment loss) or joint (stage 3: the base's loss through the fusion).
    training_stage: str = "fusion"
    # Stage joint: train the fusion module only (the base stays frozen).
    freeze_base: bool = False
    # Share of samples that are reference/reference pairs (the fusion stays the identity on the reference view).
    reference_pair_prob: float = 0.2
    # How auxiliary views enter: progressive (groups by increasing |azimuth - reference azimuth|) or one_pass.
    curriculum: str = "progressive"
    # Optimizer steps between adding the next group of auxiliary views (progressive curriculum).
    curriculum_steps_per_view: int = 500
    # Seed of the per-sample view choice (combined with stage and step: a resumed run draws the same views).
    multiview_seed: int = 0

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
        _check_choice("fusion_type", self.fusion_type, FUSION_TYPES)
        if (
            self.fusion_rectify_size < 16
            or self.fusion_rectify_width < 1
            or self.fusion_align_starts < 1
            or not 0 <= self.fusion_rectify_turn_deg <= 180
            or self.fusion_refine_iters < 0
            or self.fusion_track_iters < 0
            or self.fusion_pose_weight < 0
        ):
            raise ValueError(
                "rectify fusion settings: fusion_rectify_size must be >= 16, fusion_rectify_width >= 1, "
                "fusion_align_starts >= 1, fusion_rectify_turn_deg in [0, 180], fusion_refine_iters >= 0, "
                f"fusion_track_iters >= 0 and fusion_pose_weight >= 0, found {self.fusion_rectify_size}, "
                f"{self.fusion_rectify_width}, {self.fusion_align_starts}, {self.fusion_rectify_turn_deg}, "
                f"{self.fusion_refine_iters}, {self.fusion_track_iters} and {self.fusion_pose_weight}."
            )
        check_rectify_checks(self)
        _check_choice("alignment_loss", self.alignment_loss, ALIGNMENT_LOSSES)
        _check_choice("training_stage", self.training_stage, ADAPTER_STAGES)
        _check_choice("curriculum", self.curriculum, CURRICULA)
        if not 0.0 <= self.reference_pair_prob <= 1.0:
            raise ValueError(f"`reference_pair_prob` must be in [0, 1], found {self.reference_pair_prob}.")
        if self.curriculum_steps_per_view < 1:
            raise ValueError(
                f"`curriculum_steps_per_view` must be >= 1, found {self.curriculum_steps_per_view}."
            )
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

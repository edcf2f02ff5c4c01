"""Configuration of the ``lpaf`` policy (VLA-LPAF: Lightweight Perspective-Adaptive Fusion).

One config class describes the model *and* the training stage it is being trained in. The three stages of the
paper are three runs of ``lerobot-train`` that differ only by a few fields of this config
(``training_stage``, learning rate, curriculum) and chain through ``--policy.path``:

1. ``training_stage="action"``: action loss on the reference global view (+ wrist cameras); the fusion module
   exists but is the identity (zero-initialised) and is not trained.
2. ``training_stage="fusion"``: only the fusion module trains, with the alignment loss between the encoder
   tokens of the reference view and the fused tokens of an auxiliary view of the same instant; auxiliary
   views are added progressively by angular distance to the reference (``curriculum``).
3. ``training_stage="joint"``: action loss through the fusion module on auxiliary/reference views plus
   ``alignment_weight`` x alignment loss; the policy trains too unless ``freeze_policy``.

Stage-dependent settings live here (and not in a processor step) because this config is replaced at each
stage and travels in ``config.json``, whereas the processor pipeline of stage 1 is reloaded as is by stage 2.
"""

from __future__ import annotations

import copy
import logging
from dataclasses import dataclass, field
from pathlib import Path

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.optim import AdamWConfig

from lerobot_lpaf.policy.configuration_fusion import (
    ALIGNMENT_LOSSES,
    CURRICULA,
    FUSION_TYPES,
    FusionFields,
    check_choice,
)

__all__ = [
    "ACTION_HEADS",
    "ALIGNMENT_LOSSES",
    "CURRICULA",
    "FUSION_TYPES",
    "TRAINING_STAGES",
    "VISION_STEMS",
    "LpafConfig",
]

TRAINING_STAGES = ("action", "fusion", "joint")
VISION_STEMS = ("patch", "conv")
ACTION_HEADS = ("l1", "flow")


@PreTrainedConfig.register_subclass("lpaf")
@dataclass
class LpafConfig(FusionFields, PreTrainedConfig):
    """Configuration of the LPAF policy: a small CNN/ViT encoder, a lightweight fusion module over the visual
    tokens, a hashed-word language embedding and an ACT-style action-chunk decoder.

    Every field is documented by the comment above it; ``lerobot-train --policy.type=lpaf --help`` shows them.
    The fusion module's and the multi-view stages' fields are inherited from :class:`FusionFields` (shared with ``lpaf_adapter``).
    """

    # Observation steps given to the policy (only 1 is supported: no observation history).
    n_obs_steps: int = 1
    # Future actions predicted per model call (the action chunk).
    chunk_size: int = 10
    # Actions of each chunk executed before the model is queried again (1..chunk_size).
    n_action_steps: int = 10
    # Normalisation mode per feature type (VISUAL, STATE, ACTION), used by the normalizer steps.
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.MEAN_STD,
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    # Total stride of the built-in encoder: one token per patch (image height and width must be divisible by it;
    # 8 gives a 12x12 token grid at 96x96, fine enough to find small objects).
    vision_patch_size: int = 8
    # Stem of the built-in encoder: `conv` (4x4 patchify then 3x3 convolutions with the same total stride) or
    # `patch` (one patch-size convolution, the classic ViT). The default conv stem with vision_depth=0 is a small
    # CNN; a patchify ViT from scratch does not learn to localise here (examples/probe_button_localisation.py).
    vision_stem: str = "conv"
    # Token width of the built-in encoder.
    vision_width: int = 128
    # Pre-norm transformer blocks after the stem (0: a plain CNN encoder, the default: fastest to train on a CPU).
    vision_depth: int = 0
    # Attention heads of the encoder's transformer blocks (must divide vision_width).
    vision_heads: int = 4
    # Hidden size of the encoder blocks' MLP, as a multiple of vision_width.
    vision_mlp_ratio: float = 2.0
    # Pretrained timm encoder instead of the built-in one: a timm model name (weights from timm's cache), an
    # hf-hub:org/name id, a local timm directory (config.json + weights) or a local weights file
    # (.safetensors/.pth/.bin; then set vision_timm_model). Needs the extra `pip install
    # 'lerobot_policy_lpaf[pretrained]'` (timm). None: the built-in encoder, trained from scratch.
    vision_pretrained: str | None = None
    # timm architecture name when vision_pretrained is a local weights file (e.g. vit_tiny_patch16_224).
    vision_timm_model: str | None = None
    # Keep the vision encoder frozen in every stage. None: frozen with a pretrained encoder (as in the
    # paper), trained from scratch otherwise (a random encoder must learn in stage 1).
    freeze_vision_encoder: bool | None = None

    # Width of the policy (decoder, language, state and projected visual tokens).
    dim_model: int = 128
    # Attention heads of the action decoder (must divide dim_model).
    n_heads: int = 4
    # Hidden size of the action decoder's feed-forward layers.
    dim_feedforward: int = 256
    # Transformer decoder layers of the action head (its queries are conditioned on language and state, so one
    # layer can already attend to the named object).
    n_decoder_layers: int = 1
    # Dropout in the action decoder.
    dropout: float = 0.0
    # Add a learned linear map of the (normalised) state to every action of the chunk, starting as the identity
    # when state and action have the same size (the lerobot_lpaf envs: pusher position and pusher target), so
    # that the head starts by predicting the move from where the pusher is, as a delta action would, instead of
    # the absolute target (examples/docs/pusht3d_diagnosis.md). Needs observation.state.
    action_state_skip: bool = False
    # Action head: `l1` regresses the chunk (ACT's L1 loss without the VAE; where demonstrations are multimodal it
    # predicts the average of the modes), `flow` samples it from a conditional rectified flow (flow matching, as
    # pi0), which keeps the modes apart at flow_steps decoder passes per model call
    # (examples/docs/pusht3d_diagnosis.md, section 12).
    action_head: str = "l1"
    # Euler steps of the flow head at inference (action_head='flow'): one decoder pass each.
    flow_steps: int = 10
    # Size of the hashed word vocabulary of the task tokenizer (id 0 is padding).
    language_vocab_size: int = 1024
    # Words of the task kept by the tokenizer (padded / truncated).
    language_max_tokens: int = 16

    # Fusion over the concatenated global + wrist encoder tokens, all starting as the identity: mlp (the
    # paper: LLaVA-style per-token 2-layer MLP), mixer (MLP-Mixer block: token- and channel-mixing, can move
    # information between patch positions with one fixed map), attention (ours: input-dependent token routing,
    # queries with a learned per-position offset), warp (ours: predicts the camera's turn and resamples the
    # global token grid with a learned homography of it, then the per-token MLP), rectify (ours: predicts the
    # homography that maps the global image onto the reference view, resamples the image with it before the
    # encoder, then the per-token MLP), affine (per-channel scale+shift, FTM baseline), none.
    fusion_type: str = "mlp"
    # Weight of the alignment loss in stage joint (loss = action + alignment_weight * alignment).
    alignment_weight: float = 1.0

    # action (stage 1: action loss on the reference view), fusion (stage 2: only the fusion trains, alignment
    # loss) or joint (stage 3: action + alignment). fusion and joint need --policy.path=<previous stage>.
    training_stage: str = "action"
    # Stage joint: train only the fusion module (the paper's "w/ freeze" ablation).
    freeze_policy: bool = False
    # Stage action: train on a random global stream (reference or auxiliary) per sample instead of the
    # reference view (the DiffusionVLA multi-view data-mixing baseline).
    view_mixing: bool = False
    # The global-camera augmentation and the one-camera mode (global_view_augment .. single_camera_jitter) are
    # fields of FusionFields, shared with lpaf_adapter.

    # Image feature of the reference global camera. None: lpaf_cameras.json, else the first image feature.
    reference_image_key: str | None = None
    # Image features of the auxiliary global cameras (training only, absent at inference). None:
    # lpaf_cameras.json, else none.
    auxiliary_image_keys: list[str] | None = None
    # The auxiliary streams' features as saved in config.json, out of ``input_features``, which then lists what
    # the policy needs at inference (lerobot-eval checks it against the simulator). A policy built from the
    # config moves them back into ``input_features`` so that lerobot-train normalises them in every stage.
    auxiliary_features: dict[str, PolicyFeature] = field(default_factory=dict)
    # Image features always fed next to the global view (wrist and other extra cameras). None: every image
    # feature that is neither the reference nor auxiliary.
    wrist_image_keys: list[str] | None = None
    # Azimuth (deg) of each auxiliary camera, in the order of auxiliary_image_keys. None: lpaf_cameras.json;
    # views without a known angle form the last curriculum group.
    auxiliary_view_angles: list[float] | None = None
    # Azimuth (deg) of the reference camera. None: lpaf_cameras.json, else 0.
    reference_view_angle: float | None = None
    # Task strings of the training dataset(s), filled in by training (up to 256; None: not known). At
    # inference a task that is none of them logs a warning: is the policy run in another env?
    training_tasks: list[str] | None = None
    # Whether the training dataset showed the lerobot_lpaf envs' scene with the landmark (``landmark`` in its
    # meta/lpaf_record.json), filled in by training; None: not known (not recorded by lpaf-record, or stages
    # trained on datasets of both scenes). lpaf-sweep warns when its --env.landmark differs.
    training_landmark: bool | None = None

    # AdamW learning rate.
    optimizer_lr: float = 3e-4
    # AdamW weight decay.
    optimizer_weight_decay: float = 1e-4
    # Gradient clipping norm.
    optimizer_grad_clip_norm: float = 10.0

    def __post_init__(self) -> None:
        super().__post_init__()
        # Checkpoints of lerobot_lpaf 0.1 on LeRobot 0.6 listed the auxiliary streams among input_features.
        self.split_auxiliary_features()
        if self.auxiliary_view_angles == [] and self.auxiliary_image_keys:
            self.auxiliary_view_angles = None  # saved by a stage 1 without auxiliary cameras: not known
        try:
            self._check_fields()
        except ValueError as err:
            # lerobot's CLI parser (draccus) replaces a ValueError raised here by "Couldn't instantiate class
            # LpafConfig using the given arguments", so the reason is logged too, where the user sees it.
            logging.getLogger(__name__).error(f"invalid lpaf policy config: {err}")
            raise

    def _check_fields(self) -> None:
        """Raise ValueError naming the first field whose value is not allowed."""
        self.check_fusion_fields(self.fusion_type)
        self.check_multiview_fields()
        check_choice("training_stage", self.training_stage, TRAINING_STAGES)
        check_choice("vision_stem", self.vision_stem, VISION_STEMS)
        check_choice("action_head", self.action_head, ACTION_HEADS)
        if self.flow_steps < 1:
            raise ValueError(
                f"`flow_steps` (the flow head's Euler steps) must be >= 1, found {self.flow_steps}."
            )
        if self.vision_stem == "conv" and self.vision_pretrained is None and self.vision_patch_size % 4:
            raise ValueError(
                "the conv stem (vision_stem='conv') starts with a 4x4 patchify convolution: the conv stem needs a "
                f"patch size divisible by 4, found vision_patch_size={self.vision_patch_size} (or use "
                "vision_stem='patch')."
            )
        if self.n_obs_steps != 1:
            raise ValueError(f"`n_obs_steps` must be 1 (no observation history), found {self.n_obs_steps}.")
        if not 1 <= self.n_action_steps <= self.chunk_size:
            raise ValueError(
                f"`n_action_steps` must be in [1, chunk_size={self.chunk_size}], found {self.n_action_steps}."
            )
        if self.vision_width % self.vision_heads or self.dim_model % self.n_heads:
            raise ValueError(
                f"widths must be divisible by the head counts: vision_width={self.vision_width} / "
                f"vision_heads={self.vision_heads}, dim_model={self.dim_model} / n_heads={self.n_heads}."
            )
        self.check_augmentation_fields(self.fusion_type)
        if self.view_mixing and self.training_stage != "action":
            raise ValueError(
                "`view_mixing` is the stage-1 data-mixing baseline and needs training_stage='action', "
                f"found training_stage={self.training_stage!r}."
            )
        if (
            self.auxiliary_view_angles is not None
            and self.auxiliary_image_keys is not None
            and len(self.auxiliary_view_angles) != len(self.auxiliary_image_keys)
        ):
            raise ValueError(
                f"`auxiliary_view_angles` needs one angle per auxiliary key: {len(self.auxiliary_image_keys)} "
                f"keys {self.auxiliary_image_keys}, found {len(self.auxiliary_view_angles)} angles "
                f"{self.auxiliary_view_angles}. Pass --policy.auxiliary_view_angles='[<azimuth deg>, ...]' "
                "with one azimuth per key, or --policy.auxiliary_view_angles=null to take them from the "
                "dataset's meta/lpaf_cameras.json (views without a known angle form the last curriculum group)."
            )

    @property
    def vision_frozen(self) -> bool:
        """Whether the vision encoder is frozen (resolves ``freeze_vision_encoder=None``)."""
        if self.freeze_vision_encoder is None:
            return self.vision_pretrained is not None
        return self.freeze_vision_encoder

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        """Check the image features against the camera roles (call after the roles are resolved)."""
        images = self.stream_features
        if not images:
            raise ValueError(
                "The lpaf policy needs at least one image feature (observation.images.*) among its inputs, "
                f"found input features {sorted(self.input_features or {})}."
            )
        configured = {"reference_image_key": [self.reference_image_key] if self.reference_image_key else []}
        configured["auxiliary_image_keys"] = list(self.auxiliary_image_keys or [])
        configured["wrist_image_keys"] = list(self.wrist_image_keys or [])
        for name, keys in configured.items():
            missing = [k for k in keys if k not in images]
            if missing:
                raise ValueError(
                    f"`{name}` names image features the dataset does not have: {missing}. "
                    f"Image features found: {sorted(images)}."
                )
        global_keys = configured["reference_image_key"] + configured["auxiliary_image_keys"]
        shapes = {k: tuple(images[k].shape) for k in global_keys}
        if len(set(shapes.values())) > 1:
            raise ValueError(
                f"All global camera streams (reference + auxiliary) must have the same image size, found {shapes}."
            )
        if self.vision_pretrained is None and self.vision_stem == "patch":
            for key, ft in images.items():
                _, h, w = ft.shape
                if h % self.vision_patch_size or w % self.vision_patch_size:
                    raise ValueError(
                        f"Image {key} of size {h}x{w} is not divisible by vision_patch_size="
                        f"{self.vision_patch_size}: choose a patch size that divides both."
                    )
        if self.action_feature is None:
            raise ValueError(
                f"The lpaf policy needs an 'action' output feature, found {self.output_features}."
            )
        if self.action_state_skip and self.robot_state_feature is None:
            raise ValueError(
                "`action_state_skip` adds the state to the predicted actions and needs an observation.state "
                f"input, found input features {sorted(self.input_features or {})}."
            )

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None

    @property
    def state_feature_dim(self) -> int:
        """Size of ``observation.state`` (0 when the policy has no state input)."""
        ft = self.robot_state_feature
        return ft.shape[0] if ft is not None else 0

    @property
    def stream_features(self) -> dict[str, PolicyFeature]:
        """Every camera stream: the inference image inputs and the training-only auxiliary streams."""
        images = {k: ft for k, ft in (self.input_features or {}).items() if ft.type is FeatureType.VISUAL}
        return {**images, **self.auxiliary_features}

    @property
    def visual_keys(self) -> list[str]:
        return list(self.stream_features)

    def split_auxiliary_features(self) -> None:
        """Move the auxiliary streams (``auxiliary_image_keys``) from ``input_features`` to ``auxiliary_features``."""
        for key in self.auxiliary_image_keys or []:
            if key in (self.input_features or {}):
                self.auxiliary_features[key] = self.input_features.pop(key)

    def merge_auxiliary_features(self) -> None:
        """Move the auxiliary streams back into ``input_features`` (what lerobot-train's normalizer reads)."""
        if self.auxiliary_features:
            self.input_features = {**(self.input_features or {}), **self.auxiliary_features}
            self.auxiliary_features = {}

    def _save_pretrained(self, save_directory: Path) -> None:
        """Write config.json with the auxiliary streams split out of ``input_features`` (see the field)."""
        saved = copy.copy(self)
        saved.input_features = dict(self.input_features or {})
        saved.auxiliary_features = dict(self.auxiliary_features)
        saved.split_auxiliary_features()
        PreTrainedConfig._save_pretrained(saved, save_directory)

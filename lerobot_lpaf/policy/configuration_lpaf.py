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

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PreTrainedConfig
from lerobot.optim import AdamWConfig

FUSION_TYPES = ("mlp", "mixer", "affine", "none")
ALIGNMENT_LOSSES = ("cos", "mse")
TRAINING_STAGES = ("action", "fusion", "joint")
CURRICULA = ("progressive", "one_pass")


def _check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"`{name}` must be one of {list(allowed)}, found {value!r}.")


@PreTrainedConfig.register_subclass("lpaf")
@dataclass
class LpafConfig(PreTrainedConfig):
    """Configuration of the LPAF policy: a small ViT encoder, a lightweight fusion module over the visual
    tokens, a hashed-word language embedding and an ACT-style action-chunk decoder.

    Args:
        n_obs_steps: Number of observation steps given to the policy (only 1 is supported).
        chunk_size: Number of future actions predicted per model call (the action chunk).
        n_action_steps: Number of actions of each chunk executed before the model is queried again
            (<= chunk_size).
        normalization_mapping: Normalisation mode per feature type (VISUAL, STATE, ACTION); used by the
            normalizer / unnormalizer steps of the processor pipelines.

        vision_patch_size: Patch size of the built-in ViT (image height and width must be divisible by it).
        vision_width: Token width of the built-in ViT.
        vision_depth: Number of pre-norm transformer blocks of the built-in ViT.
        vision_heads: Attention heads of the built-in ViT (must divide vision_width).
        vision_mlp_ratio: Hidden size of the ViT blocks' MLP as a multiple of vision_width.
        vision_pretrained: Pretrained vision encoder loaded with timm instead of the built-in ViT: a timm model
            name (``vit_tiny_patch16_224.augreg_in21k``, weights from timm's cache), an ``hf-hub:org/name`` id,
            a local directory holding a timm ``config.json`` + weights, or a local weights file
            (``.safetensors`` / ``.pth`` / ``.bin``, then ``vision_timm_model`` names the architecture).
            Needs the optional extra ``pip install 'lerobot_policy_lpaf[pretrained]'`` (timm). None: the
            built-in ViT from scratch.
        vision_timm_model: timm architecture name when ``vision_pretrained`` is a local weights file.
        freeze_vision_encoder: Keep the vision encoder frozen in every stage. None: True with a pretrained
            encoder (the paper freezes its ViT), False from scratch (a random encoder must learn in stage 1).

        dim_model: Width of the policy (decoder, language, state and projected visual tokens).
        n_heads: Attention heads of the action decoder.
        dim_feedforward: Hidden size of the action decoder's feed-forward layers.
        n_decoder_layers: Number of transformer decoder layers of the action head.
        dropout: Dropout in the action decoder.
        language_vocab_size: Size of the hashed word vocabulary of the task tokenizer (id 0 is padding).
        language_max_tokens: Number of words of the task kept by the tokenizer (padded / truncated).

        fusion_type: Fusion module applied to the concatenated global + wrist encoder tokens. ``mlp``: the
            paper's LLaVA-style per-token two-layer MLP; ``mixer``: an MLP-Mixer block (token- and
            channel-mixing, can move information between patch positions); ``affine``: per-channel scale and
            shift (FTM baseline); ``none``: identity (no fusion). All start as the identity.
        fusion_hidden_dim: Hidden size of the ``mlp`` fusion and of the ``mixer`` channel-mixing MLP.
        fusion_token_hidden_dim: Hidden size of the ``mixer`` token-mixing MLP.
        alignment_loss: Alignment loss between reference tokens and fused auxiliary tokens (paper eq. 4):
            ``cos`` (1 - cosine similarity per token, averaged; the paper's best) or ``mse``.
        alignment_weight: Weight of the alignment loss in stage ``joint`` (total = action + w x alignment).

        training_stage: ``action`` (stage 1), ``fusion`` (stage 2) or ``joint`` (stage 3); see module
            docstring. ``fusion`` and ``joint`` need a checkpoint (``--policy.path``).
        freeze_policy: In stage ``joint``, train only the fusion module (the paper's "w/ freeze" ablation).
        view_mixing: In stage ``action``, train on a random global stream (reference or auxiliary) per sample
            instead of the reference view: the DiffusionVLA multi-view data-mixing baseline.
        reference_pair_prob: Share of stage fusion/joint samples whose input is the reference view itself,
            so that the fusion stays the identity on the reference view.
        curriculum: How auxiliary views enter stages fusion/joint: ``progressive`` (groups of views by
            increasing |azimuth - reference azimuth|, e.g. +-45 then +-90) or ``one_pass`` (all at once).
        curriculum_steps_per_view: Optimizer steps between adding the next group of auxiliary views
            (``progressive`` only).
        multiview_seed: Seed of the per-sample view choice (combined with the stage and step, so a run and
            its resumption draw the same views).

        reference_image_key: Image feature of the reference global camera. None: from the dataset's
            ``meta/lpaf_cameras.json``, else the first image feature.
        auxiliary_image_keys: Image features of the auxiliary global cameras (training only; absent at
            inference). None: from ``lpaf_cameras.json``, else none.
        wrist_image_keys: Image features always given to the policy next to the global view (wrist and other
            extra cameras). None: from ``lpaf_cameras.json``, else every image feature that is neither the
            reference nor auxiliary.
        auxiliary_view_angles: Azimuth (degrees) of each auxiliary camera, in the order of
            ``auxiliary_image_keys``. None: from ``lpaf_cameras.json``; views without an angle form the last
            curriculum group.
        reference_view_angle: Azimuth (degrees) of the reference camera. None: from ``lpaf_cameras.json``,
            else 0.

        optimizer_lr: AdamW learning rate (lerobot-train's policy preset).
        optimizer_weight_decay: AdamW weight decay.
        optimizer_grad_clip_norm: Gradient clipping norm.
    """

    # Inputs / outputs.
    n_obs_steps: int = 1
    chunk_size: int = 10
    n_action_steps: int = 10
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.MEAN_STD,
            "STATE": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    # Vision encoder.
    vision_patch_size: int = 12
    vision_width: int = 128
    vision_depth: int = 3
    vision_heads: int = 4
    vision_mlp_ratio: float = 2.0
    vision_pretrained: str | None = None
    vision_timm_model: str | None = None
    freeze_vision_encoder: bool | None = None

    # Policy (language, state, action head).
    dim_model: int = 128
    n_heads: int = 4
    dim_feedforward: int = 256
    n_decoder_layers: int = 2
    dropout: float = 0.0
    language_vocab_size: int = 1024
    language_max_tokens: int = 16

    # Fusion.
    fusion_type: str = "mlp"
    fusion_hidden_dim: int = 64
    fusion_token_hidden_dim: int = 64
    alignment_loss: str = "cos"
    alignment_weight: float = 1.0

    # Training stage and multi-view data.
    training_stage: str = "action"
    freeze_policy: bool = False
    view_mixing: bool = False
    reference_pair_prob: float = 0.2
    curriculum: str = "progressive"
    curriculum_steps_per_view: int = 500
    multiview_seed: int = 0

    # Camera roles (None = auto from the dataset's lpaf_cameras.json).
    reference_image_key: str | None = None
    auxiliary_image_keys: list[str] | None = None
    wrist_image_keys: list[str] | None = None
    auxiliary_view_angles: list[float] | None = None
    reference_view_angle: float | None = None

    # Optimizer preset.
    optimizer_lr: float = 3e-4
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 10.0

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_choice("fusion_type", self.fusion_type, FUSION_TYPES)
        _check_choice("alignment_loss", self.alignment_loss, ALIGNMENT_LOSSES)
        _check_choice("training_stage", self.training_stage, TRAINING_STAGES)
        _check_choice("curriculum", self.curriculum, CURRICULA)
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
        if not 0.0 <= self.reference_pair_prob <= 1.0:
            raise ValueError(f"`reference_pair_prob` must be in [0, 1], found {self.reference_pair_prob}.")
        if self.curriculum_steps_per_view < 1:
            raise ValueError(
                f"`curriculum_steps_per_view` must be >= 1, found {self.curriculum_steps_per_view}."
            )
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
                f"keys {self.auxiliary_image_keys}, found {len(self.auxiliary_view_angles)} angles."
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
        images = self.image_features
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
        if self.vision_pretrained is None:
            for key, ft in images.items():
                _, h, w = ft.shape
                if h % self.vision_patch_size or w % self.vision_patch_size:
                    raise ValueError(
                        f"Image {key} of size {h}x{w} is not divisible by vision_patch_size="
                        f"{self.vision_patch_size}: choose a patch size that divides both."
                    )
        if self.action_feature is None:
            raise ValueError(f"The lpaf policy needs an 'action' output feature, found {self.output_features}.")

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
    def visual_keys(self) -> list[str]:
        return [k for k, ft in (self.input_features or {}).items() if ft.type is FeatureType.VISUAL]

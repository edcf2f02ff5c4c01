"""The ``lpaf_adapter`` policy: an LPAF fusion module inside a policy you already have.

Per observation (ACT shown; the other bases are alike, see :mod:`lerobot_lpaf.adapter.vision_sites`)::

    reference image ─ base vision encoder ─ fusion ─ rest of the base (projection, transformer, head) ─ actions
     (from any view)   (B, C, h, w) = (B, N, D) tokens   (B, N, D)

The fusion runs on the reference camera's features only (wrist and other cameras of the base are untouched),
at inference on whatever image arrives under the reference key, as ``lpaf``'s fusion does. The ``rectify``
fusion (the default) also resamples the reference camera's rows of the images the encoder receives, with the
homography its corner regressor predicts (refined photometrically against the mean reference image, and tracked
between inference calls until :meth:`LpafAdapterPolicy.reset`), through a forward pre-hook on the encoder::

    reference image ─ (base's own preprocessing) ─ rectify ─ base vision encoder ─ fusion MLP ─ rest of the base

It starts as the identity, so the adapter acts exactly as the base until it is trained:

- stage ``fusion`` (2): the base is frozen and in eval mode. Per step, the base's forward runs up to its
  encoder on the reference view (the target) and on the selected view (reference or auxiliary, drawn by lpaf's
  :class:`~lerobot_lpaf.multiview.transform.MultiviewTransform` and curriculum); the hook keeps the encoder
  features and stops the forward there. The loss is lpaf's alignment loss between the fused selected-view
  features and the reference features (+ the turn predictor's loss for ``warp``). ``rectify``, as in ``lpaf``:
  the encoder-input images of both views give each auxiliary stream's aligned corners
  (:meth:`~lerobot_lpaf.policy.fusion.RectifyFusion.alignment_targets`) and the reference images the template;
  the selected view is rectified at the aligned corners (teacher forcing) and the regressor's corner loss is
  added.
- stage ``joint`` (3): the selected view replaces the reference image and the base's own ``forward`` gives the
  loss through the fusion (+ ``alignment_weight`` x alignment). The base's parameters train as the base's own
  recipe trains them (its ``get_optim_params`` and ``requires_grad``), unless ``freeze_base``. ``rectify``: the
  selected view is rectified at the (refined) prediction, as at inference, and the corner loss is added.

The one-camera mode (``single_camera``: the pairs' "auxiliary" views are random homography views of the reference
image, their exact corners rectify's targets, no auxiliary camera needed) and the augmentation of the reference
key's training images (``global_view_augment``, ``photometric_augment``; never the base's other cameras) are
``lpaf``'s, the same code (:class:`~lerobot_lpaf.policy.augmentation.GlobalCameraAugment`), run on the images of
the batch before the base's forward; with ``fusion_type=none``, ``reference_pair_prob=1`` and the augmentation in
stage joint, the adapter trains the base on its own loss with the augmentation alone (the ``act_reference_aug``
control of ``lpaf-reproduce --base act``).

Checkpoints hold the base's config (``config.base_config``) and weights (``base.*``) next to the fusion's
(``fusion.*``) and lpaf's persistent state (``fusion_type_id``, ``curriculum_position``).
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import log_model_loading_keys
from lerobot.utils.device_utils import resolve_safetensors_device
from torch import Tensor

from lerobot_lpaf.multiview.camera_meta import read_camera_meta
from lerobot_lpaf.multiview.curriculum import ViewCurriculum
from lerobot_lpaf.multiview.transform import (
    SINGLE_CAMERA_FLAG,
    CameraRoles,
    MultiviewTransform,
    resolve_camera_roles,
    view_generator,
)
from lerobot_lpaf.paths import require_checkpoint_dir
from lerobot_lpaf.policy.augmentation import GlobalCameraAugment, photometric_jitter
from lerobot_lpaf.policy.configuration_fusion import FUSION_TYPES
from lerobot_lpaf.policy.configuration_lpaf import TRAINING_STAGES
from lerobot_lpaf.policy.distributed import process_rank_and_count
from lerobot_lpaf.policy.fusion import RectifyFusion, WarpFusion, make_fusion, weighted_pose_loss
from lerobot_lpaf.policy.modeling_lpaf import alignment_loss, read_weights, regressor_warmup

from .configuration_lpaf_adapter import (
    NO_DOWNLOAD_OVERRIDES,
    LpafAdapterConfig,
    encode_policy_config,
)
from .vision_sites import EncoderReached, FusionHook, no_image_message, other_fusions_message, vision_site

# What building each VLM base needs that an offline machine may not have (the message of the error raised when
# the base cannot be built).
OFFLINE_NEEDS = {
    "smolvla": (
        "SmolVLA builds its VLM from the Hugging Face Hub even without pretrained weights: SmolVLMWithExpertModel "
        "calls AutoConfig.from_pretrained and AutoProcessor.from_pretrained(config.vlm_model_name), so offline "
        "(HF_HUB_OFFLINE=1) it can be built only when that repo is in the local Hugging Face cache; it needs "
        "transformers (pip install 'lerobot[smolvla]')."
    ),
    "pi0": (
        "pi0 builds PaliGemma from a config in code, but only at its fixed sizes (paligemma_variant gemma_2b, "
        "action_expert_variant gemma_300m: about 3.3B parameters, there is no tiny pi0), its processors load the "
        "tokenizer config.text_tokenizer_name from the Hugging Face Hub (offline: only from the local cache), and "
        "it needs transformers (pip install 'lerobot[pi]')."
    ),
}
OFFLINE_NEEDS["pi05"] = OFFLINE_NEEDS["pi0"].replace("pi0 ", "pi0.5 ")
# The bases whose vision tower reads the images resized with padding (not the dataset's own frame).
VLM_BASE_TYPES = ("smolvla", "pi0", "pi05")


def base_build_error(base_type: str, err: Exception) -> RuntimeError:
    """The error raised when the base policy cannot be built (a missing package or an offline Hub)."""
    needs = OFFLINE_NEEDS.get(base_type, "")
    return RuntimeError(
        f"lpaf_adapter cannot build its {base_type!r} base policy here: {type(err).__name__}: {err}. {needs}".strip()
    )


def build_base(config: LpafAdapterConfig, base_cfg: PreTrainedConfig, load_weights: bool) -> PreTrainedPolicy:
    """The base policy: loaded from ``config.base_policy_path`` (``load_weights``, the first wrap), else built
    with random weights from its config (the adapter's checkpoint then loads every weight). The base is built
    with its ``NO_DOWNLOAD_OVERRIDES`` (no ImageNet download: its checkpoint holds the backbone's weights)."""
    from lerobot.policies.factory import get_policy_class

    construction = copy.copy(base_cfg)
    for name, value in NO_DOWNLOAD_OVERRIDES.get(base_cfg.type, {}).items():
        setattr(construction, name, value)
    try:
        base_cls = get_policy_class(base_cfg.type)
        if load_weights:
            return base_cls.from_pretrained(config.base_policy_path, config=construction)
        return base_cls(construction)
    except ImportError as err:
        raise base_build_error(base_cfg.type, err) from err
    except OSError as err:  # Hub errors offline (LocalEntryNotFoundError, OfflineModeIsEnabled) are OSErrors
        if base_cfg.type in OFFLINE_NEEDS:
            raise base_build_error(base_cfg.type, err) from err
        raise


class LpafAdapterPolicy(PreTrainedPolicy):
    """A base policy with an LPAF fusion module after its vision encoder (see module docstring).

    Args:
        config: The adapter's config; on the first wrap its ``base_policy_path`` names the base checkpoint and
            ``input_features`` are the dataset's (after ``--rename_map``), else it comes from an adapter
            checkpoint (``base_config`` set).
        dataset_stats: The statistics the processors normalise with (lerobot-train passes them; else
            ``dataset_meta.stats``). Read only by the training-time photometric jitter (``photometric_augment``,
            ``single_camera_jitter``), which maps the normalised reference images back to [0, 1].
        dataset_meta: Dataset metadata; its ``root`` is read for ``meta/lpaf_cameras.json`` (camera roles).
    """

    config_class = LpafAdapterConfig
    name = "lpaf_adapter"

    def __init__(
        self,
        config: LpafAdapterConfig,
        dataset_stats: dict | None = None,
        dataset_meta: Any = None,
        **kwargs: Any,
    ):
        if not isinstance(config, LpafAdapterConfig):
            raise TypeError(f"LpafAdapterPolicy needs an LpafAdapterConfig, found {type(config).__name__}.")
        super().__init__(config)
        first_wrap = config.base_config is None
        base_cfg = config.base_policy_config()
        if not base_cfg.image_features:
            raise ValueError(no_image_message(base_cfg.type))
        self.base = build_base(config, base_cfg, load_weights=first_wrap)
        if first_wrap:
            config.base_config = encode_policy_config(base_cfg)
            if config.training_stage == "joint":
                logging.warning(
                    "lpaf_adapter: STAGE 2 SKIPPED? Stage 'joint' starts from the base policy itself: the fusion "
                    "starts as the identity. Run stage 2 (training_stage=fusion) first unless this is intended."
                )

        meta = dataset_meta if dataset_meta is not None else getattr(config, "_runtime_dataset_meta", None)
        self.roles = self._resolve_roles(config, base_cfg, getattr(meta, "root", None))
        config.merge_auxiliary_features()
        ref_shape = tuple(config.input_features[self.roles.reference].shape)

        # --- fusion on the base's reference-camera features ---------------------------------------------
        self.site = vision_site(self.base, self.roles.reference, ref_shape)
        num_tokens, dim, grid = self.site.token_shape
        if config.fusion_type == "rectify" and ref_shape[0] != 3:
            raise ValueError(
                f"fusion_type=rectify rectifies RGB images, but the reference camera {self.roles.reference} has "
                f"{ref_shape[0]} channels {ref_shape}. {other_fusions_message()}"
            )
        self.fusion = make_fusion(config, num_tokens, dim, grid)
        rectify = self._rectify_images if isinstance(self.fusion, RectifyFusion) else None
        self.hook = FusionHook(self.site, self.roles.reference, self._fuse, rectify)
        logging.info(
            f"lpaf_adapter: {config.fusion_type} fusion on the {base_cfg.type} base's {self.roles.reference} "
            f"features ({num_tokens} tokens of {dim}, grid {grid}); {self.roles.describe()}"
        )

        # --- persistent training state (as lpaf's) ------------------------------------------------------
        self.register_buffer("fusion_type_id", torch.tensor(FUSION_TYPES.index(config.fusion_type)))
        self.register_buffer("curriculum_position", torch.tensor([self.stage_id, 0]))
        self.curriculum = ViewCurriculum(
            self.roles.auxiliary,
            self.roles.auxiliary_angles,
            self.roles.reference_angle,
            config.curriculum,
            config.curriculum_steps_per_view,
        )
        self.multiview = MultiviewTransform(
            self.roles,
            config.training_stage,
            self.curriculum,
            False,
            config.reference_pair_prob,
            single_camera=config.single_camera,
        )
        self._check_corner_frames(base_cfg, ref_shape)
        # The augmentation and the one-camera mode, lpaf's code; normalisation statistics for their jitter (not
        # saved: the processors hold them).
        stats = dataset_stats if dataset_stats is not None else getattr(meta, "stats", None)
        self.augment = GlobalCameraAugment(
            config,
            _reference_stats(stats, self.roles.reference, getattr(meta, "root", None)),
            ("lpaf_adapter", "LpafAdapterPolicy"),
        )
        self._apply_stage_freezing()

    # ------------------------------------------------------------------------------------------------------
    # Set-up
    # ------------------------------------------------------------------------------------------------------
    @staticmethod
    def _resolve_roles(
        config: LpafAdapterConfig, base_cfg: PreTrainedConfig, dataset_root: str | Path | None
    ) -> CameraRoles:
        """Camera roles: the reference is one of the base's image features, the base's other cameras stay its
        own inputs, the auxiliary streams come from the config or the dataset's lpaf_cameras.json. Sets the
        adapter's features to the base's + the auxiliary streams and writes the roles back into ``config``."""
        base_images = list(base_cfg.image_features)
        features = {**(config.input_features or {}), **config.auxiliary_features} or dict(
            base_cfg.input_features
        )
        check_base_features(base_cfg, features, config.output_features)
        camera_meta = read_camera_meta(dataset_root)
        reference = config.reference_image_key
        if reference is None:  # the dataset's reference, else the base's only camera, else the renamed one
            refs = [k for k in base_images if k in camera_meta and camera_meta[k].role == "reference"]
            if refs:
                reference = refs[0]
            elif len(base_images) == 1:
                reference = base_images[0]
            elif len(renamed := _renamed_reference(base_images, camera_meta, features)) == 1:
                reference = renamed[0]
            else:
                raise ValueError(
                    f"the base policy reads several cameras {base_images} and the dataset's lpaf_cameras.json "
                    "names none of them the reference: pass --policy.reference_image_key=<the one whose view "
                    "the auxiliary cameras replace>."
                )
        if reference not in base_images:
            raise ValueError(
                f"reference_image_key={reference!r} is not an image input of the base policy: {base_images}."
            )
        reference_angle = config.reference_view_angle
        if reference_angle is None:  # the dataset's reference entry, also when --rename_map renamed it
            ref_meta = [
                m for m in camera_meta.values() if m.role == "reference" and m.azimuth_deg is not None
            ]
            reference_angle = ref_meta[0].azimuth_deg if len(ref_meta) == 1 else None
        image_keys = [k for k, ft in features.items() if ft.type is FeatureType.VISUAL]
        roles = resolve_camera_roles(
            image_keys,
            camera_meta,
            reference=reference,
            auxiliary=config.auxiliary_image_keys,
            wrist=[k for k in base_images if k != reference],
            auxiliary_angles=config.auxiliary_view_angles,
            reference_angle=reference_angle,
        )
        if not roles.auxiliary and not config.single_camera:
            unnamed = [k for k in image_keys if k not in base_images]
            raise ValueError(
                f"lpaf_adapter trains on reference/auxiliary view pairs but no auxiliary camera is known (camera "
                f"roles: {roles.describe()}). To train on synthetic views of the reference camera alone (random "
                "homography views, no auxiliary camera needed; with the rectify fusion their exact homographies "
                f"are the regressor's targets), pass {SINGLE_CAMERA_FLAG} (one-camera mode). Or name the "
                f"auxiliary cameras with --policy.auxiliary_image_keys (among {unnamed}) and "
                "--policy.auxiliary_view_angles='[<azimuth deg>, ...]', or record the dataset with lpaf-record "
                "(it writes meta/lpaf_cameras.json)."
            )
        ref_shape = tuple(base_cfg.image_features[reference].shape)
        wrong = {
            k: tuple(features[k].shape) for k in roles.auxiliary if tuple(features[k].shape) != ref_shape
        }
        if wrong:
            raise ValueError(
                f"the auxiliary streams must have the reference image's size {ref_shape} ({reference}), found "
                f"{wrong}."
            )
        config.input_features = {**base_cfg.input_features, **{k: features[k] for k in roles.auxiliary}}
        config.output_features = dict(base_cfg.output_features)
        config.normalization_mapping = dict(getattr(base_cfg, "normalization_mapping", {}) or {})
        config.reference_image_key = roles.reference
        config.auxiliary_image_keys = list(roles.auxiliary)
        if roles.auxiliary and all(a is not None for a in roles.auxiliary_angles):
            config.auxiliary_view_angles = [float(a) for a in roles.auxiliary_angles]
        config.reference_view_angle = roles.reference_angle
        return roles

    def _check_corner_frames(self, base_cfg: PreTrainedConfig, ref_shape: tuple[int, ...]) -> None:
        """rectify with views made on the batch's images (``single_camera``, ``global_view_augment``): their
        corners are exact in the encoder's input when the base's preprocessing keeps normalised image
        coordinates, which the VLM bases' resize with padding does for square images only."""
        makes_views = self.config.single_camera or self.config.global_view_augment > 0
        if not (self.rectifies and makes_views and base_cfg.type in VLM_BASE_TYPES):
            return
        if ref_shape[-1] != ref_shape[-2]:
            raise ValueError(
                f"single_camera / global_view_augment with fusion_type=rectify make their views of the "
                f"{self.roles.reference} images as the dataset gives them, but the {base_cfg.type} base resizes "
                f"its {ref_shape[-2]}x{ref_shape[-1]} images with padding, so the views' corners would not be "
                "exact in what its vision tower reads: use square images, or another fusion_type."
            )

    @property
    def stage_id(self) -> int:
        return TRAINING_STAGES.index(self.config.training_stage)

    @property
    def base_frozen(self) -> bool:
        return self.config.training_stage == "fusion" or self.config.freeze_base

    def _apply_stage_freezing(self) -> None:
        """Stage fusion / freeze_base: the base is frozen (and kept in eval mode by :meth:`train`); stage joint:
        the base's parameters keep the ``requires_grad`` its own constructor gave them."""
        if self.base_frozen:
            self.base.requires_grad_(False)
        self.fusion.requires_grad_(True)

    def train(self, mode: bool = True) -> LpafAdapterPolicy:
        super().train(mode)
        if self.base_frozen:
            self.base.eval()  # a frozen base encodes as at inference (no dropout, no random crop)
        return self

    def get_optim_params(self) -> list[dict]:
        """The fusion's parameters, then (stage joint, base not frozen) the base's own parameter groups."""
        groups = [{"params": list(self.fusion.parameters())}]
        if self.base_frozen:
            return groups
        base_groups = self.base.get_optim_params()
        if isinstance(base_groups, dict):
            base_groups = [base_groups]
        base_groups = list(base_groups)
        if base_groups and not isinstance(base_groups[0], dict):  # an iterable of parameters
            base_groups = [{"params": base_groups}]
        for group in base_groups:
            params = [p for p in group["params"] if p.requires_grad]
            if params:
                groups.append({**group, "params": params})
        return groups

    # ------------------------------------------------------------------------------------------------------
    # Inference: the base's own, with the fusion hooked in
    # ------------------------------------------------------------------------------------------------------
    def _fuse(self, tokens: Tensor) -> Tensor:  # (R, N, D) -> (R, N, D)
        return self.fusion(tokens)

    @property
    def rectifies(self) -> bool:
        """Whether the fusion also rectifies the reference images before the encoder (``rectify``)."""
        return isinstance(self.fusion, RectifyFusion)

    def _rectify_images(self, images: Tensor, corners: Tensor | None) -> Tensor:
        """The pre-hook's rectification of the reference rows of the encoder's input, (R, 3, H, W) -> (R, 3, H,
        W) float32: at ``corners`` (R, 4, 2) when given (stage-2 teacher forcing), else at the fusion's refined
        prediction (tracked between calls at inference). No gradient: the regressor learns from its corner
        loss, as in ``lpaf``."""
        with torch.no_grad():
            return self.fusion.rectify(images.float(), corners)

    def _batch_size(self, batch: dict[str, Any]) -> int:
        return int(batch[self.roles.reference].shape[0])

    def reset(self) -> None:
        """The base's reset, and (rectify) forget the corners tracked between inference calls."""
        self.base.reset()
        if self.rectifies:
            self.fusion.reset_tracking()

    def drop_queued_actions(self) -> None:
        self.base.drop_queued_actions()

    def count_queued_actions(self) -> int:
        return self.base.count_queued_actions()

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """The base's ``select_action`` with the fused reference features (the image under the reference key
        may come from any viewpoint)."""
        self.hook.start("fuse", self._batch_size(batch))
        try:
            return self.base.select_action(batch, **kwargs)
        finally:
            self.hook.stop()

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """The base's ``predict_action_chunk`` with the fused reference features."""
        self.hook.start("fuse", self._batch_size(batch))
        try:
            return self.base.predict_action_chunk(batch, **kwargs)
        finally:
            self.hook.stop()

    # ------------------------------------------------------------------------------------------------------
    # Training
    # ------------------------------------------------------------------------------------------------------
    @property
    def curriculum_step(self) -> int:
        """Optimizer steps done in the current stage (0 when the buffer comes from another stage)."""
        stage, step = (int(v) for v in self.curriculum_position.tolist())
        return step if stage == self.stage_id else 0

    def update(self) -> None:
        """Advance the curriculum position (lerobot-train calls this after every optimizer step), and the base's
        own ``update`` where it has one."""
        self.curriculum_position.copy_(torch.tensor([self.stage_id, self.curriculum_step + 1]))
        if callable(getattr(self.base, "update", None)) and not self.base_frozen:
            self.base.update()

    def _run_to_encoder(self, batch: dict[str, Any], mode: str, **start: Any) -> None:
        """The base's forward on ``batch`` with the hook in ``mode``, stopped where the hook has what it needs."""
        self.hook.start(mode, self._batch_size(batch), **start)
        try:
            self.base.forward(dict(batch))
        except EncoderReached:
            pass
        finally:
            self.hook.stop()
        if not (self.hook.images if mode == "images" else self.hook.captured):
            raise RuntimeError(
                f"the {self.base.config.type} base's forward never ran its vision encoder on "
                f"{self.roles.reference}: its features cannot be aligned."
            )

    def encoder_tokens(
        self, batch: dict[str, Any], corners: Tensor | None = None, keep_images: bool = False
    ) -> Tensor | tuple[Tensor, Tensor]:
        """Un-fused features of the image under the reference key, as the base computes them: the base's
        forward, stopped by the hook once its encoder has run. (B, ...) batch -> (R, N, D), R = B x the
        observation steps the base encodes per sample. ``corners`` (R, 4, 2): the encoder reads the image
        rectified at them (rectify); ``keep_images``: also return the (un-rectified) encoder-input images
        (R, 3, H, W)."""
        self._run_to_encoder(batch, "capture", corners=corners, keep_images=keep_images)
        tokens = torch.cat(self.hook.captured)
        return (tokens, torch.cat(self.hook.images)) if keep_images else tokens

    def encoder_images(self, batch: dict[str, Any]) -> Tensor:
        """The images (R, 3, H, W), float32, that the base's vision encoder receives for the reference key (in
        the base's normalisation, after its own preprocessing): the base's forward, stopped by the pre-hook
        before the encoder runs (rectify)."""
        self._run_to_encoder(batch, "images")
        return torch.cat(self.hook.images)

    def _reference_encoding(self, batch: dict[str, Any]) -> tuple[Tensor, Tensor | None]:
        """rectify: the encoder-input images of the reference rows (R, 3, H, W) and, in stage fusion, their
        un-fused features (R, N, D) (else None)."""
        if self.config.training_stage == "fusion":
            target, reference = self.encoder_tokens(batch, keep_images=True)
            return reference, target
        return self.encoder_images(batch), None

    @staticmethod
    def _as_rows(images: Tensor) -> Tensor:
        """The images of the reference key, (B, 3, H, W) or (B, S, 3, H, W) with S observation steps, as the
        rows (B x S, 3, H, W) the base's encoder sees them in (sample-major, then the observation steps)."""
        return images.reshape(-1, *images.shape[-3:])

    def _single_camera_views(self, sel: Any, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        """One-camera mode, as ``lpaf``'s (:meth:`~lerobot_lpaf.policy.augmentation.GlobalCameraAugment.
        single_camera_views`, the same code): the samples whose view is the synthetic one become a random
        homography view of their reference image (one view for all their observation steps), photometrically
        jittered. Returns the inputs (the reference key's shape) and the corners (R, 4, 2) that rectify each row
        onto its reference image (exact; the identity for the reference rows)."""
        rows = self._as_rows(sel.reference)
        repeats = rows.shape[0] // sel.reference.shape[0]
        synthetic = (sel.view_index != 0).repeat_interleave(repeats)
        inputs, corners = self.augment.single_camera_views(
            rows, synthetic, self.roles.reference, generator, repeats
        )
        return inputs.reshape(sel.reference.shape), corners

    def _augment_global(
        self, sel: Any, corners: Tensor | None, generator: torch.Generator, info: dict[str, float]
    ) -> tuple[Tensor, Tensor | None] | None:
        """The augmentation of the reference key's training input images (``global_view_augment``,
        ``photometric_augment``; :meth:`~lerobot_lpaf.policy.augmentation.GlobalCameraAugment.augment`, as
        ``lpaf``'s): never the wrist cameras (nor any other camera of the base), never the reference target,
        never at inference; every stream in the reference's normalisation (the adapter's processors normalise the
        auxiliary streams with it). ``corners`` (R, 4, 2) move with the views. None when off or not training."""
        if not self.training:
            return None
        rows = self._as_rows(sel.inputs)
        repeats = rows.shape[0] // sel.inputs.shape[0]
        keys = [self.roles.reference] * rows.shape[0]
        augmented = self.augment.augment(rows, keys, corners, generator, info, repeats)
        if augmented is None:
            return None
        images, corners = augmented
        return images.reshape(sel.inputs.shape), corners

    def _regressor_jitter(self, batch: dict[str, Any], generator: torch.Generator) -> Callable | None:
        """The photometric jitter (``fusion_rectify_jitter``, with ``fusion_rectify_lighting``) of the images the
        rectify fusion's corner regressor learns from, as ``lpaf``'s: those images are the base's encoder-input
        images (R, 3, H, W), in the base's own normalisation after its preprocessing (resize, crop, padding).
        Their map to [0, 1] is probed once per image shape: a black and a white reference frame (in the
        processor's normalisation, from the dataset's statistics) go through the base's preprocessing, and each
        pixel's ``unit = (image - black) / (white - black)``; pixels the preprocessing does not take from the
        image (padding: white = black) are left as they are. None when off, and (with a warning, once) when the
        statistics the probe needs are missing."""
        strength = self.config.fusion_rectify_jitter
        if strength <= 0:
            return None
        key = self.roles.reference
        try:
            unit_range = self.augment.stream_range(key)
        except ValueError as err:
            if not getattr(self, "_warned_regressor_jitter", False):
                logging.warning(f"lpaf_adapter: no photometric jitter for the rectify regressor: {err}")
                self._warned_regressor_jitter = True
            return None
        shape = tuple(batch[key].shape[1:])
        probes = getattr(self, "_encoder_unit_probes", {})
        if shape not in probes:
            frames = [unit_range.from_unit(torch.full_like(batch[key], v)) for v in (0.0, 1.0)]
            with torch.no_grad():
                black, white = (self.encoder_images(dict(batch, **{key: f}))[:1] for f in frames)
            scale = white - black  # (1, 3, H, W)
            taken = scale.abs() > 1e-6  # (1, 3, H, W): pixels that come from the image
            # (black, the scale with 1 where no pixel is taken, which pixels are taken)
            probes[shape] = (black, torch.where(taken, scale, torch.ones_like(scale)), taken)
            self._encoder_unit_probes = probes
        black, safe, taken = probes[shape]
        lighting = self.config.fusion_rectify_lighting

        def jitter(images: Tensor) -> Tensor:  # (k * R, 3, H, W) encoder-input images
            unit = ((images - black) / safe).clamp(0.0, 1.0)
            jittered = photometric_jitter(unit, generator, strength, lighting) * safe + black
            return torch.where(taken, jittered, images)

        return jitter

    def _rectify_pose_loss(
        self,
        images: Tensor,
        corners: Tensor,
        batch: dict[str, Any],
        generator: torch.Generator,
        info: dict[str, float],
    ) -> Tensor:
        """rectify's weighted corner loss on the encoder-input images (R, 3, H, W) the regressor learns from and
        their targets (R, 4, 2), read through :meth:`_regressor_jitter` (stages fusion and joint)."""
        jitter = self._regressor_jitter(batch, generator)
        return weighted_pose_loss(self.fusion, images, corners, self.config.fusion_pose_weight, info, jitter)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Training loss of the current stage on a normalised batch (see module docstring).

        Before the losses, as in ``lpaf``: the one-camera mode (``single_camera``) makes the pairs' synthetic
        views of the reference image (their exact corners: rectify's targets, no alignment), and the
        augmentation (``global_view_augment``, ``photometric_augment``) changes the selected view of the
        reference key (never the base's other cameras, never the reference target; rectify: after the aligned
        corners are found, which move with the views)."""
        cfg = self.config
        step = self.curriculum_step
        rank = process_rank_and_count()[0]  # under DDP each process draws its own views and augmentations
        generator = view_generator(cfg.multiview_seed, cfg.training_stage, step, rank)
        # Stage fusion's first fusion_regressor_steps train the rectify regressor alone, on every stream (no
        # encoder pass), as lpaf's; the view curriculum counts the steps after them.
        regressor_only, view_step = regressor_warmup(cfg, self.rectifies, step)
        sel = self.multiview.select(batch, view_step, generator)
        info: dict[str, float] = {
            "curriculum_step": float(step),
            "active_views": float(len(sel.keys)),
            "reference_share": float((sel.view_index == 0).float().mean()),
        }
        corners = images = target = None
        if self.multiview.single_camera:  # synthetic views of the reference, their exact corners as targets
            sel.inputs, corners = self._single_camera_views(sel, generator)
        substituted = dict(batch, **{self.roles.reference: sel.inputs})
        if self.rectifies:  # as lpaf's stages 2 and 3, on the images the base's encoder receives
            with torch.no_grad():
                if regressor_only:  # the reference's encoder-input images, no encoder pass
                    reference, target = self.encoder_images(batch), None
                else:
                    reference, target = self._reference_encoding(batch)
                if corners is None:  # where each stream's view lands in the reference view
                    same = bool((sel.view_index == 0).all())
                    images = reference if same else self.encoder_images(substituted)
                    view_index = self._row_views(sel.view_index, reference)
                    corners = self.fusion.alignment_targets(images, reference, view_index, sel.keys)
                self.fusion.update_template(reference)
        augmented = self._augment_global(sel, corners, generator, info)
        if augmented is not None:
            sel.inputs, corners = augmented
            substituted = dict(batch, **{self.roles.reference: sel.inputs})
        if self.rectifies and (images is None or augmented is not None):
            with torch.no_grad():  # the encoder-input images of the views the regressor learns from
                images = self.encoder_images(substituted)
        if regressor_only:
            info["regressor_only"] = 1.0
            loss = self._rectify_pose_loss(images, corners, batch, generator, info)
            return loss + self.fusion.idle_mlp_term(), info
        if cfg.training_stage == "fusion" and self.rectifies:
            with torch.no_grad():  # teacher forcing: the selected view rectified at its aligned corners
                inputs = self.encoder_tokens(substituted, corners=corners)
            loss = alignment_loss(self.fusion(inputs), target, cfg.alignment_loss)
            info["alignment_loss"] = loss.item()
            return loss + self._rectify_pose_loss(images, corners, batch, generator, info), info
        if cfg.training_stage == "fusion":
            with torch.no_grad():
                target = self.encoder_tokens(batch)  # (R, N, D)
                same = bool((sel.view_index == 0).all()) and augmented is None
                inputs = target if same else self.encoder_tokens(substituted)
            view_index = self._row_views(sel.view_index, target)
            warp = isinstance(self.fusion, WarpFusion)
            angle = self.fusion.search_angle(inputs, target, view_index) if warp else None
            fused = self.fusion(inputs, angle) if warp else self.fusion(inputs)
            loss = alignment_loss(fused, target, cfg.alignment_loss)
            info["alignment_loss"] = loss.item()
            if warp:
                loss = loss + weighted_pose_loss(
                    self.fusion, inputs, angle, self.config.fusion_pose_weight, info
                )
            return loss, info

        record = cfg.alignment_weight > 0
        # rectify: the pre-hook rectifies the selected view at the fusion's (refined) prediction, as at inference.
        self.hook.start("fuse", self._batch_size(batch), record=record)
        try:
            loss, base_info = self.base.forward(substituted)
        finally:
            self.hook.stop()
        info["base_loss"] = float(loss.item())
        info.update({k: float(v) for k, v in (base_info or {}).items() if isinstance(v, (int, float))})
        if record and self.hook.fused:
            inputs, fused = torch.cat(self.hook.inputs), torch.cat(self.hook.fused)
            with torch.no_grad():
                target = self.encoder_tokens(batch)
            align = alignment_loss(fused, target, cfg.alignment_loss)
            info["alignment_loss"] = align.item()
            loss = loss + cfg.alignment_weight * align
            if isinstance(self.fusion, WarpFusion):
                angle = self.fusion.search_angle(
                    inputs.detach(), target, self._row_views(sel.view_index, target)
                )
                loss = loss + cfg.alignment_weight * weighted_pose_loss(
                    self.fusion, inputs.detach(), angle, self.config.fusion_pose_weight, info
                )
        if self.rectifies:
            loss = loss + self._rectify_pose_loss(images, corners, batch, generator, info)
        return loss, info

    @staticmethod
    def _row_views(view_index: Tensor, rows: Tensor) -> Tensor:
        """The stream of each feature row: (B,) -> (R,), R = B x rows per sample (the base's obs steps)."""
        per_sample = rows.shape[0] // view_index.shape[0]
        return view_index.to(rows.device).repeat_interleave(per_sample)

    # ------------------------------------------------------------------------------------------------------
    # Checkpoints
    # ------------------------------------------------------------------------------------------------------
    @classmethod
    def from_pretrained(
        cls, pretrained_name_or_path: str | Path, *, config: PreTrainedConfig | None = None, **kwargs: Any
    ) -> LpafAdapterPolicy:
        """Load an lpaf_adapter checkpoint (local folder or Hub id; ``base_policy_path`` is not read). Given a
        checkpoint of a base policy and an adapter ``config`` (what lerobot-train does on the first run from
        ``--policy.base_policy_path``), wrap that base instead."""
        require_checkpoint_dir(pretrained_name_or_path)
        hub_keys = ("force_download", "resume_download", "proxies", "token", "cache_dir", "local_files_only")
        hub = {k: kwargs[k] for k in hub_keys if k in kwargs}
        saved = PreTrainedConfig.from_pretrained(
            pretrained_name_or_path, revision=kwargs.get("revision"), **hub
        )
        if config is None:
            config = saved
        if not isinstance(config, LpafAdapterConfig):
            raise ValueError(
                f"{pretrained_name_or_path} holds a {saved.type!r} policy checkpoint and no lpaf_adapter config "
                "was given: wrap it with LpafAdapterPolicy(LpafAdapterConfig(base_policy_path=...)) or "
                "lerobot-train --policy.type=lpaf_adapter --policy.base_policy_path=<it>."
            )
        if saved.type != "lpaf_adapter":  # a base checkpoint: the first adapter run
            if config.base_config is None and not config.has_base_path:
                config.base_policy_path = str(pretrained_name_or_path)
            extra = {k: kwargs[k] for k in ("dataset_stats", "dataset_meta") if k in kwargs}
            policy = cls(config, **extra)
            policy.to(config.device)
            policy.eval()
            return policy
        return super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)

    @classmethod
    def _load_as_safetensor(
        cls, model: LpafAdapterPolicy, model_file: str, map_location: str, strict: bool
    ) -> LpafAdapterPolicy:
        state = read_weights(model_file, str(resolve_safetensors_device(map_location)))
        if "fusion_type_id" not in state or "curriculum_position" not in state:
            raise ValueError(
                f"{model_file} is not an lpaf_adapter checkpoint (no 'fusion_type_id' / 'curriculum_position')."
            )
        saved_fusion = FUSION_TYPES[int(state["fusion_type_id"])]
        if saved_fusion != model.config.fusion_type:
            raise ValueError(
                f"{model_file} was trained with fusion_type={saved_fusion!r} but the config asks for "
                f"fusion_type={model.config.fusion_type!r}: keep --policy.fusion_type={saved_fusion}, or wrap the "
                "base policy again with the new fusion type."
            )
        expected = model.state_dict()
        wrong = [k for k, v in state.items() if k in expected and v.shape != expected[k].shape]
        missing, unexpected = model.load_state_dict(
            {k: v for k, v in state.items() if k not in wrong}, strict=False
        )
        if (
            wrong or missing or unexpected
        ):  # always strict: a partly loaded policy would act on random weights
            raise RuntimeError(
                f"{model_file} does not match this lpaf_adapter model: other shapes {wrong[:8]}, missing keys "
                f"{missing[:8]}, unexpected keys {unexpected[:8]}. The config asks for other fusion sizes "
                "(fusion_*) or another base than the checkpoint was saved with: do not override them when "
                "loading it."
            )
        log_model_loading_keys(missing, unexpected)
        return model


def _reference_stats(stats: dict | None, reference: str, dataset_root: str | Path | None) -> dict | None:
    """The normalisation statistics the adapter's jitter reads: ``stats`` (per dataset feature), with the
    base's reference key given the statistics of the dataset's reference camera (``lpaf_cameras.json``) when
    ``--rename_map`` names it otherwise (lerobot gives the policy the dataset's own names)."""
    if stats is None or reference in stats:
        return stats
    named = [k for k, m in read_camera_meta(dataset_root).items() if m.role == "reference" and k in stats]
    return {**stats, reference: stats[named[0]]} if len(named) == 1 else stats


def _renamed_reference(base_images: list[str], camera_meta: dict, features: dict) -> list[str]:
    """The base cameras that can be the dataset's reference camera under another name: when --rename_map renamed
    the reference of lpaf_cameras.json away (it is not among the features), the base cameras the file does not
    know."""
    if not any(m.role == "reference" and k not in features for k, m in camera_meta.items()):
        return []
    return [k for k in base_images if k not in camera_meta]


def check_base_features(
    base_cfg: PreTrainedConfig, features: dict[str, PolicyFeature], outputs: dict[str, PolicyFeature] | None
) -> None:
    """Raise ValueError when the data (after --rename_map) lacks an input of the base policy or gives it another
    shape, or its action has another size."""
    missing = [k for k in base_cfg.input_features if k not in features]
    if missing:
        raise ValueError(
            f"the dataset has no {missing}, which the {base_cfg.type} base policy reads (features found after "
            f"--rename_map: {sorted(features)}). Map the dataset's names onto the base's with "
            '--rename_map=\'{"observation.images.<dataset camera>": "<base image key>"}\'.'
        )
    shapes = {
        k: (tuple(features[k].shape), tuple(ft.shape))
        for k, ft in base_cfg.input_features.items()
        if tuple(features[k].shape) != tuple(ft.shape)
    }
    base_action = base_cfg.action_feature
    action = (outputs or {}).get("action")
    if base_action is not None and action is not None and tuple(action.shape) != tuple(base_action.shape):
        shapes["action"] = (tuple(action.shape), tuple(base_action.shape))
    if shapes:
        listed = ", ".join(f"{k}: data {a}, base {b}" for k, (a, b) in shapes.items())
        raise ValueError(f"the data does not fit the {base_cfg.type} base policy: {listed}.")

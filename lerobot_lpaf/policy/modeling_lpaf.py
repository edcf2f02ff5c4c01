"""The ``lpaf`` policy: VLA-LPAF (Lightweight Perspective-Adaptive Fusion) for LeRobot.

Architecture (per observation)::

    global image ─┐                                   ┌─ language token (hashed task words)
    wrist images ─┴─ vision encoder ─ + camera embed ─ fusion ─ projection ─┼─ state token ─ action decoder
                     (B, N, Dv) tokens                 (B, N, Dv)  (B, N, D) └──────────────── (B, T, A)

The fusion module maps the tokens of a global view seen from anywhere into the latent space of the
*reference* view; it starts as the identity and runs at inference on every global image, the reference
included. Training happens in three stages (``config.training_stage``), each a ``lerobot-train`` run chained
by ``--policy.path``; see :mod:`lerobot_lpaf.policy.configuration_lpaf`.

Where the stage logic lives: in this policy and its config, not in a processor step. When stage 2 starts from
``--policy.path=<stage1>/pretrained_model``, lerobot-train reloads the *stage-1* preprocessor pipeline and only
overrides its default steps, whereas the policy config is replaced per stage and saved in ``config.json``. So
the multi-view selection (:class:`~lerobot_lpaf.multiview.transform.MultiviewTransform`) is applied at the top
of the training :meth:`LpafPolicy.forward`.

Where the curriculum position lives: in the persistent buffer ``curriculum_position = (stage id, step)``,
saved in ``model.safetensors`` with every checkpoint (so ``--resume=true`` restores it) and advanced in
:meth:`LpafPolicy.update`, which lerobot-train calls after every optimizer step. A checkpoint of another stage
(stage 2 starting from stage-1 weights) carries another stage id, which resets the position to 0.

Which parameters train (:meth:`LpafPolicy.get_optim_params`, also applied to ``requires_grad``):
``action``: everything but the fusion module (and the encoder when frozen); ``fusion``: the fusion module only;
``joint``: fusion + the rest (encoder unless frozen), or the fusion only with ``freeze_policy``.
"""

import json
import logging
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from lerobot.configs import PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.policies.utils import log_model_loading_keys
from lerobot.utils.constants import ACTION, OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS, OBS_STATE
from lerobot.utils.device_utils import resolve_safetensors_device
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import Tensor, nn

from lerobot_lpaf.multiview.camera_meta import (
    CAMERA_META_FILE,
    RECORD_LOG_FILE,
    CameraStreamMeta,
    read_camera_meta,
    read_scene_landmark,
)
from lerobot_lpaf.multiview.curriculum import ViewCurriculum
from lerobot_lpaf.multiview.transform import (
    ROLES_ARE_FIXED,
    SYNTHETIC_VIEWS,
    CameraRoles,
    MultiviewTransform,
    ViewSelection,
    resolve_camera_roles,
    stage1_auxiliary_advice,
    view_generator,
)
from lerobot_lpaf.paths import require_checkpoint_dir

from .augmentation import GlobalCameraAugment, ImageRange
from .configuration_lpaf import FUSION_TYPES, TRAINING_STAGES, LpafConfig
from .distributed import process_rank_and_count
from .encoders import LanguageEncoder, TimmEncoder, ViTEncoder
from .fusion import RectifyFusion, WarpFusion, make_fusion, per_sample_alignment, weighted_pose_loss
from .head import make_action_head
from .processor_lpaf import task_words

STAGE_CHECKPOINT_HINT = {
    "fusion": "stage 'fusion' trains only the fusion module and needs a stage-1 checkpoint: pass "
    "--policy.path=<run>/checkpoints/last/pretrained_model",
    "joint": "stage 'joint' fine-tunes fusion + policy from a stage-2 checkpoint: pass "
    "--policy.path=<run>/checkpoints/last/pretrained_model",
}


# Task strings kept in config.training_tasks; a dataset with more (free-form language) is not checked.
MAX_TRAINING_TASKS = 256


def dataset_tasks(dataset_meta: Any) -> list[str] | None:
    """The task strings of a LeRobotDatasetMetadata (its ``tasks`` table), None when it has none."""
    tasks = getattr(dataset_meta, "tasks", None)
    if tasks is None or not hasattr(tasks, "index"):
        return None
    return [str(t) for t in tasks.index]


def camera_meta_source(camera_meta: dict[str, CameraStreamMeta], dataset_root: str | Path | None) -> str:
    """Where the camera roles could come from, for the log: the meta file, or why there is none."""
    if dataset_root is None:
        return "no dataset root known"
    if camera_meta:
        return f"{Path(dataset_root) / CAMERA_META_FILE}"
    return f"no {CAMERA_META_FILE} under {dataset_root}"


def scene_name(landmark: bool) -> str:
    """The lerobot_lpaf envs' scene, in words, with the flag that selects it."""
    if landmark:
        return "the scene with the landmark (--env.landmark=true, the default)"
    return "the 4-fold-symmetric table without the landmark (--env.landmark=false)"


def _checkpoint_dataset_root(checkpoint: Path) -> Path | None:
    """The training dataset's root named by a checkpoint's ``train_config.json`` (``dataset.root``, else
    ``$HF_LEROBOT_HOME/<dataset.repo_id>`` as lerobot-train resolves it); None when the file names none."""
    train_cfg = checkpoint / "train_config.json"
    if not train_cfg.is_file():
        return None
    try:
        train = json.loads(train_cfg.read_text())
    except json.JSONDecodeError:
        return None
    dataset = train.get("dataset") if isinstance(train, dict) else None
    if not isinstance(dataset, dict):
        return None
    if dataset.get("root"):
        return Path(dataset["root"])
    if isinstance(dataset.get("repo_id"), str):
        from lerobot.utils.constants import HF_LEROBOT_HOME

        return Path(HF_LEROBOT_HOME) / dataset["repo_id"]
    return None


def training_scene(config: PreTrainedConfig) -> tuple[bool | None, str]:
    """Whether the policy of ``config`` was trained on the lerobot_lpaf envs' scene with the landmark, and where
    that is known from: ``training_landmark`` of an lpaf config (recorded by training), else the training
    dataset's ``meta/lpaf_record.json`` named by the checkpoint's ``train_config.json`` (any policy type, and
    lpaf checkpoints from before the field), when that dataset is on this machine. (None, why) when not known."""
    checkpoint = Path(config.pretrained_path) if getattr(config, "pretrained_path", None) else None
    recorded = getattr(config, "training_landmark", None)
    if recorded is not None:
        where = f"{checkpoint / 'config.json'}" if checkpoint is not None else "the policy config"
        return bool(recorded), f"training_landmark in {where}"
    if checkpoint is None or not checkpoint.is_dir():
        return None, "no local checkpoint"
    root = _checkpoint_dataset_root(checkpoint)
    landmark = read_scene_landmark(root)
    if landmark is None:
        return None, f"no {RECORD_LOG_FILE} of the training dataset ({root}) on this machine"
    return landmark, f"{root / RECORD_LOG_FILE}, the training dataset of {checkpoint / 'train_config.json'}"


def scene_mismatch_message(config: PreTrainedConfig, landmark: bool, label: str) -> str | None:
    """The warning for a policy (``label``, config ``config``) evaluated in a lerobot_lpaf env whose scene
    (``--env.landmark``) is not the one it was trained on: expected and found scene, and the flag that gives the
    expected one. None when the scenes agree or the training scene is not known (:func:`training_scene`)."""
    trained, source = training_scene(config)
    if trained is None or trained == bool(landmark):
        return None
    why = (
        " (the landmark is the default scene now; a policy trained before that without --landmark saw the "
        "symmetric table)"
        if not trained
        else ""
    )
    return (
        f"{label} was trained on {scene_name(trained)} ({source}), but the env shows {scene_name(landmark)}: "
        f"pass --env.landmark={str(trained).lower()} to evaluate it on the scene it was trained on{why}."
    )


def log_camera_roles(roles: CameraRoles, source: str, stage_one: bool, guessed: list[str]) -> None:
    """Log the camera roles. At stage 1 also say how to change them, as a warning when cameras got the
    wrist/extra role only because nothing named their role (``guessed``)."""
    logging.info(f"lpaf camera roles ({source}): {roles.describe()}")
    if not stage_one:
        return
    if not guessed:
        logging.info(
            "lpaf: change the camera roles at stage 1 (this run) with --policy.reference_image_key, "
            "--policy.auxiliary_image_keys, --policy.wrist_image_keys, --policy.auxiliary_view_angles. "
            + ROLES_ARE_FIXED
        )
        return
    logging.warning(
        f"lpaf: {guessed} have no role in the dataset ({source}) or the config, so they are wrist/extra inputs "
        f"of the policy. {stage1_auxiliary_advice(roles)} {ROLES_ARE_FIXED} Naming the roles (e.g. "
        "--policy.wrist_image_keys) also silences this warning."
    )


def alignment_loss(fused: Tensor, target: Tensor, kind: str) -> Tensor:
    """Paper eq. 4 between fused tokens and (stop-gradient) reference tokens, both (B, N, D).

    ``cos``: mean over tokens of 1 - cosine similarity; ``mse``: mean squared error.
    """
    return per_sample_alignment(fused, target.detach(), kind).mean()


# A curriculum step at which every auxiliary view is a candidate (stage fusion's regressor-only steps).
ALL_VIEWS_STEP = 10**9


def regressor_warmup(config: Any, rectifies: bool, step: int) -> tuple[bool, int]:
    """Stage fusion's regressor-only warm-up (``fusion_regressor_steps``) of a policy whose fusion rectifies
    (``lpaf`` and ``lpaf_adapter``): whether optimizer step ``step`` of the stage is a warm-up step, and the
    step the view curriculum selects at (every view during the warm-up, the steps after it otherwise)."""
    warmup = config.fusion_regressor_steps if rectifies and config.training_stage == "fusion" else 0
    return (True, ALL_VIEWS_STEP) if step < warmup else (False, step - warmup)


class LpafPolicy(PreTrainedPolicy):
    """VLA-LPAF policy (see module docstring).

    Args:
        config: The policy config (``input_features`` / ``output_features`` filled in).
        dataset_stats: The statistics the processor pipeline normalises with (lerobot-train passes them; else
            ``dataset_meta.stats``). Read only by the training-time photometric jitter (``photometric_augment``,
            ``single_camera_jitter``), which maps the normalised global images back to [0, 1].
        dataset_meta: Dataset metadata; its ``root`` is read for ``meta/lpaf_cameras.json`` when the camera
            roles are not set in the config. The resolved roles are written back into the config.
    """

    config_class = LpafConfig
    name = "lpaf"

    def __init__(
        self, config: LpafConfig, dataset_stats: dict | None = None, dataset_meta: Any = None, **kwargs: Any
    ):
        if not isinstance(config, LpafConfig):
            raise TypeError(
                f"LpafPolicy needs an LpafConfig, found {type(config).__name__} (policy type "
                f"{getattr(config, 'type', '?')!r})."
            )
        super().__init__(config)
        if config.training_stage != "action" and not config.pretrained_path:
            raise ValueError(STAGE_CHECKPOINT_HINT[config.training_stage])

        meta = dataset_meta if dataset_meta is not None else getattr(config, "_runtime_dataset_meta", None)
        self.roles = self._resolve_roles(config, getattr(meta, "root", None))
        # Training normalises the auxiliary streams through input_features; config.json lists them apart.
        config.merge_auxiliary_features()
        config.validate_features()
        self._record_training_tasks(config, meta)
        self._record_training_scene(config, getattr(meta, "root", None))
        if meta is None and config.pretrained_path:  # a checkpoint loaded to run it (lerobot-eval, the tools)
            trained, source = training_scene(config)
            if trained is not None:
                logging.info(f"lpaf: trained on {scene_name(trained)} ({source})")
        self._warned_task: str | None = None  # the first unseen task warned about at inference
        # Normalisation statistics for the photometric jitter (not saved: the processor pipeline holds them).
        image_stats = dataset_stats if dataset_stats is not None else getattr(meta, "stats", None)
        self.augment = GlobalCameraAugment(config, image_stats, ("lpaf", "LpafPolicy"))
        self._warned_extra_images = False

        # --- vision encoder, one for every camera --------------------------------------------------------
        _, height, width = config.stream_features[self.roles.reference].shape
        if config.vision_pretrained:
            self.vision = TimmEncoder(config.vision_pretrained, config.vision_timm_model, (height, width))
        else:
            self.vision = ViTEncoder(
                (height, width),
                config.vision_patch_size,
                config.vision_width,
                config.vision_depth,
                config.vision_heads,
                config.vision_mlp_ratio,
                stem=config.vision_stem,
            )
        vdim = self.vision.out_dim
        token_counts = [self.vision.num_tokens((height, width))]
        token_counts += [
            self.vision.num_tokens(tuple(config.stream_features[k].shape[1:])) for k in self.roles.wrist
        ]
        self.num_visual_tokens = sum(token_counts)
        self.token_counts = token_counts
        # One learned embedding per camera slot (slot 0 = the global view), added before the fusion so that
        # it can tell global tokens from wrist tokens.
        self.camera_embed = nn.Parameter(torch.randn(len(token_counts), vdim) * 0.02)

        # --- fusion ------------------------------------------------------------------------------------
        self.fusion = make_fusion(
            config, self.num_visual_tokens, vdim, self.vision.token_grid((height, width))
        )

        # --- policy: projection, language, state, action head -------------------------------------------
        dim = config.dim_model
        self.visual_proj = nn.Linear(vdim, dim)
        self.visual_pos = nn.Parameter(torch.randn(1, self.num_visual_tokens, dim) * 0.02)
        self.language = LanguageEncoder(config.language_vocab_size, dim)
        self.state_proj = nn.Linear(config.state_feature_dim, dim) if config.state_feature_dim else None
        self.state_skip = None
        if config.action_state_skip:  # actions = head output + a linear map of the state (identity at start)
            action_dim = config.action_feature.shape[0]
            self.state_skip = nn.Linear(config.state_feature_dim, action_dim)
            nn.init.zeros_(self.state_skip.bias)
            with torch.no_grad():
                self.state_skip.weight.copy_(torch.eye(action_dim, config.state_feature_dim))
        self.head = make_action_head(
            config.action_head,
            config.flow_steps,
            dim=dim,
            heads=config.n_heads,
            ff_dim=config.dim_feedforward,
            layers=config.n_decoder_layers,
            chunk_size=config.chunk_size,
            action_dim=config.action_feature.shape[0],
            dropout=config.dropout,
        )

        # --- persistent training state -------------------------------------------------------------------
        self.register_buffer("fusion_type_id", torch.tensor(FUSION_TYPES.index(config.fusion_type)))
        self.register_buffer(
            "curriculum_position", torch.tensor([TRAINING_STAGES.index(config.training_stage), 0])
        )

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
            config.view_mixing,
            config.reference_pair_prob,
            single_camera=config.single_camera,
        )
        self._apply_stage_freezing()
        self.reset()

    # ------------------------------------------------------------------------------------------------------
    # Set-up helpers
    # ------------------------------------------------------------------------------------------------------
    @staticmethod
    def _resolve_roles(config: LpafConfig, dataset_root: str | Path | None) -> CameraRoles:
        """Resolve the camera roles and write them back into ``config`` (so they travel in config.json)."""
        image_keys = config.visual_keys
        if not image_keys:
            config.validate_features()  # raises the "no image feature" error
        camera_meta = read_camera_meta(dataset_root)
        roles = resolve_camera_roles(
            image_keys,
            camera_meta,
            reference=config.reference_image_key,
            auxiliary=config.auxiliary_image_keys,
            wrist=config.wrist_image_keys,
            auxiliary_angles=config.auxiliary_view_angles,
            reference_angle=config.reference_view_angle,
        )
        guessed = (
            [] if config.wrist_image_keys is not None else [k for k in roles.wrist if k not in camera_meta]
        )
        stage_one = config.training_stage == "action" and not config.pretrained_path
        log_camera_roles(roles, camera_meta_source(camera_meta, dataset_root), stage_one, guessed)
        config.reference_image_key = roles.reference
        config.auxiliary_image_keys = list(roles.auxiliary)
        config.wrist_image_keys = list(roles.wrist)
        if roles.auxiliary and all(a is not None for a in roles.auxiliary_angles):
            config.auxiliary_view_angles = [float(a) for a in roles.auxiliary_angles]
        config.reference_view_angle = roles.reference_angle
        return roles

    @staticmethod
    def _record_training_tasks(config: LpafConfig, dataset_meta: Any) -> None:
        """Add the training dataset's task strings to ``config.training_tasks`` (saved in config.json), so
        that inference can tell an instruction it never saw (another env?); None beyond MAX_TRAINING_TASKS."""
        tasks = dataset_tasks(dataset_meta)
        if tasks is None:
            return
        known = list(config.training_tasks or [])
        merged = known + [t for t in tasks if t not in known]
        config.training_tasks = merged if len(merged) <= MAX_TRAINING_TASKS else None

    @staticmethod
    def _record_training_scene(config: LpafConfig, dataset_root: str | Path | None) -> None:
        """Set ``config.training_landmark`` (saved in config.json) from the training dataset's recording log, so
        that evaluation can tell a policy run on another scene than it was trained on. A stage on a dataset of
        the other scene than the checkpoint it starts from makes it None; a dataset without the log leaves it."""
        landmark = read_scene_landmark(dataset_root)
        if landmark is None or config.training_landmark == landmark:
            return
        if config.training_landmark is None:
            config.training_landmark = landmark
            return
        logging.warning(
            f"lpaf: the checkpoint this stage starts from was trained on {scene_name(config.training_landmark)}, "
            f"this dataset ({dataset_root}) shows {scene_name(landmark)}; training_landmark is set to None (both)."
        )
        config.training_landmark = None

    def _module_group(self, param_name: str) -> str:
        if param_name.startswith("fusion."):
            return "fusion"
        if param_name.startswith("vision."):
            return "vision"
        return "policy"

    def trainable_groups(self) -> set[str]:
        """Parameter groups ('vision', 'fusion', 'policy') the current stage trains."""
        cfg = self.config
        vision = set() if cfg.vision_frozen else {"vision"}
        if cfg.training_stage == "action":
            return {"policy"} | vision
        if cfg.training_stage == "fusion" or cfg.freeze_policy:
            return {"fusion"}
        return {"fusion", "policy"} | vision

    def _apply_stage_freezing(self) -> None:
        groups = self.trainable_groups()
        for name, param in self.named_parameters():
            param.requires_grad_(self._module_group(name) in groups)

    def get_optim_params(self) -> list[dict]:
        """The parameters the current training stage trains (one AdamW group)."""
        groups = self.trainable_groups()
        return [{"params": [p for n, p in self.named_parameters() if self._module_group(n) in groups]}]

    # ------------------------------------------------------------------------------------------------------
    # Shared model pieces
    # ------------------------------------------------------------------------------------------------------
    def encode_views(self, global_images: Tensor, batch: dict[str, Tensor]) -> Tensor:
        """Un-fused encoder tokens of [global view, wrist views]: (B, 3, H, W) + batch -> (B, N, Dv)."""
        images = [global_images] + [batch[k] for k in self.roles.wrist]
        track = torch.is_grad_enabled() and any(p.requires_grad for p in self.vision.parameters())
        with torch.set_grad_enabled(track):
            if all(img.shape == images[0].shape for img in images):
                tokens = self.vision(torch.cat(images)).chunk(len(images))  # one encoder call
            else:
                tokens = [self.vision(img) for img in images]
        return torch.cat([t + self.camera_embed[i] for i, t in enumerate(tokens)], dim=1)

    def global_input(self, images: Tensor, corners: Tensor | None = None) -> Tensor:
        """The global image the encoder reads: rectified onto the reference view by the ``rectify`` fusion
        (at ``corners`` (B, 4, 2) when given, else at its prediction), as it is for every other fusion:
        (B, 3, H, W) -> (B, 3, H, W)."""
        if isinstance(self.fusion, RectifyFusion):
            return self.fusion.rectify(images, corners)
        return images

    def decoder_memory(self, fused: Tensor, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Fused tokens (B, N, Dv) + language/state of the batch -> the head's memory (B, M, D) and context
        (B, 1, D).

        Memory: [projected visual tokens + position, language token, state token]; the queries are conditioned
        on the sum of the language and state tokens, so that already the first cross-attention can look for the
        named object instead of a task-independent pattern."""
        bsize = fused.shape[0]
        memory = [self.visual_proj(fused) + self.visual_pos]  # (B, N, D)
        if OBS_LANGUAGE_TOKENS in batch:
            mask = batch.get(OBS_LANGUAGE_ATTENTION_MASK, batch[OBS_LANGUAGE_TOKENS] != 0)
            memory.append(self.language(batch[OBS_LANGUAGE_TOKENS].long(), mask))  # (B, 1, D)
        else:  # no task given: the embedding of an empty instruction
            memory.append(fused.new_zeros(bsize, 1, self.config.dim_model))
        if self.state_proj is not None:
            memory.append(self.state_proj(batch[OBS_STATE]).unsqueeze(1))  # (B, 1, D)
        return torch.cat(memory, dim=1), sum(memory[1:])

    def state_offset(self, batch: dict[str, Tensor]) -> Tensor | None:
        """The (B, 1, A) linear map of the state added to every action (``action_state_skip``), else None. The
        flow head learns the residual to a fixed offset (the map stays the identity it starts as): a target
        that depends on trained weights would let the flow loss shrink the target instead of fitting it."""
        if self.state_skip is None:
            return None
        offset = self.state_skip(batch[OBS_STATE]).unsqueeze(1)  # (B, 1, A)
        return offset.detach() if self.config.action_head == "flow" else offset

    def decode_actions(self, fused: Tensor, batch: dict[str, Tensor]) -> Tensor:
        """Fused tokens (B, N, Dv) + language/state of the batch -> normalised action chunk (B, T, A): the head's
        prediction (regressed, or sampled by the flow head) plus the state offset."""
        actions = self.head.predict(*self.decoder_memory(fused, batch))  # (B, T, A)
        offset = self.state_offset(batch)
        return actions if offset is None else actions + offset

    def action_loss(self, fused: Tensor, batch: dict[str, Tensor]) -> Tensor:
        """The head's loss (L1, or flow matching) of the batch's normalised action chunk, over its unpadded
        steps, from fused tokens (B, N, Dv)."""
        target = batch[ACTION]  # (B, T, A)
        offset = self.state_offset(batch)
        if offset is not None:
            target = target - offset
        return self.head.loss(*self.decoder_memory(fused, batch), target, batch.get("action_is_pad"))

    # ------------------------------------------------------------------------------------------------------
    # Inference path
    # ------------------------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Clear the action queue and the rectify fusion's tracked corners (call at every environment reset)."""
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        if isinstance(getattr(self, "fusion", None), RectifyFusion):
            self.fusion.reset_tracking()

    def _check_inference_batch(self, batch: dict[str, Any]) -> None:
        """Check an inference batch against what the policy was trained on: raise for missing inputs or images
        of another size, warn (once) about image inputs it ignores and a task it never saw."""
        needed = [self.roles.reference, *self.roles.wrist]
        if self.state_proj is not None:
            needed.append(OBS_STATE)
        missing = [k for k in needed if k not in batch]
        if missing:
            raise KeyError(
                f"lpaf needs the observation keys {needed} (the global camera under the reference key, plus "
                f"wrist cameras and state); missing {missing}; found {sorted(batch)}. The policy was trained "
                f"with these cameras ({self.roles.describe()}): run it where they exist (the lerobot_lpaf envs "
                "render observation.images.wrist unless --env.wrist_enabled=false) or map other camera names "
                "onto them with --rename_map."
            )
        self._check_image_sizes(batch)
        self._warn_extra_images(batch)
        self._warn_unseen_task(batch.get("task"))

    def _check_image_sizes(self, batch: dict[str, Any]) -> None:
        """Raise ValueError when a camera image (B, C, H, W) has another size than in training."""
        for key in (self.roles.reference, *self.roles.wrist):
            trained = tuple(self.config.image_features[key].shape)
            found = tuple(batch[key].shape[-3:])
            if found != trained:
                raise ValueError(
                    f"{key} is {found[1]}x{found[2]} (channels {found[0]}) but this policy was trained on "
                    f"{trained[1]}x{trained[2]} images (channels {trained[0]}; input_features of its config.json): "
                    f"evaluate at the training size (the lerobot_lpaf envs: --env.image_size={trained[1]}) or "
                    f"resize the camera images to {trained[1]}x{trained[2]}."
                )

    def _warn_extra_images(self, batch: dict[str, Any]) -> None:
        """Warn once about image inputs the policy was not trained on (it ignores them)."""
        extra = sorted(
            k for k in batch if k.startswith("observation.image") and k not in self.config.stream_features
        )
        if extra and not self._warned_extra_images:
            self._warned_extra_images = True
            logging.warning(
                f"lpaf: ignoring the image inputs {extra}: the policy was not trained on them "
                f"({self.roles.describe()})."
            )

    def _warn_unseen_task(self, tasks: str | list[str] | None) -> None:
        """Warn once when a task string is none of ``config.training_tasks`` (compared word by word, as the
        tokenizer reads them): the policy may run in another env than the one its dataset came from."""
        known = self.config.training_tasks
        if not known or tasks is None or self._warned_task is not None:
            return
        known_words = {task_words(t) for t in known}
        unseen = [
            t for t in ([tasks] if isinstance(tasks, str) else tasks) if task_words(t) not in known_words
        ]
        if unseen:
            self._warned_task = unseen[0]
            logging.warning(
                f"lpaf: the task {unseen[0]!r} is none of the {len(known)} task(s) this policy was trained on "
                f"(e.g. {known[:3]}). Is it evaluated in the env its dataset was recorded in (a policy trained "
                "on pusht3d knows nothing of buttons3d)? Evaluate with the matching --env.type, or train on a "
                "dataset of this task."
            )

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """Normalised action chunk (B, chunk_size, A) for an observation batch. The global image under the
        reference key may come from any viewpoint: it goes through the fusion like every global image."""
        self._check_inference_batch(batch)
        tokens = self.encode_views(self.global_input(batch[self.roles.reference]), batch)
        return self.decode_actions(self.fusion(tokens), batch)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs: Any) -> Tensor:
        """Next normalised action (B, A), from a queue refilled with the first ``n_action_steps`` actions of
        a new chunk whenever it runs empty."""
        if len(self._action_queue) == 0:
            chunk = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]  # (B, n, A)
            self._action_queue.extend(chunk.transpose(0, 1))
        return self._action_queue.popleft()

    # ------------------------------------------------------------------------------------------------------
    # Training path
    # ------------------------------------------------------------------------------------------------------
    @property
    def stage_id(self) -> int:
        return TRAINING_STAGES.index(self.config.training_stage)

    @property
    def curriculum_step(self) -> int:
        """Optimizer steps done in the current stage (0 when the buffer comes from another stage)."""
        stage, step = (int(v) for v in self.curriculum_position.tolist())
        return step if stage == self.stage_id else 0

    def update(self) -> None:
        """Advance the curriculum position; lerobot-train calls this after every optimizer step."""
        step = self.curriculum_step + 1
        self.curriculum_position.copy_(torch.tensor([self.stage_id, step]))

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict[str, float]]:
        """Training loss of the current stage on a normalised batch.

        ``action``: the head's action loss, L1 or flow matching (reference view, or a random global view with
        ``view_mixing``);
        ``fusion``: alignment loss only; ``joint``: action loss through the fusion on reference/auxiliary
        inputs + ``alignment_weight`` x alignment loss. Returns (loss, dict of python floats).

        Before the losses, the one-camera mode (``single_camera``) makes the pairs' synthetic views of the
        reference, and in training mode the global-camera augmentation (``global_view_augment``,
        ``photometric_augment``) changes the selected global inputs (never the wrist cameras or the reference
        target); see :mod:`lerobot_lpaf.policy.augmentation`.
        """
        cfg = self.config
        step = self.curriculum_step
        rank = process_rank_and_count()[0]  # under DDP each process draws its own views and augmentations
        generator = view_generator(cfg.multiview_seed, cfg.training_stage, step, rank)
        rectify = isinstance(self.fusion, RectifyFusion) and cfg.training_stage != "action"
        # Stage fusion's first fusion_regressor_steps train the rectify regressor alone, on every stream; the
        # view curriculum counts the steps after them.
        regressor_only, view_step = regressor_warmup(cfg, rectify, step)
        sel = self.multiview.select(batch, view_step, generator)
        info: dict[str, float] = {
            "curriculum_step": float(step),
            "active_views": float(len(sel.keys)),
            "reference_share": float((sel.view_index == 0).float().mean()),
        }
        corners = None
        if self.multiview.single_camera:  # synthetic views of the reference, their exact corners as targets
            sel.inputs, corners = self._single_camera_views(sel, generator)
        elif rectify:  # where each stream's view lands in the reference view (the regressor's targets)
            corners = self.fusion.alignment_targets(
                sel.inputs,
                sel.reference,
                sel.view_index,
                sel.keys,
                batch.get("episode_index"),  # lerobot's preprocessor passes it on (complementary data)
                self.roles.per_episode,
            )
        if rectify:
            self.fusion.update_template(sel.reference)
        augmented = self._augment_global(sel, corners, generator, info)
        if augmented is not None:
            sel.inputs, corners = augmented
        if regressor_only:
            info["regressor_only"] = 1.0
            return self._rectify_pose_loss(sel, corners, generator, info) + self.fusion.idle_mlp_term(), info
        if cfg.training_stage == "fusion":
            with torch.no_grad():
                target = self.encode_views(sel.reference, batch)
                if rectify:  # teacher forcing: rectify at the aligned corners
                    inputs = self.encode_views(self.global_input(sel.inputs, corners), batch)
                elif bool((sel.view_index == 0).all()) and augmented is None:
                    inputs = target
                else:
                    inputs = self.encode_views(sel.inputs, batch)
            warp = isinstance(self.fusion, WarpFusion)  # resample at the searched turn, learn to predict it
            angle = self.fusion.search_angle(inputs, target, sel.view_index) if warp else None
            fused = self.fusion(inputs, angle) if warp else self.fusion(inputs)
            loss = alignment_loss(fused, target, cfg.alignment_loss)
            info["alignment_loss"] = loss.item()
            if warp:
                loss = loss + weighted_pose_loss(
                    self.fusion, inputs, angle, self.config.fusion_pose_weight, info
                )
            if rectify:
                loss = loss + self._rectify_pose_loss(sel, corners, generator, info)
            return loss, info

        if rectify:  # the predicted rectification, as at inference (the regressor learns from its own loss)
            with torch.no_grad():
                predicted = self.fusion.predict_corners(sel.inputs)
            inputs = self.encode_views(self.global_input(sel.inputs, predicted), batch)
        else:
            inputs = self.encode_views(sel.inputs, batch)
        fused = self.fusion(inputs)
        action_loss = self.action_loss(fused, batch)
        info["action_loss"] = action_loss.item()
        loss = action_loss
        if cfg.training_stage == "joint":
            with torch.no_grad():
                target = self.encode_views(sel.reference, batch)
            align = alignment_loss(fused, target, cfg.alignment_loss)
            info["alignment_loss"] = align.item()
            loss = action_loss + cfg.alignment_weight * align
            if isinstance(self.fusion, WarpFusion):
                angle = self.fusion.search_angle(inputs, target, sel.view_index)
                loss = loss + weighted_pose_loss(
                    self.fusion, inputs, angle, self.config.fusion_pose_weight, info
                )
            if rectify:
                loss = loss + self._rectify_pose_loss(sel, corners, generator, info)
        return loss, info

    def _rectify_pose_loss(
        self, sel: ViewSelection, corners: Tensor, generator: torch.Generator, info: dict[str, float]
    ) -> Tensor:
        """rectify's weighted corner loss on the selected global inputs (B, 3, H, W) and their targets (B, 4, 2),
        the regressor's views photometrically jittered (stages fusion and joint)."""
        jitter = self._regressor_jitter(sel, generator)
        return weighted_pose_loss(
            self.fusion, sel.inputs, corners, self.config.fusion_pose_weight, info, jitter
        )

    def _regressor_jitter(self, sel: ViewSelection, generator: torch.Generator) -> Callable | None:
        """The photometric jitter (``fusion_rectify_jitter``) of the images the rectify fusion's corner regressor
        learns from: the rows of ``sel`` and the blocks of synthetic views made of them, each row jittered in its
        stream's normalisation (:meth:`GlobalCameraAugment.jitter`, with ``fusion_rectify_lighting``). None when
        off, and (with a warning, once) when the normalisation statistics it needs are missing."""
        strength = self.config.fusion_rectify_jitter
        if strength <= 0:
            return None
        streams = [self.roles.reference if k == SYNTHETIC_VIEWS else k for k in sel.keys]
        row_keys = [streams[i] for i in sel.view_index.tolist()]
        try:
            for key in set(row_keys):
                self._stream_range(key)
        except ValueError as err:
            if not getattr(self, "_warned_regressor_jitter", False):
                logging.warning(f"lpaf: no photometric jitter for the rectify regressor: {err}")
                self._warned_regressor_jitter = True
            return None

        lighting = self.config.fusion_rectify_lighting

        def jitter(images: Tensor) -> Tensor:  # (k * B, 3, H, W): k blocks in the rows' order
            keys = row_keys * (images.shape[0] // len(row_keys))
            return self.augment.jitter(images, keys, generator, strength, lighting)

        return jitter

    # ------------------------------------------------------------------------------------------------------
    # Global-camera augmentation and one-camera mode (training forward only)
    # ------------------------------------------------------------------------------------------------------
    def _stream_range(self, key: str) -> ImageRange:
        """The map between the normalised images of stream ``key`` and [0, 1], from the normalizer's stats."""
        return self.augment.stream_range(key)

    def _single_camera_views(self, sel: ViewSelection, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        """One-camera mode: the rows of ``sel`` whose view is :data:`SYNTHETIC_VIEWS` (``view_index`` 1) become
        random homography views of their reference image (``global_view_augment_turn_deg``) with photometric
        jitter (``single_camera_jitter``); the others stay the reference. Returns the inputs (B, 3, H, W) and the
        corners (B, 4, 2) that rectify each onto its reference image (exact; the identity for the reference).
        :meth:`GlobalCameraAugment.single_camera_views`, shared with ``lpaf_adapter``."""
        return self.augment.single_camera_views(
            sel.reference, sel.view_index != 0, self.roles.reference, generator
        )

    def _augment_global(
        self, sel: ViewSelection, corners: Tensor | None, generator: torch.Generator, info: dict[str, float]
    ) -> tuple[Tensor, Tensor | None] | None:
        """The training augmentation of the global input images ``sel.inputs`` (never the wrist cameras, never the
        reference target): a random homography view of a ``global_view_augment`` share of the rows (their
        ``corners`` (B, 4, 2), when given, moved with them), then photometric jitter of every row at strength
        ``photometric_augment`` (:meth:`GlobalCameraAugment.augment`, shared with ``lpaf_adapter``). None when
        both are off or the policy is not in training mode."""
        if not self.training:
            return None
        streams = [self.roles.reference if k == SYNTHETIC_VIEWS else k for k in sel.keys]
        row_keys = [streams[i] for i in sel.view_index.tolist()]
        return self.augment.augment(sel.inputs, row_keys, corners, generator, info)

    # ------------------------------------------------------------------------------------------------------
    # Checkpoints and Hub
    # ------------------------------------------------------------------------------------------------------
    @classmethod
    def from_pretrained(
        cls, pretrained_name_or_path: str | Path, *, config: PreTrainedConfig | None = None, **kwargs: Any
    ) -> "LpafPolicy":
        """Load an lpaf checkpoint (local directory or Hub id). Raises ValueError for a checkpoint of another
        policy type and for a fusion type that differs from the checkpoint's trained fusion; FileNotFoundError
        for a local-looking path that does not exist (instead of a Hub error about a repo id)."""
        require_checkpoint_dir(pretrained_name_or_path)
        if config is None:
            hub_keys = (
                "force_download",
                "resume_download",
                "proxies",
                "token",
                "cache_dir",
                "local_files_only",
                "revision",
            )
            config = PreTrainedConfig.from_pretrained(
                pretrained_name_or_path, **{k: kwargs[k] for k in hub_keys if k in kwargs}
            )
        if not isinstance(config, LpafConfig):
            raise ValueError(
                f"{pretrained_name_or_path} holds a {config.type!r} policy checkpoint; LpafPolicy loads 'lpaf' "
                "checkpoints only."
            )
        if not config.pretrained_path:
            config.pretrained_path = Path(pretrained_name_or_path)
        return super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)

    @classmethod
    def _load_as_safetensor(
        cls, model: "LpafPolicy", model_file: str, map_location: str, strict: bool
    ) -> "LpafPolicy":
        state = read_weights(model_file, str(resolve_safetensors_device(map_location)))
        if "fusion_type_id" not in state or "curriculum_position" not in state:
            raise ValueError(
                f"{model_file} is not an lpaf checkpoint (no 'fusion_type_id' and 'curriculum_position' entries)."
            )
        saved_fusion = FUSION_TYPES[int(state["fusion_type_id"])]
        saved_stage = TRAINING_STAGES[int(state["curriculum_position"][0])]
        if saved_fusion != model.config.fusion_type:
            if saved_stage != "action":
                raise ValueError(
                    f"{model_file} was trained with fusion_type={saved_fusion!r} (last stage "
                    f"{saved_stage!r}) but the config asks for fusion_type={model.config.fusion_type!r}: keep "
                    f"--policy.fusion_type={saved_fusion} or restart from a stage-1 checkpoint."
                )
            # A stage-1 checkpoint never trained its (identity) fusion: start the new type fresh.
            logging.info(
                f"lpaf: stage-1 checkpoint with fusion {saved_fusion!r}; new {model.config.fusion_type!r}"
                " fusion module starts as the identity."
            )
            state = {k: v for k, v in state.items() if not k.startswith("fusion.") and k != "fusion_type_id"}
        check_weight_shapes(model, state, model_file)
        missing, unexpected = model.load_state_dict(state, strict=False)
        if model.config.fusion_type != saved_fusion:
            missing = [k for k in missing if not k.startswith("fusion.") and k != "fusion_type_id"]
        if missing or unexpected:  # always strict: a partly loaded lpaf policy would act on random weights
            raise RuntimeError(
                f"{model_file} does not match this lpaf model: missing keys {missing[:8]}"
                f"{' ...' if len(missing) > 8 else ''}, unexpected keys {unexpected[:8]}"
                f"{' ...' if len(unexpected) > 8 else ''}. It was saved by another version of lerobot_lpaf or "
                "with other model sizes (vision_*, dim_model, n_decoder_layers...) than the config asks for."
            )
        warn_skipped_stage(saved_stage, model.config.training_stage, model_file)
        log_model_loading_keys(missing, unexpected)
        return model


def read_weights(model_file: str, device: str) -> dict[str, Tensor]:
    """The tensors of a safetensors file; ValueError naming the file when it is truncated or corrupt."""
    try:
        return load_file(model_file, device=device)
    except (SafetensorError, OSError) as err:
        raise ValueError(
            f"{model_file} cannot be read ({type(err).__name__}: {err}): the weights file is truncated or "
            "corrupt, e.g. by a save, copy or download that was interrupted. Load another checkpoint of the run "
            "(checkpoints/<step>/pretrained_model), download it again (a Hub id: add --force-download / "
            "force_download=True) or train again."
        ) from err


def shape_mismatch_hint(model: LpafPolicy, key: str, saved: tuple[int, ...]) -> str:
    """What a differently shaped checkpoint tensor ``key`` means, and what to do."""
    if key == "camera_embed":
        return (
            f"The checkpoint has {saved[0]} camera slots (the global view + {saved[0] - 1} wrist/extra cameras), "
            f"this config {len(model.token_counts)} (global + wrist_image_keys {list(model.roles.wrist)}). "
            f"{ROLES_ARE_FIXED} Keep the checkpoint's wrist_image_keys (drop --policy.wrist_image_keys), or "
            "train from stage 1 with the roles you want."
        )
    if key.startswith("state_proj"):
        return "The state (observation.state) has another size than in the checkpoint's dataset."
    if key.startswith("head.out"):
        return "The action has another size than in the checkpoint's dataset."
    return (
        "The config asks for other model sizes (vision_*, dim_model, n_heads, dim_feedforward, chunk_size, "
        "language_*, fusion_*) or image sizes than the checkpoint was trained with: do not override them when "
        "loading it."
    )


def check_weight_shapes(model: LpafPolicy, state: dict[str, Tensor], model_file: str) -> None:
    """Raise ValueError naming ``model_file`` when checkpoint tensors have other shapes than the model's
    (``load_state_dict`` would raise a bare torch 'size mismatch' otherwise)."""
    expected = model.state_dict()
    wrong = {
        k: (tuple(v.shape), tuple(expected[k].shape))
        for k, v in state.items()
        if k in expected and tuple(v.shape) != tuple(expected[k].shape)
    }
    if not wrong:
        return
    listed = ", ".join(f"{k}: checkpoint {a}, model {b}" for k, (a, b) in list(wrong.items())[:6])
    # Another camera count changes the token count too (visual_pos, fusion): the camera hint says it all.
    causes = {"camera_embed": wrong["camera_embed"]} if "camera_embed" in wrong else wrong
    hints = dict.fromkeys(shape_mismatch_hint(model, k, a) for k, (a, _) in causes.items())
    raise ValueError(
        f"{model_file} does not fit this lpaf model: {len(wrong)} tensor(s) have other shapes ({listed}"
        f"{' ...' if len(wrong) > 6 else ''}). {' '.join(hints)}"
    )


def warn_skipped_stage(saved_stage: str, stage: str, model_file: str) -> None:
    """Warn when stage 'joint' starts from a stage-1 checkpoint (``saved_stage``), i.e. stage 2 was skipped."""
    if stage == "joint" and saved_stage == "action":
        logging.warning(
            f"lpaf: STAGE 2 SKIPPED? Stage 'joint' (3) starts from {model_file}, a stage-1 checkpoint (its "
            "curriculum_position records stage 'action'): the fusion module starts as the identity instead of "
            "the stage-2 alignment. Unless this is intended, run stage 2 first (lerobot-train "
            "--config_path=configs/<sim>/stage2_fusion.json --policy.path=<this checkpoint's directory>), then "
            "stage 3 with --policy.path=<stage-2 run>/checkpoints/last/pretrained_model."
        )

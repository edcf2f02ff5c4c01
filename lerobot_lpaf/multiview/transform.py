"""Multi-view selection for the LPAF training stages.

Why a plain class called by the policy, not a processor step: when stage 2 starts with
``--policy.path=<stage1>/pretrained_model``, lerobot-train reloads the preprocessor pipeline saved by stage 1
and only overrides its default steps (device, normalizer, rename), so a stage-aware processor step would run
with the *stage-1* settings. The policy config, in contrast, is replaced at every stage and travels in
``config.json``. So the view selection is configured by fields of :class:`~lerobot_lpaf.policy.LpafConfig`
and applied at the top of the policy's training ``forward``, after normalisation (the auxiliary streams are
``input_features`` of the policy's config while it trains, so the normalizer handles them too; ``config.json``
lists them apart, in ``auxiliary_features``, and at inference they are simply absent).

What it does, per training stage:

- ``action``: the global input is the reference view; with ``view_mixing`` a random global stream
  (reference or any auxiliary) per sample (the DiffusionVLA multi-view data-mixing baseline).
- ``fusion`` / ``joint``: per sample, a reference/reference pair with probability ``reference_pair_prob``,
  else a reference/auxiliary pair with the auxiliary view drawn uniformly among the views the
  :class:`~lerobot_lpaf.multiview.curriculum.ViewCurriculum` enables at the current step. In the one-camera
  mode (``single_camera``) the "auxiliary" view of a pair is a synthetic view of the reference image
  (:data:`SYNTHETIC_VIEWS`, made by the policy) and the auxiliary streams are not used.

The random choices come from a ``torch.Generator`` seeded from (seed, stage, step) and, under DDP, the process's
rank (:func:`view_generator`), so a run, and a resumed run on as many processes, draw the same views.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from .camera_meta import CameraStreamMeta
from .curriculum import ViewCurriculum

STAGES = ("action", "fusion", "joint")


@dataclass(frozen=True)
class CameraRoles:
    """Which image feature is which camera. ``auxiliary_angles`` is aligned with ``auxiliary`` (for a stream
    whose azimuth is drawn per episode, the azimuth of its range farthest from the reference:
    :meth:`~lerobot_lpaf.multiview.camera_meta.CameraStreamMeta.curriculum_azimuth`); ``unused`` holds the image
    features given no role (possible when the roles are set explicitly); ``per_episode`` the auxiliary streams
    whose camera pose changes from one episode to the next (``per_episode_pose`` in ``lpaf_cameras.json``):
    their frames share a pose only within an episode."""

    reference: str
    auxiliary: tuple[str, ...]
    wrist: tuple[str, ...]
    auxiliary_angles: tuple[float | None, ...]
    reference_angle: float
    unused: tuple[str, ...] = ()
    per_episode: tuple[str, ...] = ()

    @property
    def global_keys(self) -> tuple[str, ...]:
        return (self.reference, *self.auxiliary)

    def describe(self) -> str:
        """One line naming every camera's role, e.g. for the training log."""
        angles = ("?" if a is None else f"{a:g}" for a in self.auxiliary_angles)
        aux = [
            f"{k} ({a} deg{', pose per episode' if k in self.per_episode else ''})"
            for k, a in zip(self.auxiliary, angles, strict=True)
        ]
        parts = [
            f"reference {self.reference} ({self.reference_angle:g} deg)",
            f"auxiliary (training views of stages 2-3) {aux or 'none'}",
            f"wrist/extra policy inputs {list(self.wrist) or 'none'}",
        ]
        if self.unused:
            parts.append(f"unused {list(self.unused)}")
        return "; ".join(parts)


def list_flag(values: Sequence[str | float]) -> str:
    """A list as lerobot's CLI reads it, quoted for a POSIX shell: ``'["a", "b"]'``, ``'[45.0]'``, ``'[]'``."""
    return "'" + json.dumps([float(v) if isinstance(v, int) else v for v in values]) + "'"


def role_flags(
    reference: str, auxiliary: Sequence[str], wrist: Sequence[str], angles: Sequence[float | None] = ()
) -> str:
    """The ``--policy.*`` flags that give the cameras these roles (angles only when all are known)."""
    flags = [
        f"--policy.reference_image_key={reference}",
        f"--policy.auxiliary_image_keys={list_flag(auxiliary)}",
        f"--policy.wrist_image_keys={list_flag(wrist)}",
    ]
    if auxiliary and len(angles) == len(auxiliary) and all(a is not None for a in angles):
        flags.append(f"--policy.auxiliary_view_angles={list_flag(angles)}")
    return " ".join(flags)


ROLES_ARE_FIXED = (
    "The reference and wrist cameras are inputs of the policy: stage 1 builds and trains the model on them and "
    "saves the roles in config.json, so later stages keep them. Auxiliary cameras are training-only views of "
    "the global camera from other angles (stages 2-3)."
)


def stage1_auxiliary_advice(roles: CameraRoles) -> str:
    """How to make the wrist/extra cameras that may be global views (names without 'wrist', else all of them)
    auxiliary: the stage-1 flags, as one sentence."""
    aux = tuple(k for k in roles.wrist if "wrist" not in k.rsplit(".", 1)[-1]) or roles.wrist
    keep = [k for k in roles.wrist if k not in aux]
    return (
        f"If {list(aux)} are global cameras seen from other angles, run stage 1 with "
        f"{role_flags(roles.reference, (*roles.auxiliary, *aux), keep)} (add "
        "--policy.auxiliary_view_angles='[<azimuth deg>, ...]', one per auxiliary key, for the progressive "
        "curriculum), or record the dataset with lpaf-record (it writes meta/lpaf_cameras.json)."
    )


# The flag of the one-camera mode (lpaf's and lpaf_adapter's), named by the missing-auxiliary messages.
SINGLE_CAMERA_FLAG = "--policy.single_camera=true"


def missing_auxiliary_message(roles: CameraRoles, stage: str, single_camera_option: bool = False) -> str:
    """What to do when stage ``stage`` (fusion/joint) finds no auxiliary camera, given the roles it has;
    ``single_camera_option``: the policy has the one-camera mode (``single_camera``), so the message names it
    too."""
    msg = (
        f"stage {stage!r} trains on reference/auxiliary view pairs but no auxiliary global camera is known "
        f"(camera roles: {roles.describe()})."
    )
    if single_camera_option:
        msg += (
            f" To train this stage on synthetic views of the reference camera alone (random homography views, "
            f"no auxiliary camera needed; with --policy.fusion_type=rectify their exact homographies are the "
            f"regressor's targets), pass {SINGLE_CAMERA_FLAG} (one-camera mode)."
        )
    if roles.unused:
        msg += (
            f" Name the auxiliary ones among the cameras without a role at this stage: "
            f"--policy.auxiliary_image_keys={list_flag(roles.unused)} (and "
            "--policy.auxiliary_view_angles='[<azimuth deg>, ...]', one per key, for the progressive curriculum)."
        )
    if roles.wrist:
        msg += (
            f" {ROLES_ARE_FIXED} {stage1_auxiliary_advice(roles)} Then run this stage with "
            "--policy.path=<new stage-1 run>/checkpoints/last/pretrained_model."
        )
    if not roles.unused and not roles.wrist:
        msg += " The dataset has no other camera: record views from other angles with lpaf-record."
    return msg


def resolve_camera_roles(
    image_keys: Sequence[str],
    camera_meta: Mapping[str, CameraStreamMeta] | None = None,
    *,
    reference: str | None = None,
    auxiliary: Sequence[str] | None = None,
    wrist: Sequence[str] | None = None,
    auxiliary_angles: Sequence[float] | None = None,
    reference_angle: float | None = None,
) -> CameraRoles:
    """Resolve camera roles: explicit values first, then the dataset's ``lpaf_cameras.json`` (``camera_meta``),
    then "first image feature = reference, every other image = extra (wrist-like) view".

    Raises:
        ValueError: no image keys, a key in two roles, or a configured key that is not an image feature.
    """
    image_keys = list(image_keys)
    if not image_keys:
        raise ValueError("No image feature to assign camera roles to.")
    meta = {k: v for k, v in (camera_meta or {}).items() if k in image_keys}
    for name, keys in (
        ("reference", [reference] if reference else []),
        ("auxiliary", auxiliary or []),
        ("wrist", wrist or []),
    ):
        unknown = [k for k in keys if k not in image_keys]
        if unknown:
            raise ValueError(f"{name} camera keys {unknown} are not image features; found {image_keys}.")

    if reference is None:
        refs = [k for k in image_keys if k in meta and meta[k].role == "reference"]
        reference = refs[0] if refs else image_keys[0]
    if auxiliary is None:
        auxiliary = [k for k in image_keys if k in meta and meta[k].role == "auxiliary" and k != reference]
    auxiliary = list(auxiliary)
    if wrist is None:
        wrist = [k for k in image_keys if k != reference and k not in auxiliary]
    wrist = list(wrist)
    roles_of = {reference: ["reference"]}
    for k in auxiliary:
        roles_of.setdefault(k, []).append("auxiliary")
    for k in wrist:
        roles_of.setdefault(k, []).append("wrist")
    twice = {k: r for k, r in roles_of.items() if len(r) > 1}
    if twice:
        keep = [k for k in wrist if k not in auxiliary]
        raise ValueError(
            f"camera keys given more than one role: {twice}. {ROLES_ARE_FIXED} To train "
            f"{[k for k in twice if k in auxiliary]} as auxiliary, run stage 1 with "
            f"{role_flags(reference, [k for k in auxiliary if k != reference], keep)}, then the later stages "
            "from its checkpoint."
        )

    if reference_angle is None:
        ref_meta = meta.get(reference)
        reference_angle = ref_meta.azimuth_deg if ref_meta and ref_meta.azimuth_deg is not None else 0.0
    if auxiliary_angles is None:
        angles = tuple(meta[k].curriculum_azimuth(reference_angle) if k in meta else None for k in auxiliary)
    else:
        if len(auxiliary_angles) != len(auxiliary):
            raise ValueError(
                f"one angle per auxiliary key expected: keys {auxiliary}, angles {list(auxiliary_angles)}."
            )
        angles = tuple(float(a) for a in auxiliary_angles)
    used = {reference, *auxiliary, *wrist}
    unused = tuple(k for k in image_keys if k not in used)
    per_episode = tuple(k for k in auxiliary if k in meta and meta[k].per_episode_pose)
    return CameraRoles(
        reference, tuple(auxiliary), tuple(wrist), angles, float(reference_angle), unused, per_episode
    )


def view_generator(seed: int, stage: str, step: int, rank: int = 0) -> torch.Generator:
    """CPU generator for the view choice of one training step, a pure function of (seed, stage, step, rank):
    ``rank`` is the process's rank in a data-parallel run (DDP), so that every process draws its own views for
    its own samples instead of all repeating rank 0's draws; rank 0 (and a single process) draws as before."""
    base = seed * 1_000_003 + STAGES.index(stage) * 10_007 + step
    return torch.Generator().manual_seed((base + rank * 1_000_000_007) % (2**63))


# The pseudo stream of the one-camera mode (``single_camera``): synthetic views of the reference camera, made by
# the policy from the reference images (ViewSelection.keys[1] in that mode).
SYNTHETIC_VIEWS = "synthetic views of the reference"


@dataclass
class ViewSelection:
    """The global images of one training batch.

    Attributes:
        inputs: (B, C, H, W) the global view fed to the encoder + fusion (reference or auxiliary). In the
            one-camera mode, the reference images: the policy replaces the rows whose ``view_index`` is 1 by
            synthetic views of them.
        reference: (B, C, H, W) the reference view of the same instants (alignment target).
        view_index: (B,) index into ``keys`` of each sample's input view (0 = reference).
        keys: the candidate keys, reference first (one-camera mode: the reference and :data:`SYNTHETIC_VIEWS`).
    """

    inputs: Tensor
    reference: Tensor
    view_index: Tensor
    keys: tuple[str, ...]


class MultiviewTransform:
    """Chooses, per sample, which global camera stream a training step uses (see module docstring).

    Args:
        roles: Resolved camera roles.
        stage: ``action``, ``fusion`` or ``joint``.
        curriculum: The auxiliary-view curriculum (stages fusion/joint).
        view_mixing: Stage ``action`` only: random global stream per sample.
        reference_pair_prob: Stages fusion/joint: probability of a reference/reference pair.
        single_camera: Stages fusion/joint: the one-camera mode, True (the pairs are reference/synthetic views
            of the reference, :data:`SYNTHETIC_VIEWS`; auxiliary streams are not used), False (off: a stage
            without an auxiliary camera fails with a message naming the mode's flag) or None (the caller has no
            such mode: the message does not name it).
    """

    def __init__(
        self,
        roles: CameraRoles,
        stage: str,
        curriculum: ViewCurriculum,
        view_mixing: bool = False,
        reference_pair_prob: float = 0.0,
        single_camera: bool | None = None,
    ):
        if stage not in STAGES:
            raise ValueError(f"stage must be one of {list(STAGES)}, found {stage!r}.")
        self.single_camera = bool(single_camera) and stage != "action"
        if stage != "action" and not roles.auxiliary and not self.single_camera:
            raise ValueError(missing_auxiliary_message(roles, stage, single_camera is not None))
        if view_mixing and not roles.auxiliary:
            raise ValueError("view_mixing needs auxiliary global cameras; none is known for this dataset.")
        self.roles = roles
        self.stage = stage
        self.curriculum = curriculum
        self.view_mixing = view_mixing
        self.reference_pair_prob = reference_pair_prob

    def candidate_keys(self, step: int) -> tuple[str, ...]:
        """The global streams samples may be drawn from at ``step``, reference first."""
        if self.stage == "action":
            return self.roles.global_keys if self.view_mixing else (self.roles.reference,)
        if self.single_camera:
            return (self.roles.reference, SYNTHETIC_VIEWS)
        return (self.roles.reference, *self.curriculum.active_views(step))

    def required_keys(self) -> tuple[str, ...]:
        """Streams the batch must hold for this stage (all auxiliary views, whatever the curriculum says)."""
        if (self.stage == "action" and not self.view_mixing) or self.single_camera:
            return (self.roles.reference,)
        return self.roles.global_keys

    def check_batch(self, batch: Mapping[str, Tensor]) -> None:
        missing = [k for k in self.required_keys() if k not in batch]
        if missing:
            found = sorted(k for k in batch if k.startswith("observation.image"))
            raise KeyError(
                f"training stage {self.stage!r}{' with view_mixing' if self.view_mixing else ''} needs the global "
                f"camera streams {list(self.required_keys())}; missing {missing}; image keys found: {found}."
            )
        shapes = {k: tuple(batch[k].shape) for k in self.required_keys()}
        if len(set(shapes.values())) > 1:
            raise ValueError(f"global camera streams must have the same image size, found {shapes}.")

    def select(self, batch: Mapping[str, Tensor], step: int, generator: torch.Generator) -> ViewSelection:
        """Pick each sample's input view. ``batch`` holds (B, C, H, W) images under their feature keys."""
        self.check_batch(batch)
        keys = self.candidate_keys(step)
        reference = batch[self.roles.reference]
        bsize = reference.shape[0]
        if len(keys) == 1:
            index = torch.zeros(bsize, dtype=torch.long)
        elif self.stage == "action":  # view mixing: uniform over every global stream
            index = torch.randint(0, len(keys), (bsize,), generator=generator)
        else:
            aux = torch.randint(1, len(keys), (bsize,), generator=generator)
            ref_pair = torch.rand(bsize, generator=generator) < self.reference_pair_prob
            index = torch.where(ref_pair, torch.zeros_like(aux), aux)
        if len(keys) == 1 or self.single_camera:
            inputs = reference
        else:
            stacked = torch.stack([batch[k] for k in keys])  # (K, B, C, H, W)
            index_dev = index.to(stacked.device)
            inputs = stacked[index_dev, torch.arange(bsize, device=stacked.device)]  # (B, C, H, W)
        return ViewSelection(inputs=inputs, reference=reference, view_index=index, keys=keys)

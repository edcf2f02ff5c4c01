"""The config fields of the fusion module, of the multi-view stages and of the global camera's augmentation, shared
by ``lpaf`` (:class:`LpafConfig`) and ``lpaf_adapter`` (:class:`LpafAdapterConfig`).

Both configs inherit this dataclass, so a field has one home, one default and one comment, and stays a flat
``--policy.<field>`` option of either policy type; draccus shows the comment above each field in
``lerobot-train --policy.type=lpaf --help`` and ``--policy.type=lpaf_adapter --help``. The fields whose default
differs between the two (``fusion_type``, ``alignment_weight``) stay in each config.
"""

from __future__ import annotations

from dataclasses import dataclass

FUSION_TYPES = (
    "mlp",
    "mixer",
    "affine",
    "none",
    "attention",
    "warp",
    "rectify",
)  # append only: the index is saved in checkpoints
ALIGNMENT_LOSSES = ("cos", "mse")
CURRICULA = ("progressive", "one_pass")


def check_choice(name: str, value: str, allowed: tuple[str, ...]) -> None:
    """Raise ValueError when ``value`` (of field ``name``) is not one of ``allowed``."""
    if value not in allowed:
        raise ValueError(f"`{name}` must be one of {list(allowed)}, found {value!r}.")


@dataclass
class FusionFields:
    """The fusion module's settings (see :mod:`lerobot_lpaf.policy.fusion`), how the auxiliary views enter
    stages fusion and joint (:mod:`lerobot_lpaf.multiview`), and the global camera's training-time augmentation
    and one-camera mode (:mod:`lerobot_lpaf.policy.augmentation`).

    One class, not two: draccus looks a field's comment up in the first base class only, so a second mixin's
    fields would lose their ``--help`` text.
    """

    # Hidden size of the mlp fusion (also inside warp and rectify), of the mixer's channel-mixing MLP and of the
    # attention fusion's q/k/v.
    fusion_hidden_dim: int = 64
    # Hidden size of the mixer's token-mixing MLP.
    fusion_token_hidden_dim: int = 64
    # warp and rectify fusions: hidden size of the pose predictor's head (warp: the turn predictor, which reads 4
    # channels of every global token; rectify: the corner regressor).
    fusion_pose_hidden_dim: int = 32
    # warp fusion: candidate turns over the full circle that the training-time search tries (36: every 10 deg).
    fusion_search_angles: int = 36
    # warp and rectify fusions: weight of the pose loss (the turn predictor's, the corner regressor's) in stages
    # fusion and joint.
    fusion_pose_weight: float = 1.0
    # warp fusion: the turn predictor also learns from synthetic views, the inputs resampled by a random extra
    # turn of up to this many degrees (fills the angles between the training cameras; 0: off).
    fusion_pose_augment_deg: float = 45.0
    # rectify fusion: side (pixels) of the image its homography regressor and photometric refinement read (the
    # global image as the policy's vision encoder receives it, area-resized).
    fusion_rectify_size: int = 48
    # rectify fusion: channels of the regressor's convolutions.
    fusion_rectify_width: int = 32
    # rectify fusion: starting turns (evenly spaced over the full circle) of the training-time photometric
    # alignment that finds where each auxiliary camera's view lands in the reference view.
    fusion_align_starts: int = 8
    # rectify fusion: the regressor also learns from synthetic views (training inputs warped by a random
    # homography turned by up to this many degrees, scaled, shifted and skewed; 0: off). 180 covers the full
    # circle of camera azimuths.
    fusion_rectify_turn_deg: float = 180.0
    # rectify fusion: Levenberg-Marquardt iterations (at most; they stop when converged) of the refinement of an
    # estimate from one frame (an episode's first prediction, and in training) against the mean reference view
    # (a running mean over stages fusion and joint, saved with the checkpoint), at half fusion_rectify_size, from
    # the regressor's corners: zero-mean normalised cross-correlation, blind to the light's gain and bias (0: the
    # regressor alone, unchecked).
    fusion_refine_iters: int = 30
    # rectify fusion: starts of the rescue of a doubtful refinement. A fit whose rectified image matches the mean
    # reference view poorly in local contrast (edges and texture, blind to a light that changes across the
    # picture) is fitted again from this many starts around the regressor's corners (scaled by 0.8 / 1.25,
    # turned by +-17 degrees, then both; at most 9), 10 iterations each; the best in local contrast goes on and
    # replaces the first fit if it matches better. 1: no rescue. Checkpoints saved without it load with this
    # default.
    fusion_refine_starts: int = 5
    # Stages fusion and joint: strength of the photometric jitter (lerobot_lpaf.policy.augmentation:
    # brightness, contrast, colour, bias, noise, distractor blobs) of every image the rectify fusion's corner
    # regressor learns from, real and synthetic views (their targets stay the geometric ones), so that it does not
    # take the light of the training data for granted; needs the dataset's image statistics (lerobot-train
    # passes them). lpaf_adapter jitters the images its base's encoder receives, mapped to [0, 1] by probing the
    # base's preprocessing with a black and a white frame. 0: off.
    fusion_rectify_jitter: float = 1.0
    # ... with a room's light as well: a gain field across the picture, tone curves and one band of grey levels
    # recoloured (a wall, floor or table of another colour), so that a light from another side or a repainted
    # wall does not move the regressor's corners (lerobot_lpaf.policy.augmentation.photometric_jitter's
    # ``lighting``). false: the camera-like jitter alone (the regressor of the checkpoints shipped before it).
    fusion_rectify_lighting: bool = True
    # Stage fusion with fusion_type=rectify: its first N steps train the corner regressor alone, on every
    # auxiliary stream at once (no encoder pass: a step costs about a quarter of a fusion step); the fusion
    # loss and the view curriculum start after them (set stage 2's steps to N + its fusion steps). A regressor
    # trained a few hundred steps more lands its corners in the refinement's basin far more often (see
    # examples/results/buttons3d_appearance_rescue_3seeds). 0: off.
    fusion_regressor_steps: int = 0
    # rectify fusion, inference: iterations (at most) of a re-fit of each episode's kept corners from themselves,
    # at fusion_rectify_size: at the episode's second prediction, then as fusion_track_every and
    # fusion_track_drop say (the camera stays put or drifts within an episode; reset() forgets them). 0:
    # estimate every prediction anew.
    fusion_track_iters: int = 5
    # rectify fusion: the least score (ZNCC of the rectified global image with the mean reference view, in
    # [-1, 1]) a fit needs to be trusted; a fit below it (or with degenerate corners) falls back to the corners
    # kept from the episode's previous prediction, else to the regressor's raw corners if they pass and beat the
    # identity, else to the identity (no warp). Checkpoints saved without it load with this default.
    fusion_min_score: float = 0.5
    # rectify fusion, inference: predictions between two re-fits of the kept corners while their score holds
    # (every prediction re-scores them, which is cheap); 0: re-fit only when the score drops.
    fusion_track_every: int = 20
    # rectify fusion, inference: re-fit the kept corners when their score falls this much below the score they
    # had at the first prediction after their last fit (or below fusion_min_score). 0.03 is about a 1-pixel
    # misalignment at 96 px.
    fusion_track_drop: float = 0.03
    # Alignment loss between the reference view's features and the fused auxiliary view's (paper eq. 4): cos (1 -
    # cosine similarity per token, averaged; the paper's best) or mse.
    alignment_loss: str = "cos"

    def check_fusion_fields(self, fusion_type: str) -> None:
        """Raise ValueError naming the fusion settings that are not allowed (``fusion_type`` included)."""
        check_choice("fusion_type", fusion_type, FUSION_TYPES)
        check_choice("alignment_loss", self.alignment_loss, ALIGNMENT_LOSSES)
        if self.fusion_regressor_steps < 0 or (self.fusion_regressor_steps and fusion_type != "rectify"):
            raise ValueError(
                "fusion_regressor_steps trains the rectify fusion's corner regressor: it must be >= 0, and 0 unless "
                f"fusion_type='rectify'; found {self.fusion_regressor_steps} with fusion_type={fusion_type!r}."
            )
        if self.fusion_rectify_jitter < 0:
            raise ValueError(f"`fusion_rectify_jitter` must be >= 0, found {self.fusion_rectify_jitter}.")
        if (
            self.fusion_search_angles < 2
            or self.fusion_pose_hidden_dim < 1
            or self.fusion_pose_weight < 0
            or not 0 <= self.fusion_pose_augment_deg <= 180
        ):
            raise ValueError(
                "warp fusion settings: fusion_search_angles must be >= 2, fusion_pose_hidden_dim >= 1, "
                "fusion_pose_weight >= 0 and fusion_pose_augment_deg in [0, 180], found "
                f"{self.fusion_search_angles}, {self.fusion_pose_hidden_dim}, {self.fusion_pose_weight} and "
                f"{self.fusion_pose_augment_deg}."
            )
        if (
            self.fusion_rectify_size < 16
            or self.fusion_rectify_width < 1
            or self.fusion_align_starts < 1
            or not 0 <= self.fusion_rectify_turn_deg <= 180
            or self.fusion_refine_iters < 0
            or self.fusion_track_iters < 0
            or not 1 <= self.fusion_refine_starts <= 9
        ):
            raise ValueError(
                "rectify fusion settings: fusion_rectify_size must be >= 16, fusion_rectify_width >= 1, "
                "fusion_align_starts >= 1, fusion_rectify_turn_deg in [0, 180], fusion_refine_iters >= 0, "
                "fusion_track_iters >= 0 and fusion_refine_starts in [1, 9], found "
                f"{self.fusion_rectify_size}, {self.fusion_rectify_width}, {self.fusion_align_starts}, "
                f"{self.fusion_rectify_turn_deg}, {self.fusion_refine_iters}, {self.fusion_track_iters} and "
                f"{self.fusion_refine_starts}."
            )
        if (
            not -1.0 <= self.fusion_min_score <= 1.0
            or self.fusion_track_every < 0
            or self.fusion_track_drop < 0
        ):
            raise ValueError(
                "rectify fusion checks: fusion_min_score must be in [-1, 1], fusion_track_every >= 0 and "
                f"fusion_track_drop >= 0, found {self.fusion_min_score}, {self.fusion_track_every} and "
                f"{self.fusion_track_drop}."
            )

    # --- how the auxiliary views enter stages fusion and joint (see lerobot_lpaf.multiview)
    # Stages fusion/joint: share of samples that are reference/reference pairs, so the fusion stays the
    # identity on the reference view.
    reference_pair_prob: float = 0.2
    # How auxiliary views enter stages fusion/joint: progressive (groups by increasing |azimuth - reference
    # azimuth|, e.g. +-45 then +-90) or one_pass (all at once).
    curriculum: str = "progressive"
    # Optimizer steps between adding the next group of auxiliary views (progressive curriculum).
    curriculum_steps_per_view: int = 500
    # Seed of the per-sample view choice (combined with stage and step: a resumed run draws the same views).
    multiview_seed: int = 0

    def check_multiview_fields(self) -> None:
        """Raise ValueError naming the multi-view setting that is not allowed."""
        check_choice("curriculum", self.curriculum, CURRICULA)
        if not 0.0 <= self.reference_pair_prob <= 1.0:
            raise ValueError(f"`reference_pair_prob` must be in [0, 1], found {self.reference_pair_prob}.")
        if self.curriculum_steps_per_view < 1:
            raise ValueError(
                f"`curriculum_steps_per_view` must be >= 1, found {self.curriculum_steps_per_view}."
            )

    # --- the global camera's training-time augmentation and the one-camera mode (lerobot_lpaf.policy.augmentation)
    # Training forward only (never at inference), the global (reference) camera only, never the wrist/extra
    # cameras: applied to the global image the stage feeds the policy (lpaf's stage action: the reference view, or
    # the mixed views with view_mixing; stages fusion/joint of lpaf and lpaf_adapter: the input view of each pair,
    # not the reference view it is aligned with).
    # Probability that a training sample's global image is replaced by a random homography view of it, from the
    # family of the rectify fusion's synthetic views (turned by up to global_view_augment_turn_deg, scaled
    # 0.6-1.6, shifted, skewed; with the rectify fusion in stages fusion/joint its corner target moves with it).
    # 0: off (the default).
    global_view_augment: float = 0.0
    # Largest turn (deg) of the random homography views of global_view_augment and of single_camera's synthetic
    # views (180: the full circle of camera azimuths).
    global_view_augment_turn_deg: float = 180.0
    # Strength of the photometric jitter of every training global image, on the [0, 1] image (per sample: at 1,
    # up to 3 random-colour distractor blobs, contrast and brightness x[0.7, 1.3], colour gain x[0.9, 1.1] per
    # channel, bias +-0.08, gaussian noise of std up to 0.03; the ranges scale with the strength). Needs the image
    # statistics of the normalizer (lerobot-train passes them). 0: off (the default).
    photometric_augment: float = 0.0
    # Stages fusion/joint: one-camera mode. The pairs are the reference image and a synthetic view of it (a random
    # homography view, see global_view_augment_turn_deg, plus single_camera_jitter), with reference_pair_prob
    # reference/reference pairs; the synthetic view's exact homography is the rectify fusion's corner target (no
    # alignment). Auxiliary cameras are not used, and a dataset without any is accepted. Not with fusion warp.
    single_camera: bool = False
    # single_camera: strength of the photometric jitter of the synthetic views (as photometric_augment; 0: purely
    # geometric views).
    single_camera_jitter: float = 1.0

    def check_augmentation_fields(self, fusion_type: str) -> None:
        """Raise ValueError for a value of the augmentation block that is not allowed (``fusion_type``: the
        config's, which the one-camera mode depends on)."""
        if not 0.0 <= self.global_view_augment <= 1.0:
            raise ValueError(f"`global_view_augment` must be in [0, 1], found {self.global_view_augment}.")
        if not 0.0 <= self.global_view_augment_turn_deg <= 180.0:
            raise ValueError(
                f"`global_view_augment_turn_deg` must be in [0, 180], found {self.global_view_augment_turn_deg}."
            )
        if self.photometric_augment < 0 or self.single_camera_jitter < 0:
            raise ValueError(
                "`photometric_augment` and `single_camera_jitter` must be >= 0, found "
                f"{self.photometric_augment} and {self.single_camera_jitter}."
            )
        if self.single_camera and fusion_type == "warp":
            raise ValueError(
                "`single_camera` makes a random view change per sample, but the warp fusion's turn search needs "
                "the samples of a stream to share one camera pose: use --policy.fusion_type=rectify (its corner "
                "regressor learns the synthetic views' exact homographies) or turn single_camera off."
            )

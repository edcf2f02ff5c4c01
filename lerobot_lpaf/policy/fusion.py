"""Fusion modules of LPAF: map the encoder tokens of a global view (+ the wrist tokens next to them) into the
latent space of the reference view. Every module maps (B, N, D) -> (B, N, D) and starts as the identity, so a
stage-1 policy behaves the same with or without it.

- ``mlp`` (:class:`MLPFusion`, the paper): LLaVA-style per-token two-layer MLP, residual, zero-initialised
  output layer.
- ``mixer`` (:class:`MixerFusion`, ours): one MLP-Mixer block (token-mixing MLP across the N tokens, then a
  channel-mixing MLP), residual, zero-initialised outputs. Unlike a per-token MLP it can move information
  between patch positions, which a change of viewpoint does.
- ``attention`` (:class:`AttentionFusion`, ours): input-dependent token routing, a self-attention whose queries
  carry a learned per-position offset, residual, zero-initialised output.
- ``warp`` (:class:`WarpFusion`, ours): predicts how far the camera has turned around the table and resamples
  the global token grid with the homography of that turn, then applies the paper's per-token MLP. It moves
  content between patch positions by an amount that depends on the input, with 9 learned numbers for the
  geometry and no camera calibration.
- ``rectify`` (:class:`RectifyFusion`, ours): predicts the homography that maps the global image onto the
  reference view and resamples the image with it before the encoder (any azimuth, height, distance, field of
  view, look-at offset or roll of the camera moves a table's picture by a homography), then the per-token MLP.
  Its regressor learns from photometric alignment of the reference/auxiliary pairs and from synthetic views;
  no camera calibration or pose is given.
- ``affine`` (:class:`AffineFusion`, FTM baseline): per-channel scale and shift, initialised to 1 and 0.
- ``none`` (:class:`nn.Identity`): no fusion.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from typing import NamedTuple

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from . import homography as hg
from .augmentation import random_view
from .configuration_lpaf import FUSION_TYPES, LpafConfig
from .distributed import sum_over_processes


class MLPFusion(nn.Module):
    """x + W2 GELU(W1 LN(x)) applied to every token; W2 starts at zero."""

    def __init__(self, dim: int, hidden_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.fc1 = nn.Linear(dim, hidden_dim)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden_dim, dim)
        nn.init.zeros_(self.fc2.weight)
        nn.init.zeros_(self.fc2.bias)

    def forward(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        return tokens + self.fc2(self.act(self.fc1(self.norm(tokens))))


class MixerFusion(nn.Module):
    """One MLP-Mixer block: x + TokenMLP(LN(x)^T)^T, then x + ChannelMLP(LN(x)); both outputs start at zero.

    Args:
        num_tokens: N, the (fixed) number of tokens the token-mixing MLP mixes.
        dim: D, the token width.
        token_hidden_dim: Hidden size of the token-mixing MLP.
        channel_hidden_dim: Hidden size of the channel-mixing MLP.
    """

    def __init__(self, num_tokens: int, dim: int, token_hidden_dim: int, channel_hidden_dim: int):
        super().__init__()
        self.num_tokens = num_tokens
        self.token_norm = nn.LayerNorm(dim)
        self.token_mlp = nn.Sequential(
            nn.Linear(num_tokens, token_hidden_dim), nn.GELU(), nn.Linear(token_hidden_dim, num_tokens)
        )
        self.channel = MLPFusion(dim, channel_hidden_dim)
        nn.init.zeros_(self.token_mlp[2].weight)
        nn.init.zeros_(self.token_mlp[2].bias)

    def forward(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        if tokens.shape[1] != self.num_tokens:
            raise ValueError(
                f"mixer fusion was built for {self.num_tokens} tokens, got {tokens.shape[1]} "
                "(the image sizes or cameras differ from the ones the policy was built with)."
            )
        mixed = (
            self.token_mlp(self.token_norm(tokens).transpose(1, 2)).transpose(1, 2).contiguous()
        )  # (B, N, D)
        return self.channel(tokens + mixed)


class AttentionFusion(nn.Module):
    """Input-dependent token routing: x + W_o Attention(q = LN(x) W_q + P, k = LN(x) W_k, v = LN(x) W_v).

    Each output position ``i`` has a learned query offset ``P_i``, so it can fetch the content that a change of
    viewpoint moved to another patch; unlike the mixer's fixed token-mixing map, where it looks depends on the
    input. W_o starts at zero (identity at init).

    Args:
        num_tokens: N, the (fixed) number of tokens (one learned query offset each).
        dim: D, the token width.
        hidden_dim: Width of the queries, keys and values.
        heads: Attention heads (must divide hidden_dim).
    """

    def __init__(self, num_tokens: int, dim: int, hidden_dim: int, heads: int = 4):
        super().__init__()
        if hidden_dim % heads:
            raise ValueError(f"attention fusion width {hidden_dim} must be divisible by its {heads} heads")
        self.num_tokens, self.heads = num_tokens, heads
        self.norm = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * hidden_dim)
        self.query_pos = nn.Parameter(torch.randn(1, num_tokens, hidden_dim) * 0.02)
        self.out = nn.Linear(hidden_dim, dim)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        b, n, _ = tokens.shape
        if n != self.num_tokens:
            raise ValueError(
                f"attention fusion was built for {self.num_tokens} tokens, got {n} "
                "(the image sizes or cameras differ from the ones the policy was built with)."
            )
        q, k, v = self.qkv(self.norm(tokens)).chunk(3, dim=-1)  # 3 x (B, N, H)
        q = q + self.query_pos

        def split(t: Tensor) -> Tensor:  # (B, N, H) -> (B, heads, N, H / heads)
            return t.view(b, n, self.heads, -1).transpose(1, 2)

        routed = F.scaled_dot_product_attention(split(q), split(k), split(v))  # (B, heads, N, H / heads)
        return tokens + self.out(routed.transpose(1, 2).reshape(b, n, -1))


class AffineFusion(nn.Module):
    """Per-channel scale and shift: x * scale + shift, scale = 1 and shift = 0 at init (2 x D params)."""

    def __init__(self, dim: int):
        super().__init__()
        self.scale = nn.Parameter(torch.ones(dim))
        self.shift = nn.Parameter(torch.zeros(dim))

    def forward(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        return tokens * self.scale + self.shift


# The in-plane rotation generator J in normalised image coordinates (x right, y down, homogeneous).
ROTATION_GENERATOR = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def token_centres(grid: tuple[int, int]) -> Tensor:
    """Homogeneous normalised coordinates (x, y, 1) of the token centres of a (gh, gw) grid, row-major:
    (gh * gw, 3), with grid_sample's ``align_corners=False`` convention (the image spans [-1, 1])."""
    gh, gw = grid
    ys = (2 * torch.arange(gh, dtype=torch.float32) + 1) / gh - 1
    xs = (2 * torch.arange(gw, dtype=torch.float32) + 1) / gw - 1
    y, x = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([x.flatten(), y.flatten(), torch.ones(gh * gw)], dim=-1)


class WarpFusion(nn.Module):
    """Viewpoint-adaptive resampling of the global token grid, then the paper's per-token MLP on every token.

    Geometry: a camera that orbits the table (azimuth a) sees the table plane through the homography
    ``H(a) = A R(a) A^-1`` of its reference image, where ``A`` maps the table plane to the reference image and
    ``R(a)`` turns the plane. This is the one-parameter group ``exp(a G)`` with ``G = A J A^-1``. The module
    therefore learns ``G`` (9 numbers, initialised to the in-plane rotation ``J``) and predicts the turn ``phi``
    from the global tokens. Each reference-grid position ``p`` then reads the auxiliary tokens at
    ``exp(phi G) p`` (bilinear, border tokens outside the image). The wrist tokens are not resampled. Nothing
    about the camera is given: ``G`` and ``phi`` are learned from the reference/auxiliary pairs alone.

    Training: :meth:`search_angle` finds, for every auxiliary stream in a batch, the candidate turn whose
    resampled tokens best match the reference tokens. The turn predictor regresses onto it (:meth:`pose_loss`),
    and stage 2 resamples at the searched turn (teacher forcing). At inference, and in stage 3, the predicted
    turn is used. At init ``phi = 0`` and the MLP's output layer is zero, so the module is the identity.

    Args:
        grid: (gh, gw) token grid of the global view; its gh * gw tokens come first in the sequence.
        num_tokens: N, the length of the whole (global + wrist) token sequence.
        dim: D, the token width.
        hidden_dim: Hidden size of the per-token MLP.
        pose_hidden_dim: Hidden size of the turn predictor.
        search_angles: Number of candidate turns, evenly spaced over the full circle, tried by the search.
        pose_augment: Largest extra turn (radians) of the synthetic views the turn predictor also learns from
            (:meth:`pose_loss`); 0 turns them off.
    """

    pose_channels = 4  # channels per global token the turn predictor reads (it sees the whole grid)

    def __init__(
        self,
        grid: tuple[int, int],
        num_tokens: int,
        dim: int,
        hidden_dim: int,
        pose_hidden_dim: int,
        search_angles: int,
        pose_augment: float = 0.0,
    ):
        super().__init__()
        self.grid, self.num_global = grid, grid[0] * grid[1]
        if self.num_global > num_tokens:
            raise ValueError(f"warp fusion: a {grid} global grid does not fit in {num_tokens} tokens.")
        if search_angles < 2:
            raise ValueError(f"warp fusion needs at least 2 search angles, found {search_angles}.")
        self.search_angles, self.pose_augment = search_angles, pose_augment
        self.pose_norm = nn.LayerNorm(dim)
        self.pose_reduce = nn.Linear(dim, self.pose_channels)
        self.pose_mlp = nn.Sequential(
            nn.Linear(self.num_global * self.pose_channels, pose_hidden_dim),
            nn.GELU(),
            nn.Linear(pose_hidden_dim, 2),
        )
        nn.init.zeros_(self.pose_mlp[2].weight)
        with torch.no_grad():
            self.pose_mlp[2].bias.copy_(torch.tensor([1.0, 0.0]))  # (cos, sin) of a zero turn
        self.generator = nn.Parameter(torch.tensor(ROTATION_GENERATOR))
        self.register_buffer("centres", token_centres(grid), persistent=False)  # (Ng, 3)
        self.mlp = MLPFusion(dim, hidden_dim)

    def predict_turn(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, 2) unit (cos phi, sin phi)
        reduced = self.pose_reduce(self.pose_norm(tokens[:, : self.num_global]))  # (B, Ng, 4)
        return F.normalize(self.pose_mlp(reduced.flatten(1)), dim=-1, eps=1e-6)

    def predict_angle(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B,) radians
        cos, sin = self.predict_turn(tokens).unbind(-1)
        return torch.atan2(sin, cos)

    def resample(self, tokens: Tensor, angle: Tensor) -> Tensor:
        """Global tokens read at ``exp(angle G) p`` for every grid position p: (B, N, D), (B,) -> (B, Ng, D)."""
        b, _, d = tokens.shape
        gh, gw = self.grid
        homography = torch.linalg.matrix_exp(angle[:, None, None] * self.generator)  # (B, 3, 3)
        src = torch.einsum("bij,nj->bni", homography, self.centres)  # (B, Ng, 3)
        # A point behind the camera (z <= 0, only for a degenerate G) is sent far outside the image.
        src_xy = src[..., :2] / src[..., 2:].clamp(min=1e-3)  # (B, Ng, 2)
        grid_map = tokens[:, : self.num_global].transpose(1, 2).reshape(b, d, gh, gw)  # (B, D, gh, gw)
        sampled = F.grid_sample(
            grid_map, src_xy.view(b, gh, gw, 2), mode="bilinear", padding_mode="border", align_corners=False
        )  # (B, D, gh, gw)
        return sampled.flatten(2).transpose(1, 2)  # (B, Ng, D)

    def forward(self, tokens: Tensor, angle: Tensor | None = None) -> Tensor:  # (B, N, D) -> (B, N, D)
        """Fuse tokens; ``angle`` (B,) radians overrides the predicted turn (stage-2 teacher forcing)."""
        if angle is None:
            angle = self.predict_angle(tokens)
        warped = torch.cat([self.resample(tokens, angle), tokens[:, self.num_global :]], dim=1)  # (B, N, D)
        return self.mlp(warped)

    @torch.no_grad()
    def search_angle(self, tokens: Tensor, target: Tensor, view_index: Tensor) -> Tensor:
        """The turn that best maps each stream's tokens onto the reference tokens of the same frames.

        Every candidate turn is scored by the squared error between the resampled input tokens and the
        reference tokens, both centred on their mean over the stream's samples, so that what moves between
        frames (buttons, pusher) decides, not the table and walls, which look alike from every side. The scores
        are summed over the samples of a stream (they share one camera pose); the best candidate is refined by
        a parabola through its neighbours. A stream with one sample in the batch gets turn 0.

        Args:
            tokens: (B, N, D) un-fused tokens of the input views.
            target: (B, N, D) tokens of the reference view of the same frames.
            view_index: (B,) which stream each sample comes from (0 = the reference).
        Returns:
            (B,) the turn in radians, in [-pi, pi).
        """
        k = self.search_angles
        step = 2 * math.pi / k
        candidates = self.candidate_turns(tokens.device)  # (K,)
        angle = torch.zeros(tokens.shape[0], device=tokens.device)
        for view in view_index.unique():
            members = view_index == view
            if int(members.sum()) < 2:
                continue
            inputs = tokens[members] - tokens[members].mean(0, keepdim=True)  # (M, N, D)
            ref = target[members, : self.num_global]
            ref = ref - ref.mean(0, keepdim=True)  # (M, Ng, D)
            scores = self.turn_scores(inputs, ref, "mse")  # (K,)
            best = int(scores.argmin())
            left, mid, right = scores[(best - 1) % k], scores[best], scores[(best + 1) % k]
            curvature = left - 2 * mid + right
            shift = (
                (0.5 * (left - right) / curvature).clamp(-0.5, 0.5) if curvature > 0 else scores.new_zeros(())
            )
            angle[members] = wrap_angle(candidates[best] + shift * step)
        return angle

    def candidate_turns(self, device: torch.device | str = "cpu") -> Tensor:
        """The ``search_angles`` candidate turns, evenly spaced, in [-pi, pi); the first is 0: (K,)."""
        return wrap_angle(
            torch.arange(self.search_angles, device=device) * (2 * math.pi / self.search_angles)
        )

    @torch.no_grad()
    def turn_scores(self, tokens: Tensor, target: Tensor, kind: str) -> Tensor:
        """Alignment loss (``cos`` / ``mse``, averaged over the samples) of the global tokens resampled at each
        candidate turn against the first Ng tokens of ``target``: (B, N, D), (B, >= Ng, D) -> (K,)."""
        ref = target[:, : self.num_global]
        return torch.stack(
            [
                per_sample_alignment(self.resample(tokens, turn.expand(tokens.shape[0])), ref, kind).mean()
                for turn in self.candidate_turns(tokens.device)
            ]
        )

    def pose_loss(self, tokens: Tensor, angle: Tensor) -> Tensor:
        """1 - cos(predicted turn - ``angle``), averaged: (B, N, D), (B,) -> scalar.

        In training mode with ``pose_augment > 0``, every sample also gets a synthetic view: its tokens resampled
        by a random extra turn ``delta`` in [-pose_augment, pose_augment], whose turn is ``angle - delta`` (the
        turns form a group). The streams only show a few camera poses; the synthetic views fill the angles
        between them."""
        if self.training and self.pose_augment > 0:
            delta = (torch.rand_like(angle) * 2 - 1) * self.pose_augment  # (B,)
            with torch.no_grad():
                synthetic = torch.cat([self.resample(tokens, delta), tokens[:, self.num_global :]], dim=1)
            tokens, angle = torch.cat([tokens, synthetic]), torch.cat([angle, angle - delta])
        cos, sin = self.predict_turn(tokens).unbind(-1)
        return (1.0 - (cos * torch.cos(angle) + sin * torch.sin(angle))).mean()


class CornerRegressor(nn.Module):
    """Small CNN: global image -> the corners (:mod:`.homography`) that rectify it onto the reference view.

    (B, 3, H, W) -> area-resized to (size, size) -> four stride-2 convolutions -> MLP -> (B, 4, 2) corners.
    The last layer starts at zero, so the first prediction is the identity (the canonical points)."""

    def __init__(self, size: int, width: int, hidden_dim: int):
        super().__init__()
        self.size = size
        layers: list[nn.Module] = []
        in_ch, side = 3, size
        for i in range(4):
            out_ch = width // 2 if i == 0 else width
            layers += [
                nn.Conv2d(in_ch, out_ch, 5 if i == 0 else 3, stride=2, padding=2 if i == 0 else 1),
                nn.GELU(),
            ]
            in_ch, side = out_ch, (side + 1) // 2
        self.features = nn.Sequential(*layers, nn.Flatten())
        self.head = nn.Sequential(
            nn.Linear(in_ch * side * side, hidden_dim), nn.GELU(), nn.Linear(hidden_dim, 8)
        )
        nn.init.zeros_(self.head[2].weight)
        nn.init.zeros_(self.head[2].bias)

    def forward(self, images: Tensor) -> Tensor:  # (B, 3, H, W) -> (B, 4, 2)
        small = images
        if images.shape[-2:] != (self.size, self.size):
            small = F.interpolate(images, size=(self.size, self.size), mode="area")
        offsets = self.head(self.features(small)).view(-1, 4, 2)
        return hg.canonical(images.device, offsets.dtype) + offsets


class AlignmentPool(NamedTuple):
    """The solutions a stream's alignment weighs (:meth:`RectifyFusion._weigh_rivals`): the leader first."""

    corners: Tensor  # (K, 4, 2)
    totals: Tensor  # (K,) the sum of each one's mean score over the sightings (float64)
    sightings: int


class RectifyFusion(nn.Module):
    """Rectification of the global image onto the reference view, then the paper's per-token MLP.

    Geometry: a camera moved anywhere above a planar workspace sees it through a homography of the reference
    image. :class:`CornerRegressor` predicts that homography from the global image alone (four corners) and
    :meth:`rectify` resamples the image with it before the vision encoder; the tokens of the rectified image
    then go through the per-token MLP (:meth:`forward`), which absorbs what a homography cannot (what stands
    off the plane, what the moved camera does not see). Nothing about the camera is given.

    Training (the policy's ``forward``): :meth:`alignment_targets` finds, for every auxiliary stream, the corners
    that align its images with the reference images of the same frames (zero-mean normalised
    cross-correlation, multi-start, cached per stream, or per stream and episode for a stream whose pose is
    drawn per episode, and refined at every step; the first alignment's runners-up are weighed on the next
    ``align_sightings`` sightings, so that the target is the solution the most frames agree on); the reference
    stream's target is the identity.
    The regressor regresses onto those targets and onto synthetic views (:meth:`pose_loss`), reading
    photometrically jittered copies of them (the policy's ``fusion_rectify_jitter``) with each channel's mean
    and std matched to the template's (:meth:`match_photometry`). Stage 2 rectifies with the targets (teacher
    forcing); stage 3 and inference with the prediction (:meth:`predict_corners`: refined, checked, with
    fallbacks, tracked within an episode). At init the prediction is the identity and the MLP's output layer
    is zero, so the module is the identity.

    Under DDP (``torchrun --nproc-per-node=N lerobot-train``): each rank holds the same parameters (DDP averages
    the gradients), the same ``template`` / ``template_count`` (:meth:`update_template` sums every rank's
    reference images of the step over the processes, so the template is the mean over all ranks' images and the
    count the number of images all ranks have seen; DDP's buffer broadcast from rank 0 then changes nothing),
    and its own ``_targets``: each rank aligns and caches the streams (and episodes) of its own batches, so a
    stream's target may differ slightly between ranks and the regressor learns from their mean. Saved (rank 0's
    ``model.safetensors``, as in a single process): the parameters, ``template`` and ``template_count``; not
    saved: ``_targets`` and ``_rivals`` (realigned from ``align_starts`` turns by the next run, resumed or next stage),
    ``_tracked`` and ``fixed_corners``.

    Args:
        dim: D, the token width.
        hidden_dim: Hidden size of the per-token MLP.
        regressor_size: Side of the image the regressor reads.
        regressor_width: Channels of the regressor.
        regressor_hidden_dim: Hidden size of the regressor's head.
        align_starts: Starting turns of the training-time alignment.
        synthetic_turn: Largest turn (radians) of the synthetic views; 0 turns them off.
        refine_iters: Levenberg-Marquardt iterations (at most) of the refinement against the template of an
            estimate from one frame (at half the regressor's size); 0: the regressor alone.
        track_iters: Iterations (at most) of a re-fit of the tracked corners within an episode (at the
            regressor's size); 0: no tracking, every call estimates anew.
        min_score: The confidence check's least score (ZNCC against the template, in [-1, 1]).
        track_every: Calls between two re-fits of the tracked corners (0: only when their score drops).
        track_drop: Fall of the tracked corners' score that triggers a re-fit.
        refine_starts: Starts of the rescue of a doubtful estimate from one frame: when the fit from the
            regressor's corners matches the template poorly in local contrast (below ``rescue_below``), the
            :func:`.homography.local_starts` around those corners are fitted too (``start_iters`` iterations
            each), the best in local contrast goes on, and it replaces the first fit if it matches better.
            1: no rescue.
    """

    align_samples = 8  # frames per stream and step the alignment uses (the stream's pose is shared)
    # A stream's first alignment keeps up to this many runners-up (distinct solutions of the multi-start fit)
    # and scores them on the stream's next ``align_sightings - 1`` sightings: the target is the solution with
    # the best mean score over them, not the first batch's winner. A nearly symmetric scene (buttons3d's
    # square table seen from -90 degrees) has a wrong solution that wins on some batches.
    align_rivals = 2
    align_sightings = 32
    synthetic_per_image = 2  # synthetic views per training image in the corner loss
    # The rescue (refine_starts > 1): the local-contrast ZNCC below which a fit is doubtful (right fits score
    # about 0.45-0.75 on buttons3d under the appearance draws, wrong ones mostly below 0.4), the iterations of
    # every start before one is picked (of refine_iters in all), and the window (pixels at the regressor's
    # size) of the local contrast.
    rescue_below = 0.45
    start_iters = 10
    contrast_window = 9

    def __init__(
        self,
        dim: int,
        hidden_dim: int,
        regressor_size: int,
        regressor_width: int,
        regressor_hidden_dim: int,
        align_starts: int,
        synthetic_turn: float,
        refine_iters: int = 0,
        track_iters: int = 0,
        min_score: float = 0.5,
        track_every: int = 20,
        track_drop: float = 0.03,
        refine_starts: int = 1,
    ):
        super().__init__()
        self.regressor = CornerRegressor(regressor_size, regressor_width, regressor_hidden_dim)
        self.refine_iters, self.track_iters = refine_iters, track_iters
        self.min_score, self.track_every, self.track_drop = min_score, track_every, track_drop
        if not 1 <= refine_starts <= len(hg.LOCAL_STARTS):
            raise ValueError(
                f"RectifyFusion: refine_starts must be in [1, {len(hg.LOCAL_STARTS)}], found {refine_starts}"
            )
        self.refine_starts = refine_starts
        # The mean reference view the prediction is refined against (normalised images, regressor size): a
        # running mean over the reference images of stages 2 and 3, saved with the checkpoint. The alignment
        # compares by zero-mean normalised cross-correlation, so its gain and bias (the light of the training
        # data) do not matter.
        self.register_buffer("template", torch.zeros(1, 3, regressor_size, regressor_size))
        self.register_buffer("template_count", torch.zeros(()))
        # Inference (see reset_tracking): per batch row, the corners kept between calls, the score later scores
        # are compared with and whether they passed the confidence check; the calls since they were fitted
        # (-1: estimated at this episode's first call, re-fitted at its second).
        self._tracked: Tensor | None = None
        self._tracked_score: Tensor | None = None
        self._confident: Tensor | None = None
        self._since = 0
        # ... and what re-scoring and warping with them needs, computed once per set of corners.
        self._check: hg.ScoreCheck | None = None
        self._grids: dict[tuple[int, ...], Tensor] = {}
        self._stats: tuple[tuple[int | None, float], tuple[Tensor, Tensor]] | None = None  # _template_stats
        self._contrast: tuple[tuple[int | None, float], Tensor] | None = None  # _template_contrast
        self.mlp = MLPFusion(dim, hidden_dim)
        self.align_starts, self.synthetic_turn = align_starts, synthetic_turn
        # Stream key, or (stream key, episode index) for a per-episode stream -> its aligned corners (4, 2), this
        # process only.
        self._targets: dict[str | tuple[str, int], Tensor] = {}
        # ... and, for its first ``align_sightings`` sightings, the runners-up of its first alignment.
        self._rivals: dict[str | tuple[str, int], AlignmentPool] = {}
        # Corners (4, 2) used instead of the prediction when set: the oracle evaluation gives the exact
        # homography of a known camera pose here (``lerobot_lpaf.tools.evaluate.rollout.set_oracle``). Not saved.
        self.fixed_corners: Tensor | None = None

    def predict_corners(self, images: Tensor) -> Tensor:  # (B, 3, H, W) -> (B, 4, 2)
        """The corners that rectify ``images``, checked before they are trusted.

        Without refinement (``refine_iters == 0`` or no template yet): the regressor's (:meth:`regress`).
        Otherwise (:meth:`_estimate`) the regressor's corners are refined against the template (zero-mean
        normalised cross-correlation, Levenberg-Marquardt, :func:`.homography.refine_scored`, at half the
        regressor's size) and the fit is trusted if it passes the confidence check: plausible corners
        (:func:`.homography.plausible_corners`) and a score of at least ``min_score``. A fit that fails it
        falls back, in this order, to: the corners kept from the episode's previous call (inference); the
        regressor's unrefined corners if they pass the check and score better than the identity; the identity
        (no warp). A blank, corrupted or unrelated frame therefore never warps the image away.

        At inference each batch row's corners are kept between calls (:meth:`_track`; the camera is fixed or
        drifts slowly within an episode): a call only re-scores them (cheap), re-fits them from themselves with
        ``track_iters`` iterations at the regressor's size at the episode's second call (the first call's fit
        is a coarse one), then every ``track_every`` calls (0: never again) and whenever the score falls by
        ``track_drop`` below its reference or below ``min_score``, and keeps them when that fit fails the
        check. :meth:`reset_tracking` forgets them."""
        if self.fixed_corners is not None:
            return self.fixed_corners.to(images.device, images.dtype).expand(images.shape[0], 4, 2)
        if self.refine_iters <= 0 or float(self.template_count) == 0:
            return self.regress(images)
        with torch.no_grad():
            tracked = self._tracked
            if (
                not self.training
                and tracked is not None
                and tracked.shape[0] == images.shape[0]
                and self.track_iters
            ):
                return self._track(images).to(images.dtype)
            corners, confident = self._estimate(self._small(images))
            if not self.training:
                self._confident = confident
                self._since = -1  # the estimate is a coarse one, which the next call re-fits at the full size
                self._keep(corners)
            return corners.to(images.dtype)

    def _keep(self, corners: Tensor) -> None:
        """Keep ``corners`` (B, 4, 2) for the next calls; the score they get at the next one is what later
        scores are compared with."""
        self._tracked, self._tracked_score, self._check, self._grids = corners, None, None, {}

    def _accept(self, corners: Tensor, score: Tensor) -> Tensor:
        """The confidence check: plausible corners that score at least ``min_score``. (B, 4, 2), (B,) -> (B,)."""
        return hg.plausible_corners(corners) & (score >= self.min_score)

    def idle_mlp_term(self) -> Tensor:
        """Zero times the per-token MLP's parameters, (): added to the loss of a step that trains the regressor
        alone, so that every trained parameter is in the graph (DDP needs it)."""
        return 0.0 * sum(p.sum() for p in self.mlp.parameters())

    def regress(self, images: Tensor) -> Tensor:
        """The regressor's corners for ``images`` (B, 3, H, W) -> (B, 4, 2), read after
        :meth:`match_photometry`, so that a gain and a bias of the light do not move them."""
        return self.regressor(self.match_photometry(images))

    def _small(self, images: Tensor) -> Tensor:
        """``images`` (B, 3, H, W) area-resized to the regressor's size (what the regressor, the template and
        the alignment see)."""
        size = self.regressor.size
        return (
            images if images.shape[-2:] == (size, size) else F.interpolate(images, (size, size), mode="area")
        )

    def match_photometry(self, images: Tensor) -> Tensor:
        """What the regressor reads, in training and at inference: ``images`` at the regressor's size with each
        channel's mean and standard deviation set to the template's, (B, 3, H, W) -> (B, 3, size, size). A
        dimmer or brighter light, another exposure or white balance (a gain and a bias per channel) give it the
        same input. Before a template exists: zero mean, unit variance."""
        small = self._small(images)
        std, mean = torch.std_mean(small, dim=(-2, -1), keepdim=True)
        t_std, t_mean = self._template_stats()
        scale = t_std.to(small.dtype) / (std + 1e-3)
        return small * scale + (t_mean.to(small.dtype) - mean * scale)

    def _template_stats(self) -> tuple[Tensor, Tensor]:
        """The template's per-channel standard deviation and mean (1, 3, 1, 1) each; 1 and 0 before a template
        exists. Cached until the template changes."""
        # (An inference tensor, a module built in inference mode, has no version counter: not cached.)
        key = self._template_key()
        if self._stats is None or self._stats[0] != key or key[0] is None:
            if key[1] == 0:
                stats = (
                    torch.ones_like(self.template[..., :1, :1]),
                    torch.zeros_like(self.template[..., :1, :1]),
                )
            else:
                stats = torch.std_mean(self.template, dim=(-2, -1), keepdim=True)
            self._stats = (key, stats)
        return self._stats[1]

    def _template_key(self) -> tuple[int | None, float]:
        """What identifies the template's current content (None for an inference tensor, which has no version
        counter: then nothing derived from it is cached)."""
        return (None if self.template.is_inference() else self.template._version, float(self.template_count))

    def _template_contrast(self) -> Tensor:
        """The template's :func:`.homography.local_contrast` at half the regressor's size (where the fits are
        scored), (1, 3, s / 2, s / 2); cached until the template changes."""
        key = self._template_key()
        if self._contrast is None or self._contrast[0] != key or key[0] is None:
            side = self.regressor.size // 2
            contrast = hg.local_contrast(self.template.float(), self.contrast_window)
            self._contrast = (key, F.interpolate(contrast, (side, side), mode="area"))
        return self._contrast[1]

    def _contrast_score(self, contrast: Tensor, corners: Tensor) -> Tensor:
        """ZNCC of rectified local-contrast images ``contrast`` (B, 3, s, s) with the template's, at half the
        regressor's size (where the fits are made): (B, 4, 2) -> (B,)."""
        return hg.ncc_score(contrast, self._template_contrast(), corners, self.regressor.size // 2)

    def _rescue(self, small: Tensor, raw: Tensor, refined: Tensor, score: Tensor) -> tuple[Tensor, Tensor]:
        """The rescue of doubtful fits (see ``refine_starts``): ``small`` (B, 3, s, s), the regressor's corners
        ``raw`` and their fit ``refined`` (B, 4, 2) with its ZNCC ``score`` (B,) -> the same two, with the rows
        whose fit matches the template poorly in local contrast (plain ZNCC ranks a wrong fit higher under
        a room's light more often) fitted again from the local starts, when that matches better."""
        k, side = self.refine_starts, self.regressor.size // 2
        if k == 1 or self.refine_iters <= self.start_iters:
            return refined, score
        contrast = hg.local_contrast(small, self.contrast_window)
        first = self._contrast_score(contrast, refined)  # (B,)
        rows = (first < self.rescue_below).nonzero().flatten()
        if not len(rows):
            return refined, score
        n = len(rows)
        starts = hg.local_starts(raw[rows], k).flatten(0, 1)  # (n * K, 4, 2)
        fitted, _ = hg.refine_scored(
            small[rows].repeat_interleave(k, 0), self.template, starts, (self.start_iters,), (side,)
        )
        pick = self._contrast_score(contrast[rows].repeat_interleave(k, 0), fitted).view(n, k).argmax(1)
        found, found_score = hg.refine_scored(
            small[rows],
            self.template,
            fitted.view(n, k, 4, 2)[torch.arange(n), pick],
            (self.refine_iters - self.start_iters,),
            (side,),
        )
        better = self._contrast_score(contrast[rows], found) > first[rows]
        refined, score = refined.clone(), score.clone()
        refined[rows] = torch.where(better[:, None, None], found.to(refined.dtype), refined[rows])
        score[rows] = torch.where(better, found_score.to(score.dtype), score[rows])
        return refined, score

    def _estimate(self, small: Tensor) -> tuple[Tensor, Tensor]:
        """An estimate from this frame alone (an episode's first call, training), with its fallbacks: the
        images at the regressor's size (B, 3, s, s) -> corners (B, 4, 2) and whether they passed the check (B,)
        (False: the regressor's or the identity, see :meth:`predict_corners`)."""
        b, side = small.shape[0], self.regressor.size // 2
        raw = self.regress(small).float()
        # The fit at half the regressor's size: cheap, and a wide basin (the re-fits within an episode refine
        # it at the full size). Its score is that of the fit's last evaluation (at most half a pixel before).
        refined, score = hg.refine_scored(small, self.template, raw, (self.refine_iters,), (side,))
        refined, score = self._rescue(small, raw, refined, score)
        ok = self._accept(refined, score)
        if bool(ok.all()):
            return refined, ok
        # The fallbacks (the kept corners come first, in _track): the unrefined corners if they pass the check
        # and beat the identity, else the identity.
        ident = hg.canonical(small.device).expand(b, 4, 2)
        raw_score = hg.ncc_score(small, self.template, raw, side)
        raw_ok = self._accept(raw, raw_score) & (raw_score > hg.ncc_score(small, self.template, ident, side))
        corners = torch.where(ok[:, None, None], refined, torch.where(raw_ok[:, None, None], raw, ident))
        return corners, ok | raw_ok

    def _track(self, images: Tensor) -> Tensor:
        """Within an episode: the kept corners, re-scored on this frame (B, 3, H, W) and re-fitted when due (see
        :meth:`predict_corners`); rows whose kept corners never passed the check are estimated anew at the
        second call and every ``track_every`` calls. Updates the kept state; returns (B, 4, 2)."""
        assert self._tracked is not None and self._confident is not None
        corners, confident = self._tracked, self._confident
        self._since += 1
        due = self._since == 0 or (self.track_every > 0 and self._since >= self.track_every)
        if due:  # every row: a re-fit, or a new estimate where the kept corners are a fallback
            refit, retry = confident, ~confident
        else:  # the rows whose score fell
            if self._check is None:
                self._check = hg.prepare_check(self.template, corners)
            # Sampled from the full image at the template's pixels (no resizing: what matters is how the score
            # moves between calls, which it measures the same way every call).
            score = hg.checked_score(images.float(), self._check)
            if self._tracked_score is None:  # their first score: what later ones are compared with
                self._tracked_score = score
            weak = (score < self._tracked_score - self.track_drop) | (score < self.min_score)
            refit = confident & weak
            if not bool(refit.any()):
                return corners  # as they are: their score check and warp grid stay cached
            retry = torch.zeros_like(refit)
        small = self._small(images)
        corners, confident = corners.clone(), confident.clone()
        rows = refit.nonzero().flatten()
        if len(rows):
            found, found_score = hg.refine_scored(
                small[rows], self.template, corners[rows], (self.track_iters,), (self.regressor.size,)
            )
            corners[rows] = torch.where(self._accept(found, found_score)[:, None, None], found, corners[rows])
        rows = retry.nonzero().flatten()
        if len(rows):
            corners[rows], confident[rows] = self._estimate(small[rows])
        self._confident, self._since = confident, 0 if due else self._since
        self._keep(corners)  # a failed fit keeps the tracked corners (and they get a new reference score)
        return corners

    def reset_tracking(self) -> None:
        """Forget the corners kept between inference calls (a new episode: the camera may have moved)."""
        self._tracked = self._tracked_score = self._confident = self._check = None
        self._since, self._grids = 0, {}

    @torch.no_grad()
    def update_template(self, reference: Tensor) -> None:
        """Add reference images (B, 3, H, W) to the running mean the prediction is refined against (under DDP
        every rank's images of the step: a collective, called by every rank's training forward)."""
        size = self.regressor.size
        small = F.interpolate(reference, size=(size, size), mode="area")
        # Under DDP every rank adds every rank's images (one all-reduce of the sum and the count).
        added = sum_over_processes(
            torch.cat([small.sum(0).flatten(), small.new_tensor([reference.shape[0]])])
        )
        n, b = self.template_count, added[-1]
        self.template.copy_((self.template * n + added[:-1].view_as(self.template)) / (n + b))
        self.template_count.add_(b)

    def rectify(self, images: Tensor, corners: Tensor | None = None) -> Tensor:
        """Images resampled onto the reference view: (B, 3, H, W) -> (B, 3, H, W); ``corners`` (B, 4, 2)
        override the prediction (teacher forcing)."""
        if corners is not None:
            return hg.warp_images(images, corners)
        corners = self.predict_corners(images)
        if corners is not self._tracked:
            return hg.warp_images(images, corners)
        key = tuple(images.shape)  # the kept corners: their grid once per image size
        if key not in self._grids:
            self._grids[key] = hg.warp_grid(corners, images.shape[-2:])
        return hg.warp_with_grid(images, self._grids[key])

    def forward(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D), tokens of rectified images
        return self.mlp(tokens)

    @torch.no_grad()
    def alignment_targets(
        self,
        images: Tensor,
        reference: Tensor,
        view_index: Tensor,
        keys: tuple[str, ...],
        episode_index: Tensor | None = None,
        per_episode: Collection[str] = (),
    ) -> Tensor:
        """The corners that align each sample's image with its reference image: (B, 3, H, W) x 2, (B,) ->
        (B, 4, 2); ``view_index`` indexes ``keys``, the streams' names (0: the reference stream). Samples of
        one stream share one camera pose, hence one target: aligned from ``align_starts`` turns the first time
        the stream is seen, then refined from the cached target. A stream in ``per_episode`` has one pose per
        episode: its samples share a target, cached under (stream, episode), per ``episode_index`` (B,); without
        ``episode_index`` each of its samples is aligned alone and nothing is cached."""
        targets = hg.canonical(images.device).expand(images.shape[0], 4, 2).clone()
        for view in view_index.unique().tolist():
            if view == 0:
                continue  # the reference stream: identity
            rows = (view_index == view).nonzero().flatten()
            key = keys[view]
            if key not in per_episode:
                groups: list[tuple[str | tuple[str, int] | None, Tensor]] = [(key, rows)]
            elif episode_index is None:
                groups = [(None, rows[i : i + 1]) for i in range(len(rows))]
            else:
                episodes = torch.as_tensor(episode_index).reshape(-1).cpu()[rows]
                groups = [((key, int(e)), rows[episodes == e]) for e in episodes.unique().tolist()]
            for cache_key, members in groups:
                targets[members] = self._align(images, reference, members, cache_key)
        return targets

    def _align(
        self, images: Tensor, reference: Tensor, members: Tensor, cache_key: str | tuple[str, int] | None
    ) -> Tensor:
        """The corners (4, 2) shared by the samples ``members`` (one camera pose), refined from the target cached
        under ``cache_key`` (and weighed against the first alignment's runners-up, :meth:`_weigh_rivals`) or
        aligned from ``align_starts`` turns; cached again unless ``cache_key`` is None."""
        members = members[: self.align_samples]
        src, dst = images[members], reference[members]
        cached = None if cache_key is None else self._targets.get(cache_key)
        if cached is None:
            turns = torch.arange(self.align_starts, device=images.device) * (2 * math.pi / self.align_starts)
            found, scores = hg.align_candidates(
                src, dst, hg.turned_canonical(turns), (25, 25), (24, 48), max_candidates=1 + self.align_rivals
            )
            corners = found[0]
            if cache_key is not None:
                self._targets[cache_key] = corners
                if len(found) > 1 and self.align_sightings > 1:
                    self._rivals[cache_key] = AlignmentPool(found, scores.double(), 1)
            return corners
        corners, _ = hg.align_shared(src, dst, cached[None], (10,), (48,))
        self._targets[cache_key] = self._weigh_rivals(cache_key, corners, src, dst)
        return self._targets[cache_key]

    def _weigh_rivals(
        self, cache_key: str | tuple[str, int], corners: Tensor, src: Tensor, dst: Tensor
    ) -> Tensor:
        """The target of ``cache_key`` after one more sighting of its stream: ``corners`` (4, 2), the cached
        target refined on these frames ``src`` / ``dst`` (M, 3, H, W), unless a runner-up of the first
        alignment (:attr:`_rivals`) now has the better mean score over all sightings so far. The runners-up
        are scored as they are (cheap); after ``align_sightings`` sightings the leader is final."""
        pool = self._rivals.get(cache_key)
        if pool is None:
            return corners
        candidates = torch.cat([corners[None], pool.corners[1:]])  # (K, 4, 2), the leader first
        scores = (
            hg.ncc_score(
                src.repeat(len(candidates), 1, 1, 1),
                dst.repeat(len(candidates), 1, 1, 1),
                candidates.repeat_interleave(len(src), 0),
                48,
            )
            .view(len(candidates), len(src))
            .mean(1)
        )
        pool = AlignmentPool(candidates, pool.totals + scores.double(), pool.sightings + 1)
        best = int(pool.totals.argmax())
        if best != 0:  # a runner-up leads: it becomes the target (refined from the next sighting on)
            order = [best] + [i for i in range(len(candidates)) if i != best]
            pool = AlignmentPool(pool.corners[order], pool.totals[order], pool.sightings)
        if pool.sightings >= self.align_sightings:
            del self._rivals[cache_key]
        else:
            self._rivals[cache_key] = pool
        return pool.corners[0]

    def pose_loss(
        self, images: Tensor, targets: Tensor, jitter: Callable[[Tensor], Tensor] | None = None
    ) -> Tensor:
        """Corner regression loss (smooth L1, normalised image units) of the regressor on the images and, in
        training mode with ``synthetic_turn > 0``, on ``synthetic_per_image`` synthetic views of each: the image
        warped by a random homography, whose target is the image's own target moved by that homography.
        In training mode ``jitter`` (the policy's photometric jitter, :func:`.augmentation.photometric_jitter`
        in the images' normalisation) changes the appearance of every image the regressor reads, real and
        synthetic ((1 + S) * B rows: the B images, then S blocks of synthetic views in the same row order); the
        targets stay the geometric ones. (B, 3, H, W), (B, 4, 2) -> scalar."""
        if self.training and self.synthetic_turn > 0:
            with torch.no_grad():
                src = images.repeat(self.synthetic_per_image, 1, 1, 1)  # (S * B, 3, H, W)
                src_targets = targets.repeat(self.synthetic_per_image, 1, 1)
                synthetic, synthetic_targets = random_view(
                    src, max_turn_deg=math.degrees(self.synthetic_turn), targets=src_targets
                )
                images = torch.cat([images, synthetic])
                targets = torch.cat([targets, synthetic_targets])
        if self.training and jitter is not None:
            with torch.no_grad():
                images = jitter(images)
        return F.smooth_l1_loss(self.regress(images), targets, beta=0.05)


def weighted_pose_loss(
    fusion: WarpFusion | RectifyFusion,
    inputs: Tensor,
    target: Tensor,
    weight: float,
    info: dict[str, float],
    jitter: Callable[[Tensor], Tensor] | None = None,
) -> Tensor:
    """``weight`` x the pose loss of a warp or rectify fusion (its ``pose_loss(inputs, target)``: the turn
    predictor towards the searched turn (B,), or the corner regressor towards the aligned corners (B, 4, 2),
    reading its inputs through ``jitter`` when given, see :meth:`RectifyFusion.pose_loss`); logs it as
    ``pose_loss`` and the mean size of the target pose (``searched_turn_deg``, or ``aligned_shift``: the aligned
    corners' mean distance from the identity, normalised image units) into ``info``."""
    if isinstance(fusion, RectifyFusion):
        pose = fusion.pose_loss(inputs, target, jitter)
    else:
        pose = fusion.pose_loss(inputs, target)
    info["pose_loss"] = pose.item()
    if isinstance(fusion, RectifyFusion):
        info["aligned_shift"] = float((target - hg.canonical(target.device)).norm(dim=-1).mean())
    else:
        info["searched_turn_deg"] = float(target.abs().mean()) * 180.0 / math.pi
    return weight * pose


def wrap_angle(angle: Tensor) -> Tensor:
    """Angles (radians) wrapped into [-pi, pi)."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def per_sample_alignment(fused: Tensor, target: Tensor, kind: str) -> Tensor:
    """Alignment loss per sample, (B, N, D) x 2 -> (B,): mean over tokens of 1 - cosine (``cos``) or of the
    squared error (``mse``)."""
    if kind == "cos":
        return (1.0 - F.cosine_similarity(fused, target, dim=-1)).mean(-1)
    if kind == "mse":
        return (fused - target).pow(2).mean((-2, -1))
    raise ValueError(f"alignment_loss must be 'cos' or 'mse', found {kind!r}.")


def make_fusion(
    config: LpafConfig, num_tokens: int, dim: int, grid: tuple[int, int] | None = None
) -> nn.Module:
    """Build the fusion module named by ``config.fusion_type`` for sequences of ``num_tokens`` x ``dim``;
    ``grid`` is the (gh, gw) token grid of the global view (needed by ``warp``)."""
    if config.fusion_type == "mlp":
        return MLPFusion(dim, config.fusion_hidden_dim)
    if config.fusion_type == "mixer":
        return MixerFusion(num_tokens, dim, config.fusion_token_hidden_dim, config.fusion_hidden_dim)
    if config.fusion_type == "attention":
        return AttentionFusion(num_tokens, dim, config.fusion_hidden_dim)
    if config.fusion_type == "warp":
        if grid is None:
            raise ValueError(
                "fusion_type='warp' needs the global view's token grid; this encoder gives none."
            )
        return WarpFusion(
            grid,
            num_tokens,
            dim,
            config.fusion_hidden_dim,
            config.fusion_pose_hidden_dim,
            config.fusion_search_angles,
            math.radians(config.fusion_pose_augment_deg),
        )
    if config.fusion_type == "rectify":
        return RectifyFusion(
            dim,
            config.fusion_hidden_dim,
            config.fusion_rectify_size,
            config.fusion_rectify_width,
            config.fusion_pose_hidden_dim,
            config.fusion_align_starts,
            math.radians(config.fusion_rectify_turn_deg),
            config.fusion_refine_iters,
            config.fusion_track_iters,
            config.fusion_min_score,
            config.fusion_track_every,
            config.fusion_track_drop,
            config.fusion_refine_starts,
        )
    if config.fusion_type == "affine":
        return AffineFusion(dim)
    if config.fusion_type == "none":
        return nn.Identity()
    raise ValueError(f"fusion_type must be one of {list(FUSION_TYPES)}, found {config.fusion_type!r}.")

"""Training-time augmentation of the global camera images: photometric jitter and random homography views.

- :func:`photometric_jitter`: per-sample random brightness, contrast, colour balance, bias, sensor noise and a
  few synthetic distractor blobs, on images in [0, 1].
- :func:`random_view`: each image warped by a random homography of the family the ``rectify`` fusion's corner
  regressor learns from (:func:`~lerobot_lpaf.policy.homography.random_corners`: turned, scaled, shifted and
  skewed), with the corners that rectify each view back (the regressor's exact target). ``RectifyFusion``'s
  synthetic views are made by this same function.
- :class:`ImageRange`: the per-channel affine map between the normalised images the policy's ``forward`` sees
  (the lpaf preprocessor's normalizer step ran before it) and [0, 1], where the jitter's ranges are defined.

Value range: lerobot's datasets and envs give camera images as float CHW in [0, 1]; the policy's training
``forward`` receives them *normalised* (``normalization_mapping["VISUAL"]``, MEAN_STD by default, with ImageNet
mean/std under lerobot-train's default ``--dataset.use_imagenet_stats``). :func:`photometric_jitter` works in
[0, 1] (it clamps there), so the policy maps the normalised images back to [0, 1] first (:class:`ImageRange`)
and normalises the result again. :func:`random_view` is range-free: bilinear resampling commutes with the
per-channel affine normalisation, so it may run on either.

Every random draw comes from the ``generator`` argument (a CPU ``torch.Generator``; None: torch's global RNG), in
an order that does not depend on the image values, so the output is a deterministic function of the images and
the generator's state. The policies apply these in training only, to the global camera only (the wrist cameras
and inference are never touched), through :class:`GlobalCameraAugment`, which ``lpaf`` and ``lpaf_adapter`` share:
see the fields ``global_view_augment``, ``photometric_augment`` and ``single_camera`` of
:class:`~lerobot_lpaf.policy.configuration_fusion.FusionFields`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.configs import FeatureType
from torch import Tensor

from . import homography as hg

# Ranges of photometric_jitter at strength 1 (each scales linearly with the strength; 0: the identity).
BRIGHTNESS = 0.3  # multiplicative gain in [1 - 0.3, 1 + 0.3]
CONTRAST = 0.3  # contrast factor about the image's mean grey in [1 - 0.3, 1 + 0.3]
COLOUR = 0.1  # per-channel gain in [1 - 0.1, 1 + 0.1] (white balance)
BIAS = 0.08  # additive offset in [-0.08, 0.08] (all channels)
NOISE = 0.03  # per-sample gaussian noise standard deviation in [0, 0.03]
MAX_BLOBS = 3  # distractor blobs per sample: uniform in {0, ..., round(3 * strength)}
BLOB_SIZE = (0.04, 0.12)  # blob half-extents, a fraction of the image side (not scaled by the strength)
# ... and of its ``lighting`` part: a light that changes across the picture and between materials.
SHADING = 0.5  # illumination gain field 1 + g * (linear ramp in a random direction), g in [0, 0.5]
SHADING_BLOTCH = 0.3  # ... plus a smooth random field (a 4 x 4 grid, upsampled) of amplitude in [0, 0.3]
LIGHT_COLOUR = 0.25  # per-channel light colour gain in [1 - 0.25, 1]
GAMMA = 0.6  # per-channel tone curve x ** gamma, log gamma uniform in [-log 1.6, log 1.6]
RECOLOUR = 0.6  # per-channel gain in [1 - 0.6, 1 + 0.6] of one band of grey levels (a material's new colour)

__all__ = ["GlobalCameraAugment", "ImageRange", "photometric_jitter", "random_view"]


def _uniform(shape: tuple[int, ...], lo: float, hi: float, generator: torch.Generator | None) -> Tensor:
    """CPU uniform draws in [lo, hi)."""
    return torch.rand(shape, generator=generator) * (hi - lo) + lo


def _blob_masks(n: int, k: int, height: int, width: int, generator: torch.Generator | None) -> Tensor:
    """Masks of ``k`` random rectangles or ellipses per sample: (n, k, height, width) bool (CPU)."""
    centre = _uniform((n, k, 2), -1.0, 1.0, generator)  # (n, k, 2) normalised (x, y)
    half = _uniform(
        (n, k, 2), 2 * BLOB_SIZE[0], 2 * BLOB_SIZE[1], generator
    )  # half-extents, normalised units
    ellipse = torch.rand((n, k), generator=generator) < 0.5  # (n, k)
    grid = hg.pixel_centres(height, width)  # (H, W, 2)
    rel = (grid[None, None] - centre[:, :, None, None]) / half[:, :, None, None]  # (n, k, H, W, 2)
    in_rect = rel.abs().amax(-1) <= 1.0
    in_ellipse = rel.pow(2).sum(-1) <= 1.0
    return torch.where(ellipse[:, :, None, None], in_ellipse, in_rect)


def photometric_jitter(
    images: Tensor, generator: torch.Generator | None = None, strength: float = 1.0, lighting: bool = False
) -> Tensor:
    """Random photometric changes, drawn independently per sample, of images in [0, 1]: (B, 3, H, W) -> same.

    In this order, with the ranges at ``strength`` 1 (each range scales linearly with ``strength``):

    1. distractor blobs: ``{0..round(3 * strength)}`` rectangles or ellipses (half-extents 4-12 % of the image
       side, anywhere in the image, may be partly outside), each filled with a uniform random colour in [0, 1]^3;
    2. contrast: ``(x - m) * c + m``, ``c`` in [0.7, 1.3], ``m`` the sample's mean grey;
    3. brightness: gain in [0.7, 1.3];
    4. colour balance: a gain per channel in [0.9, 1.1];
    5. bias: one offset in [-0.08, 0.08] added to every channel;
    6. sensor noise: gaussian per pixel and channel, standard deviation drawn per sample in [0, 0.03];

    With ``lighting``, after the blobs (a room's light, not a camera's: it changes across the picture and
    differently for each material):

    a. shading: a gain field ``1 + g * ramp + b * blotch`` (``ramp`` linear in a random direction, in [-1, 1];
       ``blotch`` a smooth random field in [-1, 1]; ``g`` in [0, 0.5], ``b`` in [0, 0.3]) times a light colour,
       a gain per channel in [0.75, 1];
    b. tone curves: ``x ** gamma`` per channel, ``gamma`` in [1 / 1.6, 1.6] (log-uniform);
    c. recolouring: the pixels of one random band of grey levels (a smooth window, centre in [0.1, 0.9], half
       width in [0.1, 0.3]) get a gain per channel in [0.4, 1.6]: a wall, a floor or a table of another colour.

    Then clamped to [0, 1]. ``strength`` <= 0 returns the images unchanged (a copy). The input is not modified.
    The draws of ``lighting`` come after all the others, so the rest of the jitter is the same with or without
    it for the same generator state.
    Deterministic given ``generator`` (a CPU generator; None: torch's global RNG): the draws are made on the CPU
    in a fixed order and moved to the images' device.
    """
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValueError(f"photometric_jitter needs (B, 3, H, W) images, found shape {tuple(images.shape)}.")
    if strength <= 0:
        return images.clone()
    b, c, h, w = images.shape
    device, dtype = images.device, images.dtype
    s = float(strength)

    # --- all draws, CPU, fixed order ---------------------------------------------------------------------
    max_blobs = round(MAX_BLOBS * s)
    if max_blobs > 0:
        count = torch.randint(0, max_blobs + 1, (b,), generator=generator)  # (B,)
        colour = torch.rand((b, max_blobs, c), generator=generator)  # (B, K, 3)
        masks = _blob_masks(b, max_blobs, h, w, generator)  # (B, K, H, W)
        masks &= (torch.arange(max_blobs)[None] < count[:, None])[:, :, None, None]
    contrast = _uniform((b, 1, 1, 1), 1 - CONTRAST * s, 1 + CONTRAST * s, generator)
    gain = _uniform((b, 1, 1, 1), 1 - BRIGHTNESS * s, 1 + BRIGHTNESS * s, generator)
    colour_gain = _uniform((b, c, 1, 1), 1 - COLOUR * s, 1 + COLOUR * s, generator)
    bias = _uniform((b, 1, 1, 1), -BIAS * s, BIAS * s, generator)
    noise_std = _uniform((b, 1, 1, 1), 0.0, NOISE * s, generator)
    noise = torch.randn((b, c, h, w), generator=generator)  # (B, 3, H, W)
    if lighting:
        angle = _uniform((b, 1, 1), 0.0, 2 * torch.pi, generator)
        ramp_gain = _uniform((b, 1, 1, 1), 0.0, SHADING * s, generator)
        blotch = F.interpolate(_uniform((b, 1, 4, 4), -1.0, 1.0, generator), (h, w), mode="bicubic")
        blotch_gain = _uniform((b, 1, 1, 1), 0.0, SHADING_BLOTCH * s, generator)
        light_colour = _uniform((b, c, 1, 1), 1 - LIGHT_COLOUR * s, 1.0, generator)
        log_gamma = _uniform((b, c, 1, 1), -math.log1p(GAMMA * s), math.log1p(GAMMA * s), generator)
        band_centre = _uniform((b, 1, 1, 1), 0.1, 0.9, generator)
        band_half = _uniform((b, 1, 1, 1), 0.1, 0.3, generator)
        band_gain = _uniform((b, c, 1, 1), 1 - RECOLOUR * s, 1 + RECOLOUR * s, generator)
        grid = hg.pixel_centres(h, w)  # (H, W, 2)
        ramp = grid[..., 0] * torch.cos(angle) + grid[..., 1] * torch.sin(angle)  # (B, H, W), in [-1.4, 1.4]
        field = (1 + ramp_gain * ramp[:, None] / math.sqrt(2) + blotch_gain * blotch) * light_colour

    def dev(t: Tensor) -> Tensor:
        return t.to(device=device, dtype=dtype)

    # --- apply ---------------------------------------------------------------------------------------------
    out = images
    if max_blobs > 0:
        for k in range(max_blobs):  # later blobs cover earlier ones
            mask = masks[:, k, None].to(device)  # (B, 1, H, W)
            out = torch.where(mask, dev(colour[:, k, :, None, None]), out)
    if lighting:
        grey = out.mean(dim=1, keepdim=True)  # (B, 1, H, W), before the light changes it
        window = torch.clamp(1 - ((grey - dev(band_centre)) / dev(band_half)).pow(2), min=0.0)  # smooth band
        out = (out * dev(field)).clamp(0.0, 1.0).pow(dev(log_gamma.exp()))
        out = out * (1 + window * (dev(band_gain) - 1))
    mean = out.mean(dim=(1, 2, 3), keepdim=True)  # (B, 1, 1, 1) mean grey
    out = (out - mean) * dev(contrast) + mean
    out = out * dev(gain) * dev(colour_gain) + dev(bias)
    out = out + dev(noise) * dev(noise_std)
    return out.clamp(0.0, 1.0)


def random_view(
    images: Tensor,
    generator: torch.Generator | None = None,
    max_turn_deg: float = 180.0,
    targets: Tensor | None = None,
    padding: str = "border",
    repeats: int = 1,
) -> tuple[Tensor, Tensor]:
    """Each image seen through a random view change of the ``rectify`` regressor's synthetic family.

    The change is :func:`~lerobot_lpaf.policy.homography.random_corners` (turned by up to ``max_turn_deg``,
    scaled by 0.6-1.6, shifted by up to 0.15 and each corner moved by up to 0.15, normalised image units: what
    a camera moved around a table does to its picture), drawn per sample from ``generator``.

    Args:
        images: (B, C, H, W) images (any value range: bilinear resampling, ``padding`` outside the input).
        generator: CPU generator of the draws (None: torch's global RNG).
        max_turn_deg: Largest turn of the view change, degrees (180: the full circle).
        targets: (B, 4, 2) corners that rectify each *input* image onto the reference view (the regressor's
            target for it); None: the identity (the inputs are the reference view).
        padding: ``warp_images`` padding outside the input: ``border`` (nearest border pixel) or ``zeros``.
        repeats: Consecutive images that share one draw (B must be a multiple): the observation steps of one
            sample, seen by one camera (1: a draw per image).
    Returns:
        views (B, C, H, W), and corners (B, 4, 2): for each view, the corners that rectify it onto what
        ``targets`` rectify its input onto (with ``targets`` None: ``warp_images(views, corners)`` gives back the
        input, up to what left the picture). Neither carries a gradient to the random draws.
    """
    n = images.shape[0]
    if repeats < 1 or n % repeats:
        raise ValueError(f"random_view: {n} images are not groups of repeats={repeats}.")
    moves = hg.random_corners(n // repeats, generator=generator, max_turn_deg=max_turn_deg).to(
        images.device
    )  # (B / repeats, 4, 2)
    if repeats > 1:
        moves = moves.repeat_interleave(repeats, 0)  # (B, 4, 2)
    views = hg.warp_images(images, hg.invert_corners(moves), padding=padding)  # (B, C, H, W)
    if targets is None:
        return views, moves
    move_h = hg.homography_from_points(hg.canonical(images.device).expand(n, 4, 2), moves)  # (B, 3, 3)
    return views, hg.apply_homography(move_h, targets)


@dataclass
class ImageRange:
    """The per-channel affine map between normalised images (what the lpaf preprocessor's normalizer step
    gives the policy) and [0, 1]: ``normalised = unit * scale + offset``; scale and offset are (3, 1, 1).

    Build it with :meth:`from_stats` from the same statistics and mode as the normalizer step (lerobot-train
    gives the policy ``dataset_stats``; with ``--dataset.use_imagenet_stats``, the default, the camera entries
    are ImageNet's mean/std)."""

    scale: Tensor
    offset: Tensor

    @classmethod
    def from_stats(cls, stats: Mapping[str, object] | None, mode: str, eps: float = 1e-8) -> ImageRange:
        """From one camera's stats (``mean``/``std``, ``min``/``max``, ``q01``/``q99`` or ``q10``/``q90``) and the
        normalisation mode name (``IDENTITY``, ``MEAN_STD``, ``MIN_MAX``, ``QUANTILES``, ``QUANTILE10``), with
        lerobot's NormalizerProcessorStep formulas. KeyError when the mode needs stats that are missing."""
        mode = str(getattr(mode, "value", mode)).upper()
        if mode == "IDENTITY":
            return cls(torch.ones(3, 1, 1), torch.zeros(3, 1, 1))

        def stat(name: str) -> Tensor:
            if stats is None or name not in stats:
                raise KeyError(name)
            return torch.as_tensor(stats[name], dtype=torch.float32).reshape(-1, 1, 1)

        if mode == "MEAN_STD":
            mean, denom = stat("mean"), stat("std") + eps
            return cls(1.0 / denom, -mean / denom)
        bounds = {"MIN_MAX": ("min", "max"), "QUANTILES": ("q01", "q99"), "QUANTILE10": ("q10", "q90")}
        if mode not in bounds:
            raise ValueError(f"unsupported normalisation mode for the image augmentation: {mode!r}.")
        lo, hi = (stat(k) for k in bounds[mode])
        denom = torch.where(hi - lo == 0, torch.full_like(hi, eps), hi - lo)
        return cls(2.0 / denom, -2.0 * lo / denom - 1.0)

    def to_unit(self, images: Tensor) -> Tensor:
        """Normalised (B, 3, H, W) -> [0, 1] (B, 3, H, W)."""
        return (images - self.offset.to(images)) / self.scale.to(images)

    def from_unit(self, images: Tensor) -> Tensor:
        """[0, 1] (B, 3, H, W) -> normalised (B, 3, H, W)."""
        return images * self.scale.to(images) + self.offset.to(images)


class GlobalCameraAugment:
    """The training-time changes of the global camera's images that ``lpaf`` and ``lpaf_adapter`` share, on the
    normalised images their training ``forward`` receives: the one-camera mode's synthetic views
    (``single_camera``, ``single_camera_jitter``) and the augmentation (``global_view_augment``,
    ``photometric_augment``), with the turn ``global_view_augment_turn_deg``. The wrist cameras are never given
    to it.

    Args:
        config: The policy's config (the :class:`~lerobot_lpaf.policy.configuration_fusion.FusionFields` above,
            and ``normalization_mapping``, read when called: a stage's overrides are seen).
        image_stats: The normalizer's statistics (per feature key), for the photometric jitter's map to [0, 1].
        policy: The policy's name and class, for the message of missing statistics (e.g. ``("lpaf",
            "LpafPolicy")``).
    """

    def __init__(self, config: Any, image_stats: Mapping[str, Any] | None, policy: tuple[str, str]):
        self.config = config
        self.image_stats = image_stats
        self.policy = policy
        self.ranges: dict[str, ImageRange] = {}

    def stream_range(self, key: str) -> ImageRange:
        """The map between the normalised images of stream ``key`` and [0, 1], from the normalizer's stats."""
        if key not in self.ranges:
            mapping = self.config.normalization_mapping
            mode = mapping.get("VISUAL", mapping.get(FeatureType.VISUAL, "IDENTITY"))
            stats = self.image_stats
            try:
                self.ranges[key] = ImageRange.from_stats(None if stats is None else stats.get(key), mode)
            except KeyError as err:
                name, cls = self.policy
                found = "no dataset statistics" if stats is None else f"statistics of {sorted(stats)}"
                raise ValueError(
                    f"{name}: the photometric jitter (photometric_augment, single_camera_jitter) works on [0, 1] "
                    f"images and needs the normalisation statistics of {key} (its {mode} normalisation needs "
                    f"{err}); found {found}. lerobot-train passes them; building {cls} yourself, pass "
                    "dataset_stats=<the stats of the preprocessor> (or dataset_meta), or set "
                    "photometric_augment=0 and single_camera_jitter=0."
                ) from None
        return self.ranges[key]

    def jitter(
        self,
        images: Tensor,
        row_keys: Sequence[str],
        generator: torch.Generator,
        strength: float,
        lighting: bool = False,
    ) -> Tensor:
        """Photometric jitter of normalised images (B, 3, H, W), row ``i`` of stream ``row_keys[i]``: mapped to
        [0, 1], jittered (:func:`photometric_jitter`, with its ``lighting`` part when asked), normalised again."""
        ranges = [self.stream_range(k) for k in row_keys]
        rows = ImageRange(torch.stack([r.scale for r in ranges]), torch.stack([r.offset for r in ranges]))
        unit = photometric_jitter(rows.to_unit(images), generator, strength, lighting)
        return rows.from_unit(unit)  # (B, 3, H, W)

    @torch.no_grad()
    def single_camera_views(
        self,
        reference: Tensor,
        synthetic: Tensor,
        reference_key: str,
        generator: torch.Generator,
        repeats: int = 1,
    ) -> tuple[Tensor, Tensor]:
        """One-camera mode: the rows of ``reference`` (R, 3, H, W) where ``synthetic`` (R,) is true become random
        homography views of themselves (``global_view_augment_turn_deg``; ``repeats`` consecutive rows, one
        sample's observation steps, share a view) with photometric jitter (``single_camera_jitter``, in the
        normalisation of ``reference_key``); the others stay the reference. Returns the inputs (R, 3, H, W) and
        the corners (R, 4, 2) that rectify each onto its reference image (exact; the identity for the
        reference)."""
        cfg = self.config
        inputs = reference.clone()
        corners = hg.canonical(reference.device).expand(reference.shape[0], 4, 2).clone()
        rows = synthetic.nonzero().flatten().to(reference.device)
        if len(rows):
            views, moved = random_view(
                reference[rows], generator, cfg.global_view_augment_turn_deg, repeats=repeats
            )
            if cfg.single_camera_jitter > 0:
                views = self.jitter(views, [reference_key] * len(rows), generator, cfg.single_camera_jitter)
            inputs[rows], corners[rows] = views, moved
        return inputs, corners

    @torch.no_grad()
    def augment(
        self,
        images: Tensor,
        row_keys: Sequence[str],
        corners: Tensor | None,
        generator: torch.Generator,
        info: dict[str, float],
        repeats: int = 1,
    ) -> tuple[Tensor, Tensor | None] | None:
        """The augmentation of the global input images (R, 3, H, W) of a training step (never the wrist cameras,
        never the reference target): a random homography view of a ``global_view_augment`` share of the samples
        (``repeats`` consecutive rows per sample share the draw and the view; their ``corners`` (R, 4, 2), when
        given, moved with them), then photometric jitter of every row at strength ``photometric_augment``, row
        ``i`` in the normalisation of stream ``row_keys[i]``. None when both are off."""
        cfg = self.config
        if cfg.global_view_augment <= 0 and cfg.photometric_augment <= 0:
            return None
        images = images.clone()
        if cfg.global_view_augment > 0:
            chosen = torch.rand(images.shape[0] // repeats, generator=generator) < cfg.global_view_augment
            info["global_view_augment_share"] = float(chosen.float().mean())
            if repeats > 1:
                chosen = chosen.repeat_interleave(repeats)  # (R,)
            rows = chosen.nonzero().flatten().to(images.device)
            if len(rows):
                targets = None if corners is None else corners[rows]
                images[rows], moved = random_view(
                    images[rows], generator, cfg.global_view_augment_turn_deg, targets, repeats=repeats
                )
                if corners is not None:
                    corners = corners.clone()
                    corners[rows] = moved
        if cfg.photometric_augment > 0:
            images = self.jitter(images, row_keys, generator, cfg.photometric_augment)
        return images, corners

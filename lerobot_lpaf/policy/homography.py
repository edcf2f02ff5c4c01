"""Image-plane homographies for the ``rectify`` fusion: four-point parameterisation, image warping, random
views for training and the photometric alignment that finds how an auxiliary view maps onto the reference view.

Conventions: normalised image coordinates ``(x, y)`` in [-1, 1] (x right, y down), ``grid_sample``'s
``align_corners=False`` convention. A homography is given by the four *corners*: the positions in the input
image of the four canonical points :data:`CANONICAL` of the output (rectified) image. Rectifying an input
samples it, at every output pixel ``u``, at ``H u`` where ``H`` maps the canonical points onto the corners;
the identity is ``corners == CANONICAL``.

A camera moved around a planar scene sees the plane through a homography of the reference image, so four
points of the plane determine the whole change of view (any azimuth, height, distance, field of view, look-at
offset or roll); what stands off the plane is only approximately rectified.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

# The four canonical points of the rectified image: the corners of its central half, clockwise from top-left.
CANONICAL = ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))


def canonical(device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32) -> Tensor:
    """:data:`CANONICAL` as a (4, 2) tensor."""
    return torch.tensor(CANONICAL, device=device, dtype=dtype)


def homography_from_points(src: Tensor, dst: Tensor) -> Tensor:
    """The homographies mapping four points onto four points: (B, 4, 2), (B, 4, 2) -> (B, 3, 3), with H[2, 2] = 1.

    Solves the direct linear transform's 8 x 8 system (differentiable in both point sets)."""
    b = src.shape[0]
    x, y = src[..., 0], src[..., 1]  # (B, 4)
    u, v = dst[..., 0], dst[..., 1]
    one, zero = torch.ones_like(x), torch.zeros_like(x)
    rows_u = torch.stack([x, y, one, zero, zero, zero, -u * x, -u * y], dim=-1)  # (B, 4, 8)
    rows_v = torch.stack([zero, zero, zero, x, y, one, -v * x, -v * y], dim=-1)
    system = torch.cat([rows_u, rows_v], dim=1)  # (B, 8, 8)
    rhs = torch.cat([u, v], dim=1).unsqueeze(-1)  # (B, 8, 1)
    h = torch.linalg.solve(system, rhs).squeeze(-1)  # (B, 8)
    return torch.cat([h, h.new_ones(b, 1)], dim=1).view(b, 3, 3)


def pixel_centres(height: int, width: int, device: torch.device | str = "cpu") -> Tensor:
    """Normalised coordinates of the pixel centres of a (height, width) image: (height, width, 2)."""
    ys = (2 * torch.arange(height, device=device, dtype=torch.float32) + 1) / height - 1
    xs = (2 * torch.arange(width, device=device, dtype=torch.float32) + 1) / width - 1
    y, x = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([x, y], dim=-1)


def apply_homography(h: Tensor, points: Tensor) -> Tensor:
    """Points mapped by homographies: (B, 3, 3), (B, ..., 2) -> (B, ..., 2). A point sent behind the camera
    (w <= 0, only for a degenerate H) lands far outside the image."""
    flat = points.reshape(points.shape[0], -1, 2)
    homog = torch.cat([flat, torch.ones_like(flat[..., :1])], dim=-1)  # (B, P, 3)
    mapped = torch.einsum("bij,bpj->bpi", h, homog)
    w = mapped[..., 2:]
    w = torch.where(w.abs() < 1e-3, torch.full_like(w, 1e-3), w)
    return (mapped[..., :2] / w).reshape(points.shape)


def warp_images(
    images: Tensor, corners: Tensor, size: tuple[int, int] | None = None, padding: str = "border"
) -> Tensor:
    """Rectify images by the homographies their corners define: (B, C, H, W), (B, 4, 2) -> (B, C, h, w).

    Output pixel ``u`` reads the input at ``H u`` (bilinear); outside the input it reads the nearest border
    pixel (``padding="border"``, what surrounds a table is mostly floor) or 0 (``"zeros"``)."""
    b = images.shape[0]
    h_out, w_out = size if size is not None else images.shape[-2:]
    h = homography_from_points(canonical(images.device, corners.dtype).expand(b, 4, 2), corners)
    grid = apply_homography(h, pixel_centres(h_out, w_out, images.device).expand(b, h_out, w_out, 2))
    return F.grid_sample(
        images, grid.to(images.dtype), mode="bilinear", padding_mode=padding, align_corners=False
    )


def turned_canonical(angles: Tensor) -> Tensor:
    """The canonical points turned about the image centre by ``angles`` (radians, (K,)): (K, 4, 2)."""
    c, s = torch.cos(angles), torch.sin(angles)
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)  # (K, 2, 2)
    return torch.einsum("kij,pj->kpi", rot, canonical(angles.device))


def random_corners(
    n: int,
    generator: torch.Generator | None = None,
    max_turn_deg: float = 180.0,
    scale: tuple[float, float] = (0.6, 1.6),
    shift: float = 0.15,
    jitter: float = 0.15,
) -> Tensor:
    """Corners of random view changes: the canonical points turned by up to ``max_turn_deg``, scaled, shifted
    and each moved by up to ``jitter`` (perspective): (n, 4, 2). They cover what a camera moved around a table
    does to its picture (turn: azimuth and roll; scale: distance and field of view; shift: look-at offset;
    jitter: height)."""

    def uniform(*shape: int, lo: float, hi: float) -> Tensor:
        return torch.rand(*shape, generator=generator) * (hi - lo) + lo

    turn = uniform(n, lo=-math.radians(max_turn_deg), hi=math.radians(max_turn_deg))
    pts = turned_canonical(turn) * uniform(n, 1, 1, lo=scale[0], hi=scale[1])
    pts = pts + uniform(n, 1, 2, lo=-shift, hi=shift) + uniform(n, 4, 2, lo=-jitter, hi=jitter)
    return pts


def invert_corners(corners: Tensor) -> Tensor:
    """The corners of the inverse view change: if ``corners`` rectify view A into B, the result rectifies B
    into A. (B, 4, 2) -> (B, 4, 2)."""
    b = corners.shape[0]
    h = homography_from_points(canonical(corners.device, corners.dtype).expand(b, 4, 2), corners)
    return apply_homography(torch.linalg.inv(h), canonical(corners.device, corners.dtype).expand(b, 4, 2))


@contextmanager
def gradients_enabled() -> Iterator[None]:
    """Autograd on, also inside ``torch.inference_mode()`` (lerobot-eval's rollout calls ``select_action`` in it,
    where ``torch.enable_grad()`` alone records nothing): the photometric optimisation of corners needs it."""
    with torch.inference_mode(False), torch.enable_grad():
        yield


def autograd_usable(tensor: Tensor) -> Tensor:
    """``tensor``, or a normal copy of it when it was made in inference mode (autograd cannot save those)."""
    if not tensor.is_inference():
        return tensor
    with torch.inference_mode(False):
        return tensor.clone()


def photometric_error(images: Tensor, targets: Tensor, corners: Tensor) -> Tensor:
    """Mean squared difference of the rectified ``images`` and ``targets``, per sample:
    (B, C, H, W), (B, C, H, W), (B, 4, 2) -> (B,)."""
    return (warp_images(images, corners, targets.shape[-2:]) - targets).pow(2).mean((1, 2, 3))


def align_shared(
    images: Tensor,
    targets: Tensor,
    starts: Tensor,
    iters: tuple[int, ...] = (25, 25),
    sizes: tuple[int, ...] = (24, 48),
    lr: float = 0.03,
) -> tuple[Tensor, Tensor]:
    """Photometric alignment of frames seen from one camera pose: the one set of corners that rectifies all
    ``images`` onto their ``targets``, from several starts (the error is averaged over the frames, so what
    differs between frames, not only the static scene, decides).

    Args:
        images: (M, C, H, W) frames of one camera stream.
        targets: (M, C, H, W) the reference views of the same frames.
        starts: (K, 4, 2) starting corners.
    Returns:
        corners (4, 2) of the best start after refinement, and its mean error (scalar).
    """
    m, k = images.shape[0], starts.shape[0]
    images, targets = autograd_usable(images), autograd_usable(targets)
    with gradients_enabled():
        corners = starts.detach().clone().requires_grad_(True)  # (K, 4, 2)

    def per_start_error(side_images: Tensor, side_targets: Tensor) -> Tensor:  # -> (K,)
        flat = corners.repeat_interleave(m, 0)  # (K * M, 4, 2), start-major
        err = photometric_error(side_images.repeat(k, 1, 1, 1), side_targets.repeat(k, 1, 1, 1), flat)
        return err.view(k, m).mean(1)

    opt = torch.optim.Adam([corners], lr=lr)
    with gradients_enabled():
        for steps, side in zip(iters, sizes, strict=True):
            src = F.interpolate(images, size=(side, side), mode="area")
            dst = F.interpolate(targets, size=(side, side), mode="area")
            for _ in range(steps):
                opt.zero_grad(set_to_none=True)
                per_start_error(src, dst).sum().backward()
                opt.step()
    with torch.no_grad():
        err = per_start_error(src, dst)
        best = int(err.argmin())
        return corners.detach()[best], err[best]


def refine(
    images: Tensor,
    template: Tensor,
    corners: Tensor,
    iters: tuple[int, ...] = (20, 10),
    sizes: tuple[int, ...] = (24, 48),
    lr: float = 0.03,
) -> Tensor:
    """Per-sample photometric refinement of corners against one template (what every rectified image should
    look like, e.g. the mean reference view): Adam on each sample's error, coarse to fine.

    Args:
        images: (B, C, H, W) views to rectify.
        template: (1, C, h, w) the target of every sample.
        corners: (B, 4, 2) starting corners.
    Returns:
        (B, 4, 2) refined corners (no gradient).
    """
    b = images.shape[0]
    images, template = autograd_usable(images.detach()), autograd_usable(template)
    with gradients_enabled():
        corners = corners.detach().clone().requires_grad_(True)
    opt = torch.optim.Adam([corners], lr=lr)
    with gradients_enabled():
        for steps, side in zip(iters, sizes, strict=True):
            src = F.interpolate(images, size=(side, side), mode="area")
            dst = F.interpolate(template, size=(side, side), mode="area").expand(b, -1, -1, -1)
            for _ in range(steps):
                opt.zero_grad(set_to_none=True)
                photometric_error(src, dst, corners).sum().backward()
                opt.step()
    return corners.detach()

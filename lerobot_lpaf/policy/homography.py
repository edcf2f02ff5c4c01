"""Image-plane homographies for the ``rectify`` fusion: four-point parameterisation, image warping, random
views for training and the alignment (zero-mean normalised cross-correlation, Levenberg-Marquardt) that finds how
an auxiliary view maps onto the reference view, with the checks that tell a fit to trust from one to reject.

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
import weakref
from typing import NamedTuple

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

# The four canonical points of the rectified image: the corners of its central half, clockwise from top-left.
CANONICAL = ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))


def canonical(device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32) -> Tensor:
    """:data:`CANONICAL` as a (4, 2) tensor."""
    return torch.tensor(CANONICAL, device=device, dtype=dtype)


def _dlt_system(src: Tensor, dst: Tensor) -> tuple[Tensor, Tensor]:
    """The direct linear transform's 8 x 8 system ``S h = rhs`` of the homographies mapping ``src`` onto ``dst``
    (B, 4, 2) x 2; the unknowns are the first 8 entries of H (row-major, H[2, 2] = 1), the rows and ``rhs`` are
    ordered (u_0..u_3, v_0..v_3), the four x then the four y coordinates of ``dst``."""
    x, y = src[..., 0], src[..., 1]  # (B, 4)
    u, v = dst[..., 0], dst[..., 1]
    one, zero = torch.ones_like(x), torch.zeros_like(x)
    rows_u = torch.stack([x, y, one, zero, zero, zero, -u * x, -u * y], dim=-1)  # (B, 4, 8)
    rows_v = torch.stack([zero, zero, zero, x, y, one, -v * x, -v * y], dim=-1)
    return torch.cat([rows_u, rows_v], dim=1), torch.cat([u, v], dim=1).unsqueeze(-1)  # (B, 8, 8), (B, 8, 1)


def homography_from_points(src: Tensor, dst: Tensor) -> Tensor:
    """The homographies mapping four points onto four points: (B, 4, 2), (B, 4, 2) -> (B, 3, 3), with H[2, 2] = 1.

    Solves the direct linear transform's 8 x 8 system (differentiable in both point sets)."""
    system, rhs = _dlt_system(src, dst)
    h = torch.linalg.solve(system, rhs).squeeze(-1)  # (B, 8)
    return torch.cat([h, h.new_ones(src.shape[0], 1)], dim=1).view(-1, 3, 3)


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


def warp_grid(corners: Tensor, size: tuple[int, int]) -> Tensor:
    """Where rectifying by ``corners`` (B, 4, 2) reads the input for every pixel of a ``size`` output: the
    ``grid_sample`` grid (B, h, w, 2) of :func:`warp_images`. A point sent behind the camera (only for
    degenerate corners) lands far outside the image."""
    b, (h_out, w_out) = corners.shape[0], size
    if corners.requires_grad:  # differentiable in the corners (the fast path below is not)
        h = homography_from_points(canonical(corners.device, corners.dtype).expand(b, 4, 2), corners)
        return apply_homography(h, pixel_centres(h_out, w_out, corners.device).expand(b, h_out, w_out, 2))
    hv = _h_of(corners)
    hmat = torch.cat([hv, hv.new_ones(b, 1)], dim=1).view(b, 3, 3)
    mapped = _homogeneous_centres(h_out, w_out, corners.device) @ hmat.transpose(1, 2)
    w = mapped[..., 2:]
    w = torch.where(w.abs() < 1e-3, torch.full_like(w, 1e-3), w)
    return (mapped[..., :2] / w).view(b, h_out, w_out, 2).to(corners.dtype)


def warp_with_grid(images: Tensor, grid: Tensor, padding: str = "border") -> Tensor:
    """Images resampled at a :func:`warp_grid`: (B, C, H, W), (B, h, w, 2) -> (B, C, h, w)."""
    return F.grid_sample(
        images, grid.to(images.dtype), mode="bilinear", padding_mode=padding, align_corners=False
    )


def warp_images(
    images: Tensor, corners: Tensor, size: tuple[int, int] | None = None, padding: str = "border"
) -> Tensor:
    """Rectify images by the homographies their corners define: (B, C, H, W), (B, 4, 2) -> (B, C, h, w).

    Output pixel ``u`` reads the input at ``H u`` (bilinear); outside the input it reads the nearest border
    pixel (``padding="border"``, what surrounds a table is mostly floor) or 0 (``"zeros"``)."""
    grid = warp_grid(corners, tuple(size if size is not None else images.shape[-2:]))
    return warp_with_grid(images, grid, padding)


def _rotations(angles: Tensor) -> Tensor:
    """2-D rotation matrices by ``angles`` (radians, (K,)): (K, 2, 2)."""
    c, s = torch.cos(angles), torch.sin(angles)
    return torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)


def turned_canonical(angles: Tensor) -> Tensor:
    """The canonical points turned about the image centre by ``angles`` (radians, (K,)): (K, 4, 2)."""
    return torch.einsum("kij,pj->kpi", _rotations(angles), canonical(angles.device))


# The starts of a multi-start refinement around an estimate (:func:`local_starts`): (scale, turn in radians)
# about the estimate's centre, the estimate itself first. A fit from a regressor's corners a little too far
# off converges to a nearby wrong optimum; these starts put one of them inside the right basin without
# reaching the far solutions of a nearly symmetric scene (a square table turned by 90 degrees).
LOCAL_STARTS = (
    (1.0, 0.0),
    (0.8, 0.0),
    (1.25, 0.0),
    (1.0, 0.3),
    (1.0, -0.3),
    (0.8, 0.3),
    (0.8, -0.3),
    (1.25, 0.3),
    (1.25, -0.3),
)


def local_starts(corners: Tensor, count: int) -> Tensor:
    """The first ``count`` of :data:`LOCAL_STARTS` applied to each estimate: (B, 4, 2) -> (B, count, 4, 2),
    ``[:, 0]`` the estimates themselves."""
    if not 1 <= count <= len(LOCAL_STARTS):
        raise ValueError(f"local_starts: count must be in [1, {len(LOCAL_STARTS)}], found {count}")
    factors = torch.tensor(LOCAL_STARTS[:count], dtype=corners.dtype, device=corners.device)  # (K, 2)
    rot = _rotations(factors[:, 1]) * factors[:, :1, None]  # (K, 2, 2): turn, then scale
    centre = corners.mean(1, keepdim=True)  # (B, 1, 2)
    return centre[:, None] + torch.einsum("kij,bpj->bkpi", rot, corners - centre)


def local_contrast(images: Tensor, window: int = 9, floor: float = 0.05) -> Tensor:
    """Each pixel's difference from the mean of its ``window`` x ``window`` neighbourhood, divided by the
    neighbourhood's standard deviation (plus ``floor``): (B, C, H, W) -> same. What stays of a picture when a
    room's light changes across it (a gain field, shading, a table or wall of another colour): edges and
    texture. Scoring rectified images in it (:func:`ncc_score` of both images and template through it) tells a
    right fit from a wrong one that plain ZNCC ranks higher under such light."""
    diff = images - box_mean(images, window)
    return diff / (box_mean(diff * diff, window).sqrt() + floor)


def box_mean(images: Tensor, window: int) -> Tensor:
    """The mean of each pixel's ``window`` x ``window`` neighbourhood (odd ``window``; the border replicated):
    (B, C, H, W) -> same. By an integral image (two cumulative sums), a few times cheaper on a CPU than a
    stride-1 average pooling of the same window, and equal to it up to float rounding."""
    if window < 1 or window % 2 == 0:
        raise ValueError(f"box_mean: window must be an odd number of pixels >= 1, found {window}")
    pad = window // 2
    x = F.pad(images, (pad,) * 4, mode="replicate")
    x = F.pad(x.cumsum(-1), (1, 0))
    x = x[..., window:] - x[..., :-window]  # (B, C, H + 2 pad, W): sums over rows of the window
    x = F.pad(x.cumsum(-2), (0, 0, 1, 0))
    return (x[..., window:, :] - x[..., :-window, :]) / (window * window)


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


# ------------------------------------------------------------------------------------------------------------
# Alignment: zero-mean normalised cross-correlation, maximised by Levenberg-Marquardt
# ------------------------------------------------------------------------------------------------------------
# The alignment compares a rectified image with its target by their zero-mean normalised cross-correlation
# (ZNCC), per colour channel, over the pixels the warp takes from inside the image: a gain and a bias of any
# channel (a dimmer or brighter light, another exposure, the normaliser's mean and std) leave it unchanged,
# which raw pixel differences are not. Corners are fitted by inverse-compositional Levenberg-Marquardt on the
# standardised residual (closed-form Gauss-Newton steps, no autograd, the template's Jacobian computed once),
# with Huber weights so that what only one image shows (a distractor, a moved object) pulls less than the
# scene both show.

NCC_EPS = 1e-4  # added to the variances: a flat (blank) image correlates 0 with anything
MIN_COVERAGE = 0.25  # share of the rectified image the input must cover for a score (else 0)
HUBER = 1.0  # standardised residual beyond which a pixel's weight falls off as 1 / |residual|
MIN_GAIN = 0.02  # a level's iterations stop once no start lowers its cost by this share


def _gradients(images: Tensor) -> Tensor:
    """d/dx and d/dy (normalised units) of images by central differences: (B, C, H, W) -> (B, 2C, H, W)."""
    h, w = images.shape[-2:]
    pad = F.pad(images, (1, 1, 1, 1), mode="replicate")
    gx = (pad[..., 1:-1, 2:] - pad[..., 1:-1, :-2]) * (w / 4)  # two pixels apart, a pixel is 2 / w units
    gy = (pad[..., 2:, 1:-1] - pad[..., :-2, 1:-1]) * (h / 4)
    return torch.cat([gx, gy], dim=1)


_CENTRES: dict[tuple[int, int, str], Tensor] = {}
_DLT_CONSTANTS: dict[str, tuple[Tensor, Tensor, Tensor]] = {}


def _homogeneous_centres(h: int, w: int, device: torch.device) -> Tensor:
    """Pixel centres of a (h, w) image as homogeneous points (1, h * w, 3), made once per size and device
    (outside inference mode, so that autograd may use them)."""
    key = (h, w, str(device))
    if key not in _CENTRES:
        with torch.inference_mode(False):
            pts = pixel_centres(h, w, device).view(1, -1, 2)
            _CENTRES[key] = torch.cat([pts, torch.ones_like(pts[..., :1])], dim=-1)
    return _CENTRES[key]


def _h_of(corners: Tensor) -> Tensor:
    """The first 8 entries of the homographies of ``corners`` (B, 4, 2) -> (B, 8) (row-major, H[2, 2] = 1):
    :func:`homography_from_points` from the canonical points, with the constant part of the DLT system made
    once per device."""
    key = str(corners.device)
    if key not in _DLT_CONSTANTS:
        with torch.inference_mode(False):
            zero = torch.zeros(1, 4, 2, device=corners.device)
            fixed = _dlt_system(canonical(corners.device)[None], zero)[0][0, :, :6]
            x, y = canonical(corners.device).T
            _DLT_CONSTANTS[key] = (fixed, -torch.cat([x, x]), -torch.cat([y, y]))
    fixed, neg_x, neg_y = _DLT_CONSTANTS[key]
    d = corners.float().transpose(1, 2).reshape(-1, 8)  # (u_0..u_3, v_0..v_3)
    system = torch.cat([fixed.expand(d.shape[0], 8, 6), torch.stack([d * neg_x, d * neg_y], -1)], -1)
    return torch.nan_to_num(torch.linalg.solve_ex(system, d.unsqueeze(-1))[0][..., 0])


def _corners_of(hv: Tensor) -> Tensor:
    """The corners (B, 4, 2) of homographies given by their first 8 entries (B, 8)."""
    hmat = torch.cat([hv, hv.new_ones(hv.shape[0], 1)], dim=1).view(-1, 3, 3)
    return apply_homography(hmat, canonical(hv.device).expand(hv.shape[0], 4, 2))


def _project(hv: Tensor, h_out: int, w_out: int) -> tuple[Tensor, Tensor]:
    """Where the pixels of a (h_out, w_out) rectified image come from under the homographies ``hv`` (B, 8):
    the mask (B, 1, P) of those in front of the camera and inside the image, and the ``grid_sample`` grid
    (B, h_out, w_out, 2)."""
    b = hv.shape[0]
    hmat = torch.cat([hv, hv.new_ones(b, 1)], dim=1).view(b, 3, 3)
    mapped = _homogeneous_centres(h_out, w_out, hv.device) @ hmat.transpose(1, 2)  # (B, P, 3)
    w = mapped[..., 2:]
    xy = mapped[..., :2] / w.clamp_min(1e-3)
    mask = ((w[..., 0] > 1e-3) & (xy.abs().amax(-1) <= 1)).unsqueeze(1).to(hv.dtype)
    return mask, xy.clamp(-2, 2).view(b, h_out, w_out, 2)


def _standardise(values: Tensor, mask: Tensor, n: Tensor) -> tuple[Tensor, Tensor]:
    """Zero mean and unit variance per row over the pixels of ``mask``: (B, K, P), (B, 1, P), (B, 1, 1) pixel
    counts -> the standardised values (0 off the mask) and the standard deviations (B, K, 1)."""
    centred = (values - (values * mask).sum(-1, keepdim=True) / n) * mask
    std = (centred.pow(2).sum(-1, keepdim=True) / n + NCC_EPS).sqrt()
    return centred / std, std


def _score_terms(
    images: Tensor, templates: Tensor, hv: Tensor
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor, Tensor]:
    """``images`` (B, C, H, W) rectified by ``hv`` (B, 8) and compared with ``templates`` (B or 1, C, h, w)
    (the rectified size, P = h * w pixels): the standardised residual r (B, C, P) (0 off the covered pixels),
    the covered pixels' mask (B, 1, P) and count n (B, 1, 1), the templates' standard deviations over them
    (B, C, 1), the Huber cost (B,) and the ZNCC score (B,) (averaged over channels; 0 when the images cover
    less than ``MIN_COVERAGE`` of the rectified image)."""
    b, c, (h, w) = images.shape[0], images.shape[1], templates.shape[-2:]
    p = h * w
    mask, grid = _project(hv, h, w)
    sampled = F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=False)
    n = mask.sum(-1, keepdim=True).clamp_min(1.0)  # (B, 1, 1)
    pair = torch.cat([sampled.flatten(2), templates.flatten(2).expand(b, c, p)], dim=1)  # (B, 2C, P)
    normed, std = _standardise(pair, mask, n)
    a_hat, t_hat = normed[:, :c], normed[:, c:]
    covered = (n[:, 0, 0] >= MIN_COVERAGE * p).to(n.dtype)
    score = (a_hat * t_hat).sum(-1).mean(1) / n[:, 0, 0] * covered
    r = a_hat - t_hat  # 0 off the mask
    absr = r.abs()
    inner = absr.clamp(max=HUBER)
    cost = (inner * (absr - 0.5 * inner)).sum((1, 2)) / (n[:, 0, 0] * c)  # Huber loss
    return r, mask, n, std[:, c:], cost, score


def _template_jacobian(templates: Tensor) -> Tensor:
    """d template(W(u; dh)) / dh at dh = 0 for every pixel u of ``templates`` (B, C, h, w), W(u; dh) the
    homography I + dh (dh: its first 8 entries, the last one 0): (B, C, h * w, 8). With the template's
    gradient (gx, gy) at u = (x, y): [gx, gy, -(gx x + gy y)] (x) [x, y, 1], the first 8 of the 9 products."""
    h, w = templates.shape[-2:]
    grads = _gradients(templates).flatten(2)  # (B, 2C, P)
    c = templates.shape[1]
    gx, gy = grads[:, :c], grads[:, c:]
    pts = _homogeneous_centres(h, w, templates.device)  # (1, P, 3)
    gp = gx * pts[..., 0].unsqueeze(1) + gy * pts[..., 1].unsqueeze(1)
    u = torch.stack([gx, gy, -gp], dim=-1).unsqueeze(-1)  # (B, C, P, 3, 1)
    return (u * pts.view(1, 1, -1, 1, 3)).flatten(-2)[..., :8].contiguous()


_LEVEL_CACHE: dict[int, tuple[weakref.ref, int, Tensor, Tensor]] = {}


def _level(targets: Tensor, side: int) -> tuple[Tensor, Tensor]:
    """``targets`` (B or 1, C, h, w) area-resized to ``side`` and their :func:`_template_jacobian`; for a
    single template (the fusion's) kept, per side, while that tensor lives and is not modified."""
    cached = targets.shape[0] == 1 and not targets.is_inference()  # (an inference tensor has no version)
    entry = _LEVEL_CACHE.get(side) if cached else None
    if entry is not None and entry[0]() is targets and entry[1] == targets._version:
        return entry[2], entry[3]
    dst = targets.detach().float()
    if dst.shape[-2:] != (side, side):
        dst = F.interpolate(dst, (side, side), mode="area")
    jac = _template_jacobian(dst)
    if cached:
        with torch.inference_mode(False):  # the cache outlives this call's mode
            dst, jac = dst.clone(), jac.clone()
        _LEVEL_CACHE[side] = (weakref.ref(targets), targets._version, dst, jac)
    return dst, jac


def _fit(
    images: Tensor,
    targets: Tensor,
    starts: Tensor,
    iters: tuple[int, ...],
    sizes: tuple[int, ...],
    group: int = 1,
) -> tuple[Tensor, Tensor, Tensor]:
    """Inverse-compositional Levenberg-Marquardt on the robust standardised residual, coarse to fine: at most
    ``iters[i]`` iterations with both images area-resized to ``sizes[i]``.

    Each iteration solves, with Huber (IRLS) weights W over the covered pixels, for the small homography
    I + dh that moves the template onto the rectified image, (J^T W J) dh = J^T W r (J: the template's
    Jacobian, computed once per level, scaled by the template's standard deviation over the covered pixels;
    r: the standardised residual), and composes H <- H (I + dh)^-1. A step that does not lower the cost is
    undone and the damping raised; a level's iterations stop after a step that moves no point by half a pixel
    of the level (taken unevaluated) or an iteration that lowers no start's cost by ``MIN_GAIN``.

    Args:
        images: (K * group, C, H, W); the ``group`` consecutive samples of a start share its corners (frames
            of one camera pose).
        targets: (K * group or 1, C, h, w).
        starts: (K, 4, 2) starting corners.
    Returns:
        corners (K, 4, 2), and the cost (K,) and score (K,) at the last level, averaged over each start's
        samples, of the last corners evaluated (before a final sub-pixel step).
    """
    k = starts.shape[0]
    hv = _h_of(torch.nan_to_num(starts.detach().float()))
    damping = hv.new_full((k,), 1e-3)
    stretch = hv.new_ones(k)  # the step's length factor: grows while steps succeed (see below)
    eye = torch.eye(3, device=hv.device)

    def evaluate(src: Tensor, dst: Tensor, jac: Tensor, at: Tensor) -> tuple[Tensor, ...]:
        r, mask, _, t_std, cost, score = _score_terms(src, dst, at.repeat_interleave(group, 0))
        # IRLS weights of the Huber loss: 1 inside its threshold, HUBER / |r| beyond; 0 off the covered pixels.
        weights = HUBER / r.abs().clamp_min(HUBER) * mask
        scaled = jac / t_std.unsqueeze(-1)  # d template_hat / dh (the scale of the covered pixels)
        st = scaled.transpose(-1, -2)  # (B, C, 8, P)
        a_mat = ((st * weights.unsqueeze(-2)) @ scaled).sum(1)  # (B, 8, 8)
        g_vec = (st @ (weights * r).unsqueeze(-1)).sum(1)[..., 0]  # (B, 8)
        if group > 1:
            cost, score = cost.view(k, group).mean(1), score.view(k, group).mean(1)
            a_mat, g_vec = a_mat.view(k, group, 8, 8).sum(1), g_vec.view(k, group, 8).sum(1)
        return cost, score, a_mat, g_vec

    def compose(h: Tensor, dh: Tensor) -> Tensor:  # H (I + dh)^-1, normalised to H[2, 2] = 1
        hm = torch.cat([h, h.new_ones(k, 1)], dim=1).view(k, 3, 3)
        step = eye + torch.cat([dh, dh.new_zeros(k, 1)], dim=1).view(k, 3, 3)
        out = torch.linalg.solve_ex(step.transpose(1, 2), hm.transpose(1, 2))[0].transpose(1, 2).reshape(k, 9)
        return torch.nan_to_num(out[:, :8] / out[:, 8:])

    images = images.detach().float()
    cost = score = hv.new_zeros(k)
    for steps, side in zip(iters, sizes, strict=True):
        src = (
            images if images.shape[-2:] == (side, side) else F.interpolate(images, (side, side), mode="area")
        )
        dst, jac = _level(targets, side)
        cost, score, a_mat, g_vec = evaluate(src, dst, jac, hv)
        for _ in range(steps):
            diag = a_mat.diagonal(dim1=-2, dim2=-1)
            damped = a_mat + torch.diag_embed(damping[:, None] * diag + 1e-9)
            step = torch.nan_to_num(torch.linalg.solve_ex(damped, g_vec.unsqueeze(-1))[0][..., 0])
            # Converged: no entry of the small homography moves a point by half a pixel of the level (the
            # image spans [-1, 1]); the step is taken without evaluating it (the next level, or the caller's
            # check, sees it).
            if float(step.abs().max()) < 1.0 / side:
                hv = compose(hv, step)
                break
            trial = compose(hv, step * stretch[:, None])
            t_cost, t_score, t_a, t_g = evaluate(src, dst, jac, trial)
            better = t_cost < cost  # False for NaN
            progress = bool((better & (t_cost < (1.0 - MIN_GAIN) * cost)).any())
            hv = torch.where(better[:, None], trial, hv)
            cost, score = torch.where(better, t_cost, cost), torch.where(better, t_score, score)
            a_mat = torch.where(better[:, None, None], t_a, a_mat)
            g_vec = torch.where(better[:, None], t_g, g_vec)
            damping = torch.where(better, damping * 0.3, damping * 10.0).clamp(1e-7, 1e7)
            # The template's gradients overstate the rectified image's where the warp magnifies (a far view):
            # the Gauss-Newton steps then fall short by a steady factor, which a stretch that grows while steps
            # succeed makes up for (and a failed step resets).
            stretch = torch.where(better, (stretch * 1.5).clamp(max=3.0), torch.ones_like(stretch))
            if not progress:
                break
    return _corners_of(hv), cost, score


def ncc_score(images: Tensor, template: Tensor, corners: Tensor, size: int | None = None) -> Tensor:
    """How well ``images`` rectified by ``corners`` match ``template``: their zero-mean normalised
    cross-correlation per channel over the rectified pixels that fall inside the input, averaged over
    channels, in [-1, 1]; 0 when the input covers less than a quarter of the rectified image or is flat.
    (B, C, H, W), (B or 1, C, h, w), (B, 4, 2) -> (B,); the images are area-resized to the template's size,
    and both to ``size`` x ``size`` when given."""
    template, images = template.detach().float(), images.detach().float()
    if size is not None and template.shape[-2:] != (size, size):
        template = F.interpolate(template, (size, size), mode="area")
    if images.shape[-2:] != template.shape[-2:]:
        images = F.interpolate(images, template.shape[-2:], mode="area")
    return _score_terms(images, template, _h_of(corners.detach()))[-1]


class ScoreCheck(NamedTuple):
    """What :func:`ncc_score` needs of fixed corners and template, computed once (:func:`prepare_check`) for
    re-scoring the same corners on new frames (the tracked corners within an episode)."""

    grid: Tensor  # (B, h, w, 2) where each rectified pixel reads the input
    mask: Tensor  # (B, 1, P) the rectified pixels inside the input
    count: Tensor  # (B, 1, 1) their number
    template: Tensor  # (B, C, P) the template standardised over them
    covered: Tensor  # (B,) 1 where they are at least MIN_COVERAGE of the rectified image, else 0


def prepare_check(template: Tensor, corners: Tensor) -> ScoreCheck:
    """The :class:`ScoreCheck` of ``corners`` (B, 4, 2) against ``template`` (1 or B, C, h, w)."""
    template = template.detach().float()
    b, (h_out, w_out) = corners.shape[0], template.shape[-2:]
    mask, grid = _project(_h_of(corners.detach()), h_out, w_out)
    n = mask.sum(-1, keepdim=True).clamp_min(1.0)
    t_hat = _standardise(template.flatten(2).expand(b, -1, -1), mask, n)[0]
    return ScoreCheck(grid, mask, n, t_hat, (n[:, 0, 0] >= MIN_COVERAGE * mask.shape[-1]).to(n.dtype))


def checked_score(images: Tensor, check: ScoreCheck) -> Tensor:
    """:func:`ncc_score` of ``images`` (B, C, H, W) by a prepared check: (B,). The rectified pixels are read
    bilinearly from ``images`` as they are (not area-resized to the template's size first: at another size the
    score is a little different, but the same every time, which is what re-scoring fixed corners needs)."""
    sampled = F.grid_sample(
        images.detach().float(), check.grid, mode="bilinear", padding_mode="border", align_corners=False
    )
    a_hat = _standardise(sampled.flatten(2), check.mask, check.count)[0]
    return (a_hat * check.template).sum(-1).mean(1) / check.count[:, 0, 0] * check.covered


def alignment_cost(images: Tensor, targets: Tensor, corners: Tensor) -> Tensor:
    """1 - :func:`ncc_score` of the rectified ``images`` against their ``targets`` (same size), per sample:
    what the alignment minimises, insensitive to a gain and a bias of each channel. (B,)"""
    return 1.0 - ncc_score(images, targets, corners)


def align_shared(
    images: Tensor,
    targets: Tensor,
    starts: Tensor,
    iters: tuple[int, ...] = (25, 25),
    sizes: tuple[int, ...] = (24, 48),
) -> tuple[Tensor, Tensor]:
    """Alignment of frames seen from one camera pose: the one set of corners that rectifies all ``images``
    onto their ``targets``, from several starts (the normal equations are summed over the frames, so what
    differs between frames, not only the static scene, decides), by :func:`_fit` (ZNCC, Levenberg-Marquardt).

    Args:
        images: (M, C, H, W) frames of one camera stream.
        targets: (M, C, H, W) the reference views of the same frames.
        starts: (K, 4, 2) starting corners.
        iters, sizes: iterations (at most) per level and the levels' sides, coarse to fine.
    Returns:
        corners (4, 2) of the best-scoring start after the fit, and its alignment cost, 1 - its mean ZNCC
        (scalar; see :func:`alignment_cost`).
    """
    corners, scores = align_candidates(images, targets, starts, iters, sizes, max_candidates=1)
    return corners[0], 1.0 - scores[0]


def align_candidates(
    images: Tensor,
    targets: Tensor,
    starts: Tensor,
    iters: tuple[int, ...] = (25, 25),
    sizes: tuple[int, ...] = (24, 48),
    max_candidates: int = 3,
    min_distance: float = 0.1,
) -> tuple[Tensor, Tensor]:
    """:func:`align_shared`'s multi-start fit, keeping the distinct solutions it converged to: the corners of
    up to ``max_candidates`` starts, best score first, each at least ``min_distance`` (mean corner distance,
    normalised units) from every better one. A nearly symmetric scene (a square table seen from 90 degrees
    away) has a wrong solution that scores almost as well as the right one on a few frames; the caller keeps
    the runners-up and lets later frames decide between them.

    Returns:
        corners (K', 4, 2) and their mean ZNCC scores (K',), K' <= ``max_candidates``, best first.
    """
    m, k = images.shape[0], starts.shape[0]
    corners, _, score = _fit(images.repeat(k, 1, 1, 1), targets.repeat(k, 1, 1, 1), starts, iters, sizes, m)
    kept: list[int] = []
    for i in score.argsort(descending=True, stable=True).tolist():  # ties: the first start
        if len(kept) == max_candidates:
            break
        if all(float((corners[i] - corners[j]).norm(dim=-1).mean()) >= min_distance for j in kept):
            kept.append(i)
    index = torch.tensor(kept, device=corners.device)
    return corners[index].to(starts.dtype), score[index]


def refine_scored(
    images: Tensor,
    template: Tensor,
    corners: Tensor,
    iters: tuple[int, ...] = (8, 4),
    sizes: tuple[int, ...] = (24, 48),
) -> tuple[Tensor, Tensor]:
    """Per-sample refinement of corners against one template (what every rectified image should look like,
    e.g. the mean reference view) by :func:`_fit`, and the refined fit's :func:`ncc_score` at the last size.

    Args:
        images: (B, C, H, W) views to rectify.
        template: (1 or B, C, h, w) the target of every sample.
        corners: (B, 4, 2) starting corners.
        iters, sizes: iterations (at most) per level and the levels' sides, coarse to fine.
    Returns:
        (B, 4, 2) refined corners and (B,) scores (no gradient).
    """
    refined, _, score = _fit(images, template, corners, iters, sizes)
    return refined.to(corners.dtype), score


def refine(
    images: Tensor,
    template: Tensor,
    corners: Tensor,
    iters: tuple[int, ...] = (8, 4),
    sizes: tuple[int, ...] = (24, 48),
) -> Tensor:
    """:func:`refine_scored`'s corners only: (B, 4, 2)."""
    return refine_scored(images, template, corners, iters, sizes)[0]


def plausible_corners(
    corners: Tensor, min_area: float = 0.1, max_area: float = 10.0, limit: float = 2.0
) -> Tensor:
    """Whether corners describe a view change a camera can make: finite, a convex quadrilateral with the
    canonical points' orientation (no fold, no mirror), an area between ``min_area`` and ``max_area`` times
    the canonical one and no corner beyond ``limit`` (normalised units; the image spans [-1, 1]).
    (B, 4, 2) -> (B,) bool."""
    finite = torch.isfinite(corners).all(-1).all(-1)
    c = torch.nan_to_num(corners)
    edges = c.roll(-1, dims=1) - c
    nxt = edges.roll(-1, dims=1)
    turns = edges[..., 0] * nxt[..., 1] - edges[..., 1] * nxt[..., 0]  # > 0 at every corner of the canonical
    area = 0.5 * (c[..., 0] * c.roll(-1, 1)[..., 1] - c.roll(-1, 1)[..., 0] * c[..., 1]).sum(
        -1
    )  # canonical: 1
    return (
        finite
        & (turns > 0).all(-1)
        & (area >= min_area)
        & (area <= max_area)
        & (c.abs().amax((-2, -1)) <= limit)
    )

"""Training-time augmentation of the global camera (lerobot_lpaf.policy.augmentation): the photometric jitter,
the random homography views of the rectify regressor's family, and the map between normalised images and [0, 1]."""

from __future__ import annotations

import pytest
import torch

from lerobot_lpaf.policy import homography as hg
from lerobot_lpaf.policy.augmentation import ImageRange, photometric_jitter, random_view


def _images(b: int = 6, side: int = 32) -> torch.Tensor:
    return torch.rand(b, 3, side, side, generator=torch.Generator().manual_seed(1))


def test_photometric_jitter_is_deterministic_per_sample_and_in_range():
    images = _images()
    before = images.clone()
    a = photometric_jitter(images, torch.Generator().manual_seed(3))
    b = photometric_jitter(images, torch.Generator().manual_seed(3))
    c = photometric_jitter(images, torch.Generator().manual_seed(4))
    assert torch.equal(images, before)  # the input is not modified
    assert a.shape == images.shape and a.dtype == images.dtype
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert a.min() >= 0.0 and a.max() <= 1.0
    # Each sample drawn independently: the same image in every row comes out differently per row.
    same = images[:1].expand(6, -1, -1, -1)
    out = photometric_jitter(same, torch.Generator().manual_seed(3))
    assert all(not torch.equal(out[0], out[i]) for i in range(1, 6))


def test_photometric_jitter_strength():
    images = _images()
    assert torch.equal(photometric_jitter(images, torch.Generator().manual_seed(0), strength=0.0), images)
    gen = torch.Generator().manual_seed(0)
    weak = (photometric_jitter(images, gen, strength=0.2) - images).abs().mean()
    gen = torch.Generator().manual_seed(0)
    strong = (photometric_jitter(images, gen, strength=1.0) - images).abs().mean()
    assert 0 < weak < strong
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        photometric_jitter(torch.rand(3, 8, 8))


def test_photometric_jitter_paints_distractor_blobs():
    flat = torch.full((64, 3, 32, 32), 0.5)
    out = photometric_jitter(flat, torch.Generator().manual_seed(0))
    # Without blobs a flat image stays nearly flat (noise <= 0.03 std); blobs put other colours into some.
    spread = (out - out.mean((2, 3), keepdim=True)).abs().amax((1, 2, 3))
    assert (spread > 0.2).sum() > 10 and (spread < 0.15).sum() > 5


def _kept(corners_chain: list[torch.Tensor], like: torch.Tensor) -> torch.Tensor:
    """Pixels that stay inside the picture through a chain of warps (zeros outside), as a bool mask."""
    ones = torch.ones_like(like)
    for corners in corners_chain:
        ones = hg.warp_images(ones, corners, padding="zeros")
    return ones > 0.999


def test_random_view_rectifies_back_and_composes_targets():
    images = torch.nn.functional.avg_pool2d(
        _images(8, 48), 5, 1, 2
    )  # smooth: bilinear resampling is exact-ish
    views, corners = random_view(images, torch.Generator().manual_seed(0), max_turn_deg=30.0)
    assert views.shape == images.shape and corners.shape == (8, 4, 2)
    views2, corners2 = random_view(images, torch.Generator().manual_seed(0), max_turn_deg=30.0)
    assert torch.equal(views, views2) and torch.equal(corners, corners2)
    assert not torch.allclose(views, images)
    # Rectifying each view with its corners gives the input back where the view kept the picture.
    back = hg.warp_images(views, corners)
    kept = _kept([hg.invert_corners(corners), corners], images)
    assert kept.float().mean() > 0.2
    assert (back - images)[kept].abs().mean() < 0.03

    # With targets (the input's rectification), the moved corners rectify the view onto the same picture.
    targets = hg.random_corners(8, torch.Generator().manual_seed(5), max_turn_deg=20.0)
    _, moved = random_view(images, torch.Generator().manual_seed(0), max_turn_deg=30.0, targets=targets)
    kept = _kept([hg.invert_corners(corners), moved], images) & _kept([targets], images)
    assert kept.float().mean() > 0.1
    assert (hg.warp_images(views, moved) - hg.warp_images(images, targets))[kept].abs().mean() < 0.03


def test_image_range_inverts_the_normalizer():
    images = torch.rand(2, 3, 8, 8)
    stats = {"mean": [[[0.485]], [[0.456]], [[0.406]]], "std": [[[0.229]], [[0.224]], [[0.225]]]}
    rng = ImageRange.from_stats(stats, "MEAN_STD")
    mean, std = torch.tensor(stats["mean"]), torch.tensor(stats["std"])
    torch.testing.assert_close(rng.from_unit(images), (images - mean) / (std + 1e-8))
    torch.testing.assert_close(rng.to_unit(rng.from_unit(images)), images)
    mm = ImageRange.from_stats({"min": torch.zeros(3, 1, 1), "max": torch.ones(3, 1, 1) * 0.5}, "MIN_MAX")
    torch.testing.assert_close(mm.from_unit(images), 4 * images - 1)
    ident = ImageRange.from_stats(None, "IDENTITY")
    assert torch.equal(ident.from_unit(images), images)
    with pytest.raises(KeyError):
        ImageRange.from_stats({}, "MEAN_STD")

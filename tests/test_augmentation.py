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


def test_photometric_jitter_lighting_varies_across_the_picture_and_between_grey_levels():
    """``lighting``: a flat grey picture (no blobs: strength where their count rounds to 0) comes out with a gain
    that varies across it (the shading field), and two materials of other grey levels change by different
    factors (tone curves and the recoloured band), where the camera-like jitter alone scales the whole
    picture alike. Without ``lighting`` the jitter is exactly what it was (its draws come first)."""
    gen = torch.Generator
    flat = torch.full((32, 3, 32, 32), 0.5)
    plain = photometric_jitter(flat, gen().manual_seed(0), strength=0.16)  # round(3 * 0.16) = 0 blobs
    lit = photometric_jitter(flat, gen().manual_seed(0), strength=0.16, lighting=True)
    assert torch.equal(photometric_jitter(flat, gen().manual_seed(0), strength=0.16, lighting=False), plain)

    def across(x):  # per sample: the spread of the channel-mean over the picture
        grey = x.mean(1)
        return (grey.amax((1, 2)) - grey.amin((1, 2))).median()

    assert across(plain) < 0.03 and across(lit) > 2 * across(plain) + 0.02
    two = torch.cat([torch.full((32, 3, 32, 16), 0.2), torch.full((32, 3, 32, 16), 0.8)], dim=-1)
    jittered = photometric_jitter(two, gen().manual_seed(1), strength=1.0, lighting=True)
    dark, light = jittered[..., 4:12].mean((2, 3)) / 0.2, jittered[..., 20:28].mean((2, 3)) / 0.8  # (32, 3)
    assert ((dark - light).abs() > 0.15).float().mean() > 0.5  # the two materials change unlike each other
    assert jittered.min() >= 0.0 and jittered.max() <= 1.0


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


# --------------------------------------------------------------------------------------------------------------
# The policy's training options: global_view_augment, photometric_augment, single_camera
# --------------------------------------------------------------------------------------------------------------
REF = "observation.images.global"
WRIST = "observation.images.wrist"
FRONT = "observation.images.front"
AUGMENT = {"global_view_augment": 1.0, "photometric_augment": 1.0}


def _spy_encoder(policy) -> list[torch.Tensor]:
    """Record every batch of images the vision encoder reads (global and wrist images are encoded together)."""
    seen: list[torch.Tensor] = []
    forward = policy.vision.forward

    def spy(images):
        seen.append(images.detach().clone())
        return forward(images)

    policy.vision.forward = spy
    return seen


def _global_and_wrist(seen: list[torch.Tensor], call: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    return seen[call].chunk(2)  # [global view, wrist view], one encoder call (same image sizes)


def test_global_augmentation_changes_the_global_images_only(mv_meta, mv_root):
    from conftest import make_policy, processed_batch

    for overrides, changed in (({}, False), (AUGMENT, True), ({"photometric_augment": 0.5}, True)):
        policy = make_policy(mv_meta, "action", **overrides)
        policy.train()
        batch = processed_batch(policy.config, mv_meta, mv_root, batch_size=8)
        seen = _spy_encoder(policy)
        loss, info = policy.forward(batch)
        assert torch.isfinite(loss)
        global_view, wrist = _global_and_wrist(seen)
        assert torch.equal(wrist, batch[WRIST])  # never the wrist camera
        assert torch.equal(global_view, batch[REF]) != changed, overrides
        if changed:  # every row jittered, and the values stay those of normalised [0, 1] images
            assert all(not torch.equal(global_view[i], batch[REF][i]) for i in range(8))
            unit = ImageRange.from_stats(mv_meta.stats[REF], "MEAN_STD").to_unit(global_view)
            assert unit.min() > -1e-4 and unit.max() < 1 + 1e-4
        expected_share = overrides.get("global_view_augment")
        assert info.get("global_view_augment_share") == expected_share


def test_global_augmentation_in_stages_fusion_and_joint_keeps_the_reference_target(mv_meta, mv_root):
    """Stages 2/3: the pair's input view is augmented (for rectify with its corner target moved along), the
    reference view it is aligned with and the wrist camera are not."""
    from conftest import make_policy, processed_batch

    for stage in ("fusion", "joint"):
        policy = make_policy(
            mv_meta, stage, pretrained_path="unused", fusion_type="rectify", fusion_refine_iters=0, **AUGMENT
        )
        policy.train()
        batch = processed_batch(policy.config, mv_meta, mv_root, batch_size=8)
        seen = _spy_encoder(policy)
        loss, info = policy.forward(batch)
        assert torch.isfinite(loss) and info["global_view_augment_share"] == 1.0
        reference_call = 0 if stage == "fusion" else 1  # fusion: target first; joint: inputs first
        reference, wrist = _global_and_wrist(seen, reference_call)
        assert torch.equal(reference, batch[REF]) and torch.equal(wrist, batch[WRIST])
        _, wrist = _global_and_wrist(seen, 1 - reference_call)
        assert torch.equal(wrist, batch[WRIST])


def test_augmentation_off_by_default_and_never_at_inference(mv_meta, mv_root, monkeypatch):
    """Off (the default): the augmentation code does not run and the loss is the one with the fields set to 0
    explicitly, at a fixed seed. On: another loss, the same for two runs (drawn from the step's generator). In
    eval mode and at inference the options change nothing."""
    from conftest import make_policy, processed_batch

    from lerobot_lpaf.policy import augmentation

    def forbidden(*args, **kwargs):
        raise AssertionError("augmentation ran")

    def fresh(**overrides):  # same seed, same weights; the rectify fusion's template and cache start empty
        # (without the rectify regressor's own jitter, fusion_rectify_jitter, on by default: see
        # tests/test_rectify_robust.py)
        overrides.setdefault("fusion_rectify_jitter", 0.0)
        return make_policy(mv_meta, "joint", pretrained_path="unused", fusion_type="rectify", **overrides)

    def first_loss(policy, batch) -> float:
        torch.manual_seed(7)
        return policy.forward(batch)[0].item()

    default = fresh()
    assert default.config.global_view_augment == 0.0 and default.config.photometric_augment == 0.0
    assert not default.config.single_camera
    batch = processed_batch(default.config, mv_meta, mv_root, batch_size=8)
    zeros = {"global_view_augment": 0.0, "photometric_augment": 0.0, "single_camera": False}
    with monkeypatch.context() as patch:
        # GlobalCameraAugment (shared by lpaf and lpaf_adapter) calls them by their names in augmentation
        patch.setattr(augmentation, "random_view", forbidden)
        patch.setattr(augmentation, "photometric_jitter", forbidden)
        loss_default = first_loss(default, batch)
        assert first_loss(fresh(**zeros), batch) == loss_default

    loss_augmented = first_loss(fresh(**AUGMENT), batch)
    assert loss_augmented != loss_default and first_loss(fresh(**AUGMENT), batch) == loss_augmented

    with monkeypatch.context() as patch:
        # GlobalCameraAugment (shared by lpaf and lpaf_adapter) calls them by their names in augmentation
        patch.setattr(augmentation, "random_view", forbidden)
        patch.setattr(augmentation, "photometric_jitter", forbidden)
        default, augmented = fresh().eval(), fresh(**AUGMENT).eval()
        assert first_loss(augmented, batch) == first_loss(default, batch)
        default, augmented = fresh().eval(), fresh(**AUGMENT).eval()
        torch.testing.assert_close(augmented.predict_action_chunk(batch), default.predict_action_chunk(batch))


def test_photometric_augment_needs_the_normalizer_stats(mv_meta, mv_root):
    from conftest import make_config, processed_batch

    from lerobot_lpaf.policy import LpafPolicy

    policy = LpafPolicy(make_config(mv_meta, photometric_augment=1.0))  # no dataset_stats, no dataset_meta
    batch = processed_batch(policy.config, mv_meta, mv_root)
    with pytest.raises(
        ValueError, match=r"normalisation statistics of observation.images.global .*dataset_stats="
    ):
        policy.forward(batch)
    with_stats = LpafPolicy(make_config(mv_meta, photometric_augment=1.0), dataset_stats=mv_meta.stats)
    assert torch.isfinite(with_stats.forward(batch)[0])


def test_augmentation_fields_are_checked():
    from lerobot_lpaf.policy import LpafConfig

    for bad, match in (
        ({"global_view_augment": 1.5}, "global_view_augment"),
        ({"global_view_augment_turn_deg": 200.0}, "global_view_augment_turn_deg"),
        ({"photometric_augment": -1.0}, "photometric_augment"),
        ({"single_camera": True, "fusion_type": "warp"}, "single_camera"),
    ):
        with pytest.raises(ValueError, match=match):
            LpafConfig(device="cpu", **bad)


# --------------------------------------------------------------------------------------------------------------
# One-camera mode: stages 2 and 3 on synthetic views of the reference camera
# --------------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def one_camera_meta(one_camera_root):
    from conftest import REPO_ID
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    return LeRobotDatasetMetadata(REPO_ID, root=one_camera_root)


def _next_stage(ckpt, meta, *flags: str):
    """Load ``ckpt`` for the next stage as lerobot-train does with --policy.path and --policy.<field> flags."""
    from lerobot.configs import PreTrainedConfig

    from lerobot_lpaf.policy import LpafPolicy

    cfg = PreTrainedConfig.from_pretrained(str(ckpt), cli_overrides=list(flags))
    cfg.pretrained_path = ckpt
    return LpafPolicy.from_pretrained(ckpt, config=cfg, dataset_meta=meta)


def _train_step(policy, meta, root, batch_size: int = 8) -> tuple[torch.Tensor, dict]:
    """One optimiser step of ``policy``; the loss and info of the step, the regressor's gradients checked."""
    from conftest import processed_batch
    from lerobot.optim import AdamWConfig

    policy.train()
    optimizer = AdamWConfig(lr=1e-3, weight_decay=0.0).build(policy.get_optim_params())
    batch = processed_batch(policy.config, meta, root, batch_size=batch_size)
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss), info
    loss.backward()
    grads = [p.grad for p in policy.fusion.regressor.parameters()]
    assert all(g is not None for g in grads) and sum(float(g.abs().sum()) for g in grads) > 0
    optimizer.step()
    policy.update()
    return loss, info


def test_single_camera_stages_2_and_3_train_on_a_dataset_without_auxiliary_cameras(
    one_camera_meta, one_camera_root, tmp_path
):
    """The lerobot-record layout (front + wrist, no lpaf_cameras.json): stage 1 with the roles named, then stages
    2 and 3 in the one-camera mode; the rectify regressor gets gradients; stage 3 keeps the mode."""
    from conftest import make_policy

    stage1 = make_policy(one_camera_meta, reference_image_key=FRONT, wrist_image_keys=[WRIST])
    assert stage1.roles.reference == FRONT and stage1.roles.auxiliary == () and stage1.roles.wrist == (WRIST,)
    stage1.save_pretrained(tmp_path / "s1")

    stage2 = _next_stage(
        tmp_path / "s1",
        one_camera_meta,
        "--training_stage=fusion",
        "--fusion_type=rectify",
        "--single_camera=true",
        "--fusion_refine_iters=0",
    )
    assert stage2.multiview.candidate_keys(0)[0] == FRONT
    for _ in range(2):
        loss, info = _train_step(stage2, one_camera_meta, one_camera_root)
    assert {"alignment_loss", "pose_loss", "aligned_shift"} <= set(info) and info["aligned_shift"] > 0
    assert info["reference_share"] < 1.0
    stage2.save_pretrained(tmp_path / "s2")

    stage3 = _next_stage(tmp_path / "s2", one_camera_meta, "--training_stage=joint")
    assert stage3.config.single_camera and stage3.config.fusion_type == "rectify"
    for _ in range(2):
        loss, info = _train_step(stage3, one_camera_meta, one_camera_root)
    assert {"action_loss", "alignment_loss", "pose_loss"} <= set(info)
    stage3.eval()
    batch = {k: v for k, v in _batch(one_camera_meta, one_camera_root, stage3).items() if k != FRONT + "x"}
    assert torch.isfinite(stage3.predict_action_chunk(batch)).all()


def _batch(meta, root, policy):
    from conftest import processed_batch

    return processed_batch(policy.config, meta, root, batch_size=4)


def test_single_camera_views_have_exact_corners(mv_meta, mv_root):
    """The synthetic views rectified at their corners give back the reference image (what the view kept), and the
    auxiliary cameras of a multi-view dataset are not used in the mode."""
    from conftest import make_policy, processed_batch

    from lerobot_lpaf.multiview.transform import SYNTHETIC_VIEWS, view_generator

    policy = make_policy(
        mv_meta,
        "fusion",
        pretrained_path="unused",
        fusion_type="rectify",
        single_camera=True,
        single_camera_jitter=0.0,
        global_view_augment_turn_deg=30.0,
        reference_pair_prob=0.25,
    )
    batch = processed_batch(policy.config, mv_meta, mv_root, batch_size=16)
    batch = {k: v for k, v in batch.items() if k != "observation.images.global_p45"}  # not needed in the mode
    sel = policy.multiview.select(batch, 0, view_generator(0, "fusion", 0))
    assert sel.keys == (REF, SYNTHETIC_VIEWS)
    inputs, corners = policy._single_camera_views(sel, torch.Generator().manual_seed(0))
    ref_rows = sel.view_index == 0
    assert 0 < int(ref_rows.sum()) < 16
    assert torch.equal(inputs[ref_rows], batch[REF][ref_rows])
    assert torch.equal(corners[ref_rows], hg.canonical().expand(int(ref_rows.sum()), 4, 2))
    synthetic = ~ref_rows
    assert not torch.equal(inputs[synthetic], batch[REF][synthetic])
    # Rectified at their corners the views come back onto the reference image (up to the blur of two bilinear
    # resamplings of the fixture's noise texture); rectified at another row's corners they do not.
    views, exact, reference = inputs[synthetic], corners[synthetic], batch[REF][synthetic]
    kept = _kept([hg.invert_corners(exact), exact], views)
    error = (hg.warp_images(views, exact) - reference).abs()[kept].mean()
    wrong = (hg.warp_images(views, exact.roll(1, 0)) - reference).abs()[kept].mean()
    assert error < 0.6 * wrong, (float(error), float(wrong))


def test_stage2_without_auxiliary_camera_names_the_single_camera_option(one_camera_meta, tmp_path):
    from conftest import make_policy

    make_policy(one_camera_meta, reference_image_key=FRONT, wrist_image_keys=[WRIST]).save_pretrained(
        tmp_path / "s1"
    )
    with pytest.raises(ValueError, match="no auxiliary global camera is known") as err:
        _next_stage(tmp_path / "s1", one_camera_meta, "--training_stage=fusion", "--fusion_type=rectify")
    assert "--policy.single_camera=true" in str(err.value)

"""The rectify fusion's homography estimate under appearance changes (issue 21): an alignment cost that a gain
and a bias of the light do not move, a confidence check that falls back instead of warping the image away, and
tracking that re-fits only when the view changes; on buttons3d frames rendered by the env (96 px)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from lerobot_lpaf.policy import homography as hg
from lerobot_lpaf.policy.fusion import RectifyFusion

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_RECT = ROOT / "examples" / "checkpoints" / "buttons3d_landmark" / "lpaf_rect"
# Per-channel gain and bias of a change of light and exposure (images in [0, 1]): much dimmer, bluer.
GAIN = torch.tensor([0.45, 0.6, 0.8]).view(1, 3, 1, 1)
BIAS = torch.tensor([0.2, -0.1, 0.3]).view(1, 3, 1, 1)


def pixels(a: torch.Tensor, b: torch.Tensor) -> float:
    """Mean distance of two sets of corners, in pixels of a 96 px image."""
    return (a - b).norm(dim=-1).mean().item() * 48


def _tensor(images: list[np.ndarray]) -> torch.Tensor:
    return torch.tensor(np.stack(images)).permute(0, 3, 1, 2).float() / 255


@pytest.fixture(scope="module")
def frames():
    """Four scenes seen from the reference camera, from a camera moved to 45 deg and from 48 deg (a drift), in
    [0, 1] (4, 3, 96, 96) each, and the exact table-plane corners of the two moved cameras."""
    import gymnasium as gym

    import lerobot_lpaf.envs  # noqa: F401
    from lerobot_lpaf.envs.camera import CameraPose, table_plane_corners

    env = gym.make("lerobot_lpaf/Buttons3D-v0", disable_env_checker=True, landmark=True, image_size=96)
    poses = {"ref": CameraPose(0.0), "p45": CameraPose(45.0), "p48": CameraPose(48.0)}
    views: dict[str, list[np.ndarray]] = {k: [] for k in poses}
    for seed in range(4):
        env.reset(seed=seed)
        for key, image in env.unwrapped.render_global_views(poses).items():
            views[key].append(image)
    env.close()
    truth = {
        k: torch.tensor(table_plane_corners(poses["ref"], poses[k], 96), dtype=torch.float32)
        for k in ("p45", "p48")
    }
    return {k: _tensor(v) for k, v in views.items()}, truth


def _fusion(template: torch.Tensor, predicts: torch.Tensor, **kwargs) -> RectifyFusion:
    """A rectify fusion in eval mode whose template is the mean of ``template`` and whose regressor predicts
    ``predicts`` (4, 2) for every image (its last layer starts at zero: the bias alone is the offset)."""
    fusion = RectifyFusion(8, 8, 48, 8, 8, align_starts=2, synthetic_turn=0.0, **kwargs).eval()
    fusion.update_template(template)
    with torch.no_grad():
        fusion.regressor.head[2].bias.copy_((predicts - hg.canonical()).flatten())
    return fusion


def test_refinement_of_a_relit_image_against_itself_returns_to_the_identity(frames):
    """The alignment cost is blind to a gain and a bias per channel: an image refined against itself under a
    much dimmer, bluer light, from corners 3-4 pixels off, comes back to the identity within 0.1 pixel (raw
    pixel differences, which the gain and bias change everywhere, left it half a pixel off)."""
    views, _ = frames
    ref = views["ref"][:2]
    relit = ref * GAIN + BIAS
    offset = torch.tensor([[0.08, -0.06], [0.05, 0.07], [-0.07, 0.04], [0.06, -0.05]])
    start = hg.canonical().expand(2, 4, 2) + offset
    refined = hg.refine(relit, ref, start)
    assert pixels(start, hg.canonical()) > 3.0
    assert pixels(refined, hg.canonical().expand(2, 4, 2)) < 0.1, refined
    # 0 up to the small variance floor (NCC_EPS) that makes a flat image's score 0
    torch.testing.assert_close(
        hg.alignment_cost(relit, ref, hg.canonical().expand(2, 4, 2)), torch.zeros(2), atol=5e-3, rtol=0
    )


def test_training_alignment_of_a_relit_stream_finds_the_table_plane_homography(frames):
    """The training-time alignment targets too: frames of the 45-deg camera under another light are aligned with
    the reference frames (taken under the training light) from 8 starting turns within 0.6 pixel of the exact
    homography (raw pixel differences: 1.3 pixels)."""
    views, truth = frames
    starts = hg.turned_canonical(torch.arange(8) * (2 * math.pi / 8))
    found, cost = hg.align_shared(views["p45"] * GAIN + BIAS, views["ref"], starts)
    assert pixels(found, truth["p45"]) < 0.6, (found, truth["p45"])
    assert cost < hg.alignment_cost(views["p45"], views["ref"], hg.canonical().expand(4, 4, 2)).mean()


def test_corners_that_no_camera_gives_are_not_plausible(frames):
    _, truth = frames
    canon = hg.canonical()
    bad = {
        "folded": canon[[0, 2, 1, 3]],
        "mirrored": canon * torch.tensor([-1.0, 1.0]),
        "tiny": canon * 0.2,
        "far": canon + 2.5,
        "nan": torch.full((4, 2), float("nan")),
    }
    good = torch.stack([canon, truth["p45"], truth["p48"], hg.turned_canonical(torch.tensor([2.0]))[0]])
    assert hg.plausible_corners(good).all()
    assert not hg.plausible_corners(torch.stack(list(bad.values()))).any()


@pytest.mark.parametrize("frame", ["blank", "noise"])
def test_a_blank_or_corrupted_frame_falls_back_instead_of_warping_the_image_away(frames, frame):
    """At an episode's first call, a frame that matches nothing (flat grey, or noise) cannot pass the confidence
    check: the estimate falls back to the identity, not to the regressor's corners (here a regressor fooled
    into a turned, zoomed view) nor wherever a fit drifted. Within an episode, such a frame keeps the corners
    tracked from the previous call."""
    views, truth = frames
    image = (
        torch.full((1, 3, 96, 96), 0.5)
        if frame == "blank"
        else torch.rand(1, 3, 96, 96, generator=torch.Generator().manual_seed(0))
    )
    fooled = hg.turned_canonical(torch.tensor([1.0]))[0] * 0.7
    fusion = _fusion(views["ref"], fooled, refine_iters=30, track_iters=5)
    tracking = _fusion(views["ref"], truth["p45"] + 0.03, refine_iters=30, track_iters=5)
    with torch.inference_mode():
        corners = fusion.predict_corners(image)
        torch.testing.assert_close(corners, hg.canonical()[None])
        torch.testing.assert_close(fusion.rectify(image), image, atol=1e-5, rtol=0)  # no warp

        kept = tracking.predict_corners(views["p45"][:1])
        assert pixels(kept, truth["p45"]) < 2.0
        torch.testing.assert_close(tracking.predict_corners(image), kept)


def test_the_confidence_check_rejects_a_bad_fit(frames):
    """A regressor that predicts a folded quadrilateral: its fit is not trusted and the estimate falls back to
    the identity (right for this reference-view frame); a fit that scores below ``min_score`` is not trusted
    either."""
    views, truth = frames
    folded = hg.canonical()[[0, 2, 1, 3]]
    fusion = _fusion(views["ref"], folded, refine_iters=30, track_iters=5)
    with torch.inference_mode():
        corners = fusion.predict_corners(views["ref"][:1])
    torch.testing.assert_close(corners, hg.canonical()[None])

    good = _fusion(views["ref"], truth["p45"] + 0.03, refine_iters=30, track_iters=5)
    strict = _fusion(views["ref"], truth["p45"] + 0.03, refine_iters=30, track_iters=5, min_score=0.99)
    with torch.inference_mode():
        assert pixels(good.predict_corners(views["p45"][:1]), truth["p45"]) < 2.0  # scores about 0.9
        torch.testing.assert_close(strict.predict_corners(views["p45"][:1]), hg.canonical()[None])


def test_tracking_refits_only_when_the_view_changes(frames, monkeypatch):
    """Within an episode the kept corners are only re-scored: one fit at the first call (coarse), one re-fit at
    the second (full size), none while the view holds; a camera that drifts (45 -> 48 deg) lowers the score,
    which triggers a re-fit that follows it."""
    views, truth = frames
    fits = []
    fit = hg._fit
    monkeypatch.setattr(hg, "_fit", lambda *a, **k: fits.append(1) or fit(*a, **k))
    fusion = _fusion(views["ref"], truth["p45"] + 0.03, refine_iters=30, track_iters=5)
    counts = []
    with torch.inference_mode():
        for i in range(4):
            fusion.predict_corners(views["p45"][i : i + 1])
            counts.append(len(fits))
        assert counts == [1, 2, 2, 2], counts
        kept = fusion.predict_corners(views["p45"][:1])
        assert len(fits) == 2 and pixels(kept, truth["p45"]) < 1.5
        moved = fusion.predict_corners(views["p48"][:1])
    assert len(fits) == 3
    assert pixels(moved, truth["p48"]) < 1.5 < pixels(kept, truth["p48"]), (moved, kept, truth["p48"])


def test_shipped_rect_estimate_is_not_fooled_by_another_light():
    """The shipped lpaf_rect checkpoint (its regressor trained without photometric augmentation), camera where it
    was trained, light 40 % dimmer or brighter: the estimate stays within 1.5 pixels of the identity (with the
    refinement on raw pixel differences it was 17-35 pixels off)."""
    import gymnasium as gym

    import lerobot_lpaf.envs  # noqa: F401
    from lerobot_lpaf.tools.common.loading import load_policy

    policy, pre, _ = load_policy(str(SHIPPED_RECT), "cpu", required_type="lpaf")
    env = gym.make("lerobot_lpaf/Buttons3D-v0", disable_env_checker=True, landmark=True, image_size=96)
    model = env.unwrapped.sim.model
    base = (
        model.light_diffuse.copy(),
        model.vis.headlight.diffuse.copy(),
        model.vis.headlight.ambient.copy(),
    )
    errors = {}
    try:
        for scale in (0.6, 1.4):
            model.light_diffuse[:] = base[0] * scale
            model.vis.headlight.diffuse[:] = base[1] * scale
            model.vis.headlight.ambient[:] = base[2] * scale
            for seed in range(2):
                obs, _ = env.reset(seed=seed)
                raw = _tensor([obs["pixels"]["global"]])
                image = pre({"observation.images.global": raw, "task": ["Press the red button."]})
                policy.reset()
                with torch.inference_mode():
                    corners = policy.fusion.predict_corners(image["observation.images.global"])
                errors[scale, seed] = pixels(corners, hg.canonical()[None])
    finally:
        env.close()
    assert max(errors.values()) < 1.5, errors


def test_the_regressor_learns_from_jittered_images(mv_meta, mv_root):
    """Stage 2 of a rectify policy: the corner regressor reads every training image (the batch's and its
    synthetic views) through the photometric jitter, in the images' normalisation, with the geometric targets
    unchanged; fusion_rectify_jitter=0 leaves them as they are, and inference never jitters."""
    from conftest import make_policy, processed_batch

    seen: list[torch.Tensor] = []

    def spy(policy):
        regress = policy.fusion.regress
        policy.fusion.regress = lambda images: seen.append(images.detach().clone()) or regress(images)

    for strength in (0.0, 1.0):
        policy = make_policy(
            mv_meta, "fusion", pretrained_path="unused", fusion_type="rectify", fusion_rectify_jitter=strength
        )
        batch = processed_batch(policy.config, mv_meta, mv_root, batch_size=4)
        spy(policy)
        policy.train()
        seen.clear()
        policy.forward(batch)
        (regressor_input,) = seen
        assert regressor_input.shape[0] == 4 * (1 + policy.fusion.synthetic_per_image)
        if strength == 0:
            plain = regressor_input
    # The same selection, views and targets (the jitter draws after them), other pixels.
    assert plain.shape == regressor_input.shape and not torch.allclose(plain, regressor_input, atol=1e-3)

    def refuse(images):
        raise AssertionError("jittered outside training")

    policy.eval()
    policy.fusion.pose_loss(batch[policy.roles.reference], hg.canonical().expand(4, 4, 2), refuse)


def test_local_contrast_ignores_a_gain_and_a_bias_and_sees_a_light_ramp_less():
    """``local_contrast`` of a frame with a gain and bias per channel is the frame's own (no floor); with a gain
    ramp across the picture (a lamp at one side) the ZNCC of the two stays near 1 in local contrast, where the
    raw pixels' drops."""
    views = torch.rand(2, 3, 48, 48)
    relit = views * GAIN + BIAS
    torch.testing.assert_close(
        hg.local_contrast(relit, floor=0.0), hg.local_contrast(views, floor=0.0), atol=1e-3, rtol=1e-3
    )
    ramp = torch.linspace(0.4, 1.6, 48).view(1, 1, 1, 48)
    lit = (views * ramp).clamp(0, 1)
    ident = hg.canonical().expand(2, 4, 2)
    raw = hg.ncc_score(lit, views, ident)
    contrast = hg.ncc_score(hg.local_contrast(lit), hg.local_contrast(views), ident)
    assert bool((contrast > 0.9).all()) and bool((contrast > raw + 0.05).all()), (raw, contrast)


def test_box_mean_is_the_replicate_padded_average_pooling():
    """``box_mean`` (an integral image) equals a stride-1 average pooling of the replicate-padded images, for
    windows that fit the image and one wider than it."""
    images = torch.rand(2, 3, 20, 17) * 4 - 1
    for window in (1, 3, 9, 21):
        pad = window // 2
        pooled = F.avg_pool2d(F.pad(images, (pad,) * 4, mode="replicate"), window, 1)
        torch.testing.assert_close(hg.box_mean(images, window), pooled, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="odd"):
        hg.box_mean(images, 4)


def test_local_starts_turn_and_scale_an_estimate_about_its_centre():
    """The first start is the estimate; the others keep its centre and scale its corners' spread by 0.8 / 1.25
    or turn it by 0.3 rad."""
    corners = hg.canonical()[None] * 0.7 + torch.tensor([0.1, -0.2])
    starts = hg.local_starts(corners, 5)  # (1, 5, 4, 2)
    assert starts.shape == (1, 5, 4, 2)
    torch.testing.assert_close(starts[:, 0], corners)
    torch.testing.assert_close(starts[0].mean(1), corners.mean(1).expand(5, 2))
    spread = (starts[0] - corners.mean(1)).norm(dim=-1).mean(-1) / (corners[0] - corners.mean(1)).norm(
        dim=-1
    ).mean()
    torch.testing.assert_close(spread, torch.tensor([1.0, 0.8, 1.25, 1.0, 1.0]))
    with pytest.raises(ValueError, match=r"count must be in \[1, 9\], found 10"):
        hg.local_starts(corners, 10)


@pytest.mark.parametrize("value", [0, 10])
def test_a_bad_number_of_refine_starts_is_refused(value):
    from lerobot_lpaf.policy.configuration_lpaf import LpafConfig

    with pytest.raises(ValueError, match=rf"fusion_refine_starts in \[1, 9\].*{value}\."):
        LpafConfig(fusion_type="rectify", fusion_refine_starts=value)


SHIPPED_V3 = ROOT / "examples" / "checkpoints" / "buttons3d_appearance_3seeds" / "seed0" / "lpaf_rect"


@pytest.mark.parametrize(
    ("move", "seed"),
    [("appearance", 5000000), ("appearance", 5000006), ("remount", 5000006), ("remount", 5000014)],
)
def test_the_rescue_finds_the_table_plane_where_one_start_lands_in_a_wrong_fit(move, seed):
    """Frames (episode seeds no evaluation uses) where the shipped seed-0 lpaf_rect's fit from its regressor's
    corners alone lands 6-36 px off the exact table-plane homography, under an appearance draw of the
    evaluation's ranges or a random remount: with the rescue (``fusion_refine_starts`` 5, the default) the
    estimate is within 2 px."""
    import gymnasium as gym
    from lerobot.envs.configs import EnvConfig

    import lerobot_lpaf.envs  # noqa: F401
    from lerobot_lpaf.envs.camera import CameraPose, table_plane_corners
    from lerobot_lpaf.tools.common.appearance import parse_appearance_option, with_appearance
    from lerobot_lpaf.tools.common.loading import load_policy
    from lerobot_lpaf.tools.experiments.plan import APPEARANCE_SET

    policy, pre, _ = load_policy(str(SHIPPED_V3), "cpu", required_type="lpaf")
    assert policy.config.fusion_refine_starts == 5  # the checkpoint predates the field: the default
    kwargs = {"landmark": True, "image_size": 96}
    if move == "remount":
        kwargs.update(
            camera_azimuth_range=(-90.0, 90.0),
            camera_elevation_range=(35.0, 75.0),
            camera_distance_range=(0.8, 1.05),
            camera_fovy_range=(35.0, 60.0),
            camera_target_offset_range=0.05,
            camera_roll_range=(-10.0, 10.0),
        )
    cfg = EnvConfig.get_choice_class("buttons3d")(**kwargs)
    if move == "appearance":
        cfg = with_appearance(cfg, parse_appearance_option([APPEARANCE_SET]))
    env = gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        truth = torch.tensor(table_plane_corners(CameraPose(0.0), env.unwrapped.camera_pose, 96))
    finally:
        env.close()
    image = pre(
        {"observation.images.global": _tensor([obs["pixels"]["global"]]), "task": ["Press a button."]}
    )
    fusion = policy.fusion
    errors = {}
    for starts in (1, 5):
        fusion.refine_starts = starts
        with torch.inference_mode():
            corners, _ = fusion._estimate(fusion._small(image["observation.images.global"]))
        errors[starts] = pixels(corners[0], truth.float())
    assert errors[1] > 6.0 and errors[5] < 2.0, errors

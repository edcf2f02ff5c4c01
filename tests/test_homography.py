"""The rectify fusion's geometry: four-point homographies, warping, inversion, and the photometric alignment
that gives its regressor its targets, checked against the exact table-plane homography of rendered views."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lerobot_lpaf.policy import homography as hg


def test_identity_corners_reproduce_the_image_and_inverse_corners_undo_a_warp():
    images = torch.rand(3, 3, 24, 24)
    ident = hg.canonical().expand(3, 4, 2)
    torch.testing.assert_close(hg.warp_images(images, ident), images, atol=1e-5, rtol=0)
    moves = hg.random_corners(3, torch.Generator().manual_seed(0), max_turn_deg=30, jitter=0.05)
    back = hg.invert_corners(hg.invert_corners(moves))
    torch.testing.assert_close(back, moves, atol=1e-4, rtol=0)
    h = hg.homography_from_points(hg.canonical().expand(3, 4, 2), moves)
    torch.testing.assert_close(
        hg.apply_homography(h, hg.canonical().expand(3, 4, 2)), moves, atol=1e-5, rtol=0
    )


def test_quarter_turn_corners_rotate_the_picture():
    image = torch.zeros(1, 1, 8, 8)
    image[0, 0, 0, 7] = 1.0  # top-right pixel
    quarter = hg.turned_canonical(torch.tensor([math.pi / 2]))  # reads the input turned by +90 deg
    out = hg.warp_images(image, quarter, padding="zeros")
    # output pixel u reads the input at R(90) u: the top-right input pixel lands at the top-left
    assert out[0, 0].argmax().item() == 0


def test_photometric_optimisation_runs_in_inference_mode():
    """lerobot-eval's rollout calls select_action inside torch.inference_mode(), where torch.enable_grad() alone
    records nothing: refine and align_shared give the same corners there as outside it."""
    gen = torch.Generator().manual_seed(0)
    images, template = torch.rand(2, 3, 24, 24, generator=gen), torch.rand(1, 3, 24, 24, generator=gen)
    starts = hg.canonical().expand(2, 4, 2)
    refined = hg.refine(images, template, starts, (3,), (24,))
    aligned, _ = hg.align_shared(images, images.flip(-1), starts, (3,), (24,))
    with torch.inference_mode():
        inference_images = images.clone()  # an inference tensor, like every input there
        torch.testing.assert_close(hg.refine(inference_images, template, starts, (3,), (24,)), refined)
        again, _ = hg.align_shared(inference_images, inference_images.flip(-1), starts, (3,), (24,))
        torch.testing.assert_close(again, aligned)
    assert not torch.equal(refined, starts)


@pytest.fixture(scope="module")
def rendered_pairs():
    import gymnasium as gym

    import lerobot_lpaf.envs  # noqa: F401
    from lerobot_lpaf.envs.camera import CameraPose, table_plane_corners

    env = gym.make("lerobot_lpaf/Buttons3D-v0", disable_env_checker=True, landmark=True, image_size=96)
    reference = CameraPose(0.0)
    pose = CameraPose(60.0, 65.0, 1.0, 40.0, (0.03, -0.02), 5.0)  # a remount: every pose parameter changed
    refs, auxs = [], []
    for seed in range(4):
        env.reset(seed=seed)
        views = env.unwrapped.render_global_views({"r": reference, "a": pose})
        refs.append(views["r"])
        auxs.append(views["a"])
    env.close()

    def tensor(images):
        return torch.tensor(np.stack(images)).permute(0, 3, 1, 2).float() / 255

    truth = torch.tensor(table_plane_corners(reference, pose, 96), dtype=torch.float32)
    return tensor(auxs), tensor(refs), truth


def test_alignment_recovers_the_table_plane_homography_of_a_remount(rendered_pairs):
    """Multi-start photometric alignment of four frames of a remounted camera finds the exact table-plane
    homography (computed from both cameras' calibration, which the alignment never sees) within 2 pixels."""
    aux, ref, truth = rendered_pairs
    starts = hg.turned_canonical(torch.arange(8) * (2 * math.pi / 8))
    found, err = hg.align_shared(aux, ref, starts)
    pixels = (found - truth).norm(dim=-1).mean().item() * 48  # normalised units -> pixels at 96 px
    assert pixels < 2.0, (found, truth)
    identity_err = hg.alignment_cost(aux, ref, hg.canonical().expand(4, 4, 2)).mean()
    assert err < 0.5 * identity_err


def test_oracle_rectifies_with_the_exact_homography_of_the_cell_pose(mv_meta):
    """set_oracle gives a rectify policy the table-plane homography of the evaluated camera pose (its global
    image is then warped by exactly those corners); None restores the prediction; other fusions refuse."""
    import dataclasses

    from conftest import make_policy

    from lerobot_lpaf.envs.camera import CameraPose, table_plane_corners
    from lerobot_lpaf.envs.configs import Buttons3DEnvConfig
    from lerobot_lpaf.tools.evaluate.rollout import LoadedPolicy, set_oracle

    policy = make_policy(mv_meta, "fusion", pretrained_path="unused", fusion_type="rectify")
    loaded = LoadedPolicy("rect", "unused", {}, policy, None, None)
    base = Buttons3DEnvConfig(image_size=96)
    moved = dataclasses.replace(base, camera_azimuth=45.0, camera_elevation=65.0)
    set_oracle(loaded, base, moved)
    truth = torch.tensor(
        table_plane_corners(CameraPose(0.0), CameraPose(45.0, 65.0), 96), dtype=torch.float32
    )
    images = torch.rand(2, 3, 16, 16)
    torch.testing.assert_close(policy.fusion.predict_corners(images), truth.expand(2, 4, 2))
    torch.testing.assert_close(policy.global_input(images), hg.warp_images(images, truth.expand(2, 4, 2)))
    set_oracle(loaded, base, None)
    torch.testing.assert_close(policy.fusion.predict_corners(images), hg.canonical().expand(2, 4, 2))
    with pytest.raises(ValueError, match="fusion_type='rectify'"):
        set_oracle(LoadedPolicy("mlp", "unused", {}, make_policy(mv_meta), None, None), base, moved)


def test_refinement_against_a_template_recovers_a_perturbed_homography(rendered_pairs):
    """refine: from corners off by a few pixels, photometric refinement of each image against one template
    (here the reference view of the same frame) moves them to the exact table-plane homography."""
    aux, ref, truth = rendered_pairs
    start = truth.expand(1, 4, 2) + torch.tensor([[0.08, -0.06], [0.05, 0.07], [-0.07, 0.04], [0.06, -0.05]])
    before = (start - truth).norm(dim=-1).mean().item() * 48
    refined = hg.refine(aux[:1], ref[:1], start)
    after = (refined - truth).norm(dim=-1).mean().item() * 48
    assert before > 3.0 and after < 1.5, (before, after)


def test_rectify_targets_of_a_per_episode_stream_are_aligned_per_episode():
    """A stream whose pose is drawn per episode: alignment_targets aligns (and caches) it per (stream, episode),
    finding each episode's own table-plane homography; without episode_index it aligns each sample alone and
    caches nothing."""
    import gymnasium as gym

    import lerobot_lpaf.envs  # noqa: F401
    from lerobot_lpaf.envs.camera import CameraPose, table_plane_corners
    from lerobot_lpaf.policy.fusion import RectifyFusion

    env = gym.make("lerobot_lpaf/Buttons3D-v0", disable_env_checker=True, landmark=True, image_size=96)
    reference = CameraPose(0.0)
    poses = [CameraPose(60.0, 65.0, 1.0, 40.0, (0.03, -0.02), 5.0), CameraPose(-40.0, 50.0)]  # episodes 0, 1
    refs, auxs = [], []
    for seed in range(6):
        env.reset(seed=seed)
        views = env.unwrapped.render_global_views({"r": reference, "a": poses[seed // 3]})
        refs.append(views["r"])
        auxs.append(views["a"])
    env.close()

    def tensor(images):
        return torch.tensor(np.stack(images)).permute(0, 3, 1, 2).float() / 255

    aux, ref = tensor(auxs), tensor(refs)
    view_index, keys = torch.ones(6, dtype=torch.long), ("ref", "orbit")
    episode_index = torch.tensor([0, 0, 0, 1, 1, 1])
    fusion = RectifyFusion(8, 8, 32, 8, 8, align_starts=8, synthetic_turn=0.0)
    targets = fusion.alignment_targets(aux, ref, view_index, keys, episode_index, {"orbit"})
    assert set(fusion._targets) == {("orbit", 0), ("orbit", 1)}
    for episode, pose in enumerate(poses):
        truth = torch.tensor(table_plane_corners(reference, pose, 96), dtype=torch.float32)
        rows = targets[3 * episode : 3 * episode + 3]
        assert torch.equal(rows, rows[:1].expand_as(rows))  # one target per episode
        assert (rows[0] - truth).norm(dim=-1).mean().item() * 48 < 3.0, (episode, rows[0], truth)
    alone = RectifyFusion(8, 8, 32, 8, 8, align_starts=8, synthetic_turn=0.0)
    alone.alignment_targets(aux[:2], ref[:2], view_index[:2], keys, None, {"orbit"})
    assert alone._targets == {}


def test_rectify_target_follows_the_solution_later_frames_agree_on():
    """A nearly symmetric scene (2-fold here, like a square table seen from a side): on a stream's first frames
    the identity wins the alignment by a little (a faint mark), on its later frames, seen half a turn away from
    the reference, a clear landmark that only the half turn aligns. The target follows the later frames: the
    first alignment's runner-up is weighed on the next sightings instead of the first winner being cached (and
    then only refined, which cannot leave the identity's basin)."""
    import torch.nn.functional as F

    from lerobot_lpaf.policy.fusion import RectifyFusion

    def half_turn(images):
        return torch.rot90(images, 2, dims=(-2, -1))

    noise = torch.rand(4, 3, 12, 12, generator=torch.Generator().manual_seed(0))
    noise = F.interpolate(noise, (48, 48), mode="bilinear", align_corners=False)
    symmetric = noise + half_turn(noise)  # (4, 3, 48, 48), the same half a turn away
    faint, clear = symmetric.clone(), symmetric.clone()
    faint[..., 4:16, 4:16] += 0.3
    clear[..., 4:16, 4:16] += 2.0
    view_index, keys = torch.ones(4, dtype=torch.long), ("ref", "aux")
    starts = hg.turned_canonical(torch.arange(8) * (math.pi / 4))
    fusion = RectifyFusion(8, 8, 48, 8, 8, align_starts=8, synthetic_turn=0.0)

    first = fusion.alignment_targets(faint, faint, view_index, keys)[0]
    torch.testing.assert_close(first, hg.canonical(), atol=0.02, rtol=0)  # the first frames: the identity
    truth, _ = hg.align_shared(half_turn(clear), clear, starts)
    assert (truth - hg.canonical()).norm(dim=-1).mean() > 1.0  # the later frames alone: the half turn
    for _ in range(4):
        later = fusion.alignment_targets(half_turn(clear), clear, view_index, keys)[0]
    assert (later - truth).norm(dim=-1).mean().item() * 24 < 0.5, (later, truth)

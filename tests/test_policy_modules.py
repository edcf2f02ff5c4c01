"""Unit tests of the lpaf building blocks: fusion modules, alignment loss, tokenizer, config validation."""

from __future__ import annotations

import math

import pytest
import torch

from lerobot_lpaf.policy import LpafConfig
from lerobot_lpaf.policy.fusion import AffineFusion, MixerFusion, MLPFusion, make_fusion
from lerobot_lpaf.policy.modeling_lpaf import alignment_loss
from lerobot_lpaf.policy.processor_lpaf import hash_words


@pytest.mark.parametrize("fusion_type", ["mlp", "mixer", "attention", "warp", "affine", "none"])
def test_fusion_starts_as_identity(fusion_type):
    cfg = LpafConfig(fusion_type=fusion_type, fusion_hidden_dim=8, fusion_token_hidden_dim=8, device="cpu")
    fusion = make_fusion(cfg, num_tokens=8, dim=16, grid=(2, 3))  # 6 global tokens + 2 wrist tokens
    tokens = torch.randn(3, 8, 16)
    # warp resamples its grid at the token centres (bilinear, exact up to rounding); the others are exact.
    tol = 1e-6 if fusion_type == "warp" else 0
    torch.testing.assert_close(fusion(tokens), tokens, rtol=0, atol=tol)
    params = sum(p.numel() for p in fusion.parameters())
    assert (params > 0) == (fusion_type != "none")


def test_fusion_types_and_sizes():
    cfg = LpafConfig(fusion_hidden_dim=8, fusion_token_hidden_dim=4, device="cpu")
    assert isinstance(make_fusion(cfg, 6, 16), MLPFusion)
    cfg.fusion_type = "mixer"
    assert isinstance(make_fusion(cfg, 6, 16), MixerFusion)
    cfg.fusion_type = "affine"
    affine = make_fusion(cfg, 6, 16)
    assert isinstance(affine, AffineFusion) and sum(p.numel() for p in affine.parameters()) == 32


def _perturb(module: torch.nn.Module) -> None:
    torch.manual_seed(0)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn_like(p) * 0.5)


def test_mixer_moves_information_between_tokens_mlp_cannot():
    """Changing token 0 changes the mixer's output at token 3; a per-token MLP's output at 3 stays put."""
    tokens = torch.randn(1, 6, 16)
    changed = tokens.clone()
    changed[:, 0] = torch.randn(16)
    mixer, mlp = MixerFusion(6, 16, 8, 8), MLPFusion(16, 8)
    _perturb(mixer)
    _perturb(mlp)
    assert not torch.allclose(mixer(tokens)[:, 3], mixer(changed)[:, 3])
    torch.testing.assert_close(mlp(tokens)[:, 3], mlp(changed)[:, 3])


def test_warp_fusion_needs_a_grid():
    cfg = LpafConfig(fusion_type="warp", device="cpu")
    with pytest.raises(ValueError, match="needs the global view's token grid"):
        make_fusion(cfg, 6, 16)
    with pytest.raises(ValueError, match="does not fit in 6 tokens"):
        make_fusion(cfg, 6, 16, grid=(3, 3))


def _warp(grid=(4, 4), num_tokens=18, dim=8):
    from lerobot_lpaf.policy.fusion import WarpFusion

    return WarpFusion(grid, num_tokens, dim, hidden_dim=8, pose_hidden_dim=8, search_angles=36)


def test_warp_quarter_turn_rotates_the_grid_and_keeps_wrist_tokens():
    """With the initial generator (in-plane rotation), a 90 deg turn reads output (row i, col j) from input
    (row j, col g-1-i) of a square grid: a permutation of the global tokens; wrist tokens pass through."""
    warp = _warp()
    tokens = torch.randn(2, 18, 8)  # 16 global + 2 wrist
    out = warp(tokens, torch.full((2,), math.pi / 2))
    grid_in = tokens[:, :16].reshape(2, 4, 4, 8)
    expected = torch.stack([torch.stack([grid_in[:, j, 3 - i] for j in range(4)], 1) for i in range(4)], 1)
    torch.testing.assert_close(out[:, :16].reshape(2, 4, 4, 8), expected, rtol=0, atol=1e-5)
    torch.testing.assert_close(out[:, 16:], tokens[:, 16:])


def test_warp_search_finds_each_streams_turn_and_pose_loss_learns_it():
    """Inputs made by turning the reference grid back by 90 deg: the search returns +90 deg for that stream and
    0 for the reference stream; a few steps on the pose loss teach the predictor both."""
    torch.manual_seed(0)
    warp = _warp()
    target = torch.randn(12, 18, 8)
    quarter = torch.full((12,), math.pi / 2)
    with torch.no_grad():
        turned = torch.cat([warp.resample(target, -quarter), target[:, 16:]], dim=1)  # (12, 18, 8)
    view_index = torch.tensor([0] * 6 + [1] * 6)
    inputs = torch.where(view_index[:, None, None] == 0, target, turned)
    angle = warp.search_angle(inputs, target, view_index)
    torch.testing.assert_close(angle, torch.where(view_index == 0, 0.0, math.pi / 2), rtol=0, atol=0.05)
    torch.testing.assert_close(warp(inputs, angle)[:, :16], target[:, :16], rtol=0, atol=0.01)

    optimizer = torch.optim.Adam(warp.parameters(), lr=1e-2)
    first = warp.pose_loss(inputs, angle).item()
    assert first == pytest.approx(
        0.5, abs=0.01
    )  # the initial predictor says 0: right for half of the samples
    for _ in range(100):
        optimizer.zero_grad()
        warp.pose_loss(inputs, angle).backward()
        optimizer.step()
    assert warp.pose_loss(inputs, angle).item() < 0.05
    predicted = warp.predict_angle(inputs)
    torch.testing.assert_close(predicted, angle, rtol=0, atol=0.35)


def test_warp_turns_compose_and_synthetic_views_only_in_training():
    """Turning by a then by b reads the grid at exp((a + b) G): the identity behind the synthetic views of the
    pose loss (a view turned by delta has turn angle - delta). Synthetic views are drawn only in training."""
    warp = _warp()
    warp.pose_augment = math.pi / 4
    tokens = torch.randn(2, 18, 8)
    quarter = torch.full((2,), math.pi / 2)
    with torch.no_grad():
        twice = warp.resample(torch.cat([warp.resample(tokens, quarter), tokens[:, 16:]], 1), quarter)
        torch.testing.assert_close(twice, warp.resample(tokens, 2 * quarter), rtol=0, atol=1e-5)
        angle = torch.zeros(2)
        warp.eval()
        assert warp.pose_loss(tokens, angle).item() == pytest.approx(0.0, abs=1e-6)  # predictor says 0
        warp.train()
        assert warp.pose_loss(tokens, angle).item() > 1e-3  # synthetic views have turns != 0


def test_warp_search_gives_a_lone_sample_no_turn():
    warp = _warp()
    tokens, target = torch.randn(3, 18, 8), torch.randn(3, 18, 8)
    angle = warp.search_angle(tokens, target, torch.tensor([0, 1, 1]))
    assert angle[0] == 0.0 and angle[1] == angle[2]


def test_mixer_rejects_wrong_token_count():
    with pytest.raises(ValueError, match="built for 6 tokens, got 5"):
        MixerFusion(6, 16, 8, 8)(torch.randn(1, 5, 16))


def test_alignment_loss_values():
    a = torch.randn(2, 5, 8)
    assert alignment_loss(a, a.clone(), "cos").item() == pytest.approx(0.0, abs=1e-6)
    assert alignment_loss(-a, a, "cos").item() == pytest.approx(2.0, abs=1e-6)
    assert alignment_loss(3 * a, a, "cos").item() == pytest.approx(0.0, abs=1e-6)  # scale-invariant
    assert alignment_loss(a + 1.0, a, "mse").item() == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(ValueError, match="'cos' or 'mse'"):
        alignment_loss(a, a, "l1")


@pytest.mark.parametrize("kind", ["cos", "mse"])
def test_alignment_loss_stops_the_gradient_of_its_target(kind):
    """The target (reference tokens) is stop-gradient: backward reaches the fused tokens and nothing that made
    the target, while the same loss without the stop-gradient would move the target too."""
    torch.manual_seed(0)
    encoder = torch.nn.Linear(8, 8)  # stands for the encoder that made the reference tokens
    fused = torch.randn(2, 5, 8, requires_grad=True)
    target = encoder(torch.randn(2, 5, 8))
    assert target.requires_grad
    alignment_loss(fused, target, kind).backward()
    assert fused.grad is not None and fused.grad.abs().sum() > 0
    assert encoder.weight.grad is None and encoder.bias.grad is None
    # The check can fail: with both sides differentiable, the target's encoder does get a gradient.
    from lerobot_lpaf.policy.fusion import per_sample_alignment

    per_sample_alignment(fused, encoder(torch.randn(2, 5, 8)), kind).mean().backward()
    assert encoder.weight.grad is not None and encoder.weight.grad.abs().sum() > 0


def test_hash_tokenizer_is_stable_and_masked():
    ids, mask = hash_words("Press the RED button!", vocab_size=64, max_length=6)
    assert ids == hash_words("press the red button", 64, 6)[0]
    assert mask == [True] * 4 + [False] * 2
    assert ids[4:] == [0, 0] and all(1 <= i < 64 for i in ids[:4])
    assert hash_words("a b c d e f g h", 64, 3)[1] == [True] * 3
    assert hash_words("", 64, 3) == ([0, 0, 0], [False] * 3)


@pytest.mark.parametrize(
    "field,value,allowed",
    [
        ("fusion_type", "transformer", "mlp"),
        ("alignment_loss", "l1", "cos"),
        ("training_stage", "stage2", "action"),
        ("curriculum", "random", "progressive"),
        ("vision_stem", "resnet", "patch"),
    ],
)
def test_config_rejects_unknown_choices(field, value, allowed):
    with pytest.raises(ValueError, match=rf"`{field}` must be one of \[.*'{allowed}'.*\], found '{value}'"):
        LpafConfig(**{field: value}, device="cpu")


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="n_action_steps"):
        LpafConfig(chunk_size=4, n_action_steps=5, device="cpu")
    with pytest.raises(ValueError, match="reference_pair_prob"):
        LpafConfig(reference_pair_prob=1.5, device="cpu")
    with pytest.raises(ValueError, match="view_mixing"):
        LpafConfig(view_mixing=True, training_stage="fusion", device="cpu")
    with pytest.raises(ValueError, match="one angle per auxiliary key"):
        LpafConfig(auxiliary_image_keys=["a", "b"], auxiliary_view_angles=[45.0], device="cpu")


def test_config_presets_and_delta_indices():
    cfg = LpafConfig(chunk_size=5, n_action_steps=3, optimizer_lr=1e-3, device="cpu")
    assert cfg.action_delta_indices == [0, 1, 2, 3, 4]
    assert cfg.observation_delta_indices is None and cfg.reward_delta_indices is None
    assert cfg.get_optimizer_preset().lr == 1e-3
    assert cfg.vision_frozen is False
    assert LpafConfig(vision_pretrained="x", device="cpu").vision_frozen is True
    assert LpafConfig(vision_pretrained="x", freeze_vision_encoder=False, device="cpu").vision_frozen is False


@pytest.mark.parametrize("patch", [8, 12, 16])
def test_conv_stem_keeps_the_patch_grid(patch):
    from lerobot_lpaf.policy.encoders import ViTEncoder, conv_stem

    stem = conv_stem(patch, 64)
    convs = [m for m in stem if isinstance(m, torch.nn.Conv2d)]
    assert math.prod(c.stride[0] for c in convs) == patch
    assert convs[0].kernel_size == convs[0].stride == (4, 4)  # patchify first
    assert all(c.kernel_size[0] == max(3, c.stride[0]) for c in convs[1:]) and convs[-1].out_channels == 64
    for depth in (0, 1):  # depth 0 = the default plain CNN
        enc = ViTEncoder((96, 96), patch, 64, depth, 4, 2.0, stem="conv")
        tokens = enc(torch.rand(2, 3, 96, 96))
        assert tokens.shape == (2, (96 // patch) ** 2, 64) == (2, enc.num_tokens((96, 96)), 64)
    with pytest.raises(ValueError, match="vision stem must be one of"):
        ViTEncoder((96, 96), patch, 64, 1, 4, 2.0, stem="resnet")


def test_conv_stem_needs_a_patch_divisible_by_4():
    with pytest.raises(
        ValueError, match="conv stem needs a patch size divisible by 4, found vision_patch_size=6"
    ):
        LpafConfig(vision_patch_size=6, device="cpu")
    assert LpafConfig(vision_patch_size=6, vision_stem="patch", device="cpu").vision_patch_size == 6


def test_attention_fusion_routes_content_between_positions():
    """Unlike the per-token MLP, the attention fusion's output at one patch depends on the input at other patches,
    and how much it fetches from each depends on the input (not a fixed map like the mixer's)."""
    from lerobot_lpaf.policy.fusion import AttentionFusion

    torch.manual_seed(0)
    attention, mlp = AttentionFusion(num_tokens=4, dim=8, hidden_dim=16, heads=2), MLPFusion(8, 16)
    for fusion in (attention, mlp):  # leave the identity: random output layers
        out_layer = fusion.out if fusion is attention else fusion.fc2
        torch.nn.init.normal_(out_layer.weight)
    x = torch.randn(1, 4, 8)
    moved = x.clone()
    moved[:, 3] += torch.randn(8)  # change only the last patch
    assert not torch.allclose(attention(x)[:, 0], attention(moved)[:, 0])
    assert torch.allclose(mlp(x)[:, 0], mlp(moved)[:, 0])
    with pytest.raises(ValueError, match="built for 4 tokens, got 3"):
        attention(x[:, :3])

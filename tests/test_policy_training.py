"""Training path of the lpaf policy: which parameters each stage trains, the losses per stage, and the
curriculum position buffer."""

from __future__ import annotations

import pytest
import torch
from conftest import make_policy, processed_batch
from lerobot.optim import AdamWConfig

GROUPS = ("vision", "fusion", "policy")


def _snapshot(policy):
    return {n: p.detach().clone() for n, p in policy.named_parameters()}


def _changed_groups(policy, before):
    changed = set()
    for name, param in policy.named_parameters():
        if not torch.equal(param.detach(), before[name]):
            changed.add(policy._module_group(name))
    return changed


def _perturb_fusion(policy):
    """Move the fusion away from its zero init so every fusion parameter gets a gradient."""
    with torch.no_grad():
        for p in policy.fusion.parameters():
            p.add_(torch.randn_like(p) * 0.01)


@pytest.mark.parametrize(
    "stage,overrides,expected",
    [
        ("action", {}, {"vision", "policy"}),
        ("action", {"freeze_vision_encoder": True}, {"policy"}),
        ("fusion", {}, {"fusion"}),
        ("joint", {}, {"vision", "fusion", "policy"}),
        ("joint", {"freeze_vision_encoder": True}, {"fusion", "policy"}),
        ("joint", {"freeze_policy": True}, {"fusion"}),
    ],
)
def test_stage_trains_exactly_its_parameters(mv_meta, mv_root, stage, overrides, expected):
    policy = make_policy(
        mv_meta,
        stage,
        pretrained_path=None if stage == "action" else "unused",
        fusion_type="mlp",
        reference_pair_prob=0.5,
        **overrides,
    )
    policy.train()
    _perturb_fusion(policy)
    assert policy.trainable_groups() == expected
    for name, param in policy.named_parameters():
        assert param.requires_grad == (policy._module_group(name) in expected), name
    optimizer = AdamWConfig(lr=1e-2, weight_decay=0.0).build(policy.get_optim_params())
    optim_ids = {id(p) for g in optimizer.param_groups for p in g["params"]}
    assert optim_ids == {id(p) for n, p in policy.named_parameters() if policy._module_group(n) in expected}

    before = _snapshot(policy)
    batch = processed_batch(policy.config, mv_meta, mv_root, batch_size=8)
    loss, info = policy.forward(batch)
    loss.backward()
    optimizer.step()
    assert _changed_groups(policy, before) == expected
    assert all(isinstance(v, float) for v in info.values())


def test_losses_per_stage(mv_meta, mv_root):
    action = make_policy(mv_meta, "action")
    batch = processed_batch(action.config, mv_meta, mv_root, batch_size=8)
    _, info = action.forward(batch)
    assert set(info) >= {"action_loss"} and "alignment_loss" not in info

    fusion = make_policy(mv_meta, "fusion", pretrained_path="unused", reference_pair_prob=0.0)
    fusion.load_state_dict(action.state_dict(), strict=False)
    loss, info = fusion.forward(batch)
    assert "action_loss" not in info and loss.item() == pytest.approx(info["alignment_loss"])
    assert loss.item() > 0.01  # auxiliary views differ from the reference

    # Reference/reference pairs: the identity fusion is already aligned (loss 0).
    ref_only = make_policy(mv_meta, "fusion", pretrained_path="unused", reference_pair_prob=1.0)
    assert ref_only.forward(batch)[0].item() == pytest.approx(0.0, abs=1e-6)

    joint = make_policy(
        mv_meta, "joint", pretrained_path="unused", alignment_weight=0.5, alignment_loss="mse"
    )
    loss, info = joint.forward(batch)
    assert loss.item() == pytest.approx(info["action_loss"] + 0.5 * info["alignment_loss"], rel=1e-5)


def test_view_mixing_trains_on_auxiliary_views(mv_meta, mv_root):
    policy = make_policy(mv_meta, "action", view_mixing=True)
    batch = processed_batch(policy.config, mv_meta, mv_root, batch_size=16)
    _, info = policy.forward(batch)
    assert info["active_views"] == 5.0 and info["reference_share"] < 1.0


def test_forward_does_not_mutate_batch(mv_meta, mv_root):
    policy = make_policy(mv_meta, "joint", pretrained_path="unused")
    batch = processed_batch(policy.config, mv_meta, mv_root)
    copy = {k: v.clone() if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
    policy.forward(batch)
    assert set(batch) == set(copy)
    assert all(torch.equal(batch[k], copy[k]) for k in batch if isinstance(batch[k], torch.Tensor))


def test_missing_auxiliary_streams_in_fusion_stage(mv_meta, mv_root):
    policy = make_policy(mv_meta, "fusion", pretrained_path="unused")
    batch = processed_batch(policy.config, mv_meta, mv_root)
    del batch["observation.images.global_m90"]
    with pytest.raises(
        KeyError,
        match=r"training stage 'fusion' needs the global camera streams .*missing "
        r"\['observation.images.global_m90'\]; image keys found: ",
    ):
        policy.forward(batch)


def test_curriculum_position_advances_and_survives_save_load(mv_meta, mv_root, tmp_path):
    from lerobot_lpaf.policy import LpafPolicy

    policy = make_policy(mv_meta, "fusion", pretrained_path="unused", curriculum_steps_per_view=3)
    batch = processed_batch(policy.config, mv_meta, mv_root, batch_size=8)
    assert policy.forward(batch)[1]["active_views"] == 3.0  # reference + the +-45 group
    for _ in range(7):
        policy.update()
    assert policy.curriculum_step == 7
    assert policy.forward(batch)[1]["active_views"] == 5.0  # +-90 added at step 3
    policy.save_pretrained(tmp_path / "ckpt")

    loaded = LpafPolicy.from_pretrained(tmp_path / "ckpt")
    assert loaded.curriculum_step == 7 and loaded.curriculum_position.tolist() == [1, 7]
    # A new stage started from this checkpoint starts its own curriculum at 0.
    loaded.config.training_stage = "joint"
    joint = LpafPolicy.from_pretrained(tmp_path / "ckpt", config=loaded.config)
    assert joint.curriculum_step == 0
    joint.update()
    assert joint.curriculum_position.tolist() == [2, 1]


def test_warp_fusion_losses_per_stage_and_save_load(mv_meta, mv_root, tmp_path):
    """warp: stage 2 trains only the fusion with alignment + pose loss at the searched turn; stage 3 adds both to
    the action loss; a saved warp checkpoint reloads with the same generator and predictions."""
    from lerobot_lpaf.policy import LpafPolicy

    fusion = make_policy(
        mv_meta, "fusion", pretrained_path="unused", fusion_type="warp", reference_pair_prob=0.3
    )
    fusion.train()
    batch = processed_batch(fusion.config, mv_meta, mv_root, batch_size=16)
    assert fusion.trainable_groups() == {"fusion"}
    loss, info = fusion.forward(batch)
    assert {"alignment_loss", "pose_loss", "searched_turn_deg"} <= set(info) and "action_loss" not in info
    assert loss.item() == pytest.approx(info["alignment_loss"] + info["pose_loss"], rel=1e-5)
    before = _snapshot(fusion)
    loss.backward()
    AdamWConfig(lr=1e-2, weight_decay=0.0).build(fusion.get_optim_params()).step()
    assert _changed_groups(fusion, before) == {"fusion"}
    assert not torch.equal(fusion.fusion.generator, before["fusion.generator"])  # the geometry is learned

    fusion.save_pretrained(tmp_path / "s2")
    loaded = LpafPolicy.from_pretrained(tmp_path / "s2")
    torch.testing.assert_close(loaded.fusion.generator, fusion.fusion.generator)
    fusion.eval()
    loaded.eval()
    torch.testing.assert_close(loaded.predict_action_chunk(batch), fusion.predict_action_chunk(batch))

    cfg = loaded.config
    cfg.training_stage, cfg.fusion_pose_weight = "joint", 0.5
    joint = LpafPolicy.from_pretrained(tmp_path / "s2", config=cfg)
    joint.train()
    loss, info = joint.forward(batch)
    expected = info["action_loss"] + info["alignment_loss"] + 0.5 * info["pose_loss"]
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_rectify_fusion_losses_per_stage_and_save_load(mv_meta, mv_root, tmp_path):
    """rectify: starts as the identity (same actions as without fusion); stage 2 trains only the fusion with
    alignment + corner loss; stage 3 adds both to the action loss; a checkpoint reloads with the same
    regressor and predictions."""
    from lerobot_lpaf.policy import LpafPolicy

    fusion = make_policy(
        mv_meta, "fusion", pretrained_path="unused", fusion_type="rectify", reference_pair_prob=0.3
    )
    batch = processed_batch(fusion.config, mv_meta, mv_root, batch_size=16)
    fusion.eval()
    images = batch[fusion.roles.reference]
    torch.testing.assert_close(fusion.global_input(images), images, atol=1e-5, rtol=0)  # identity at init
    fusion.train()
    loss, info = fusion.forward(batch)
    assert {"alignment_loss", "pose_loss", "aligned_shift"} <= set(info) and "action_loss" not in info
    assert loss.item() == pytest.approx(info["alignment_loss"] + info["pose_loss"], rel=1e-5)
    before = _snapshot(fusion)
    loss.backward()
    AdamWConfig(lr=1e-2, weight_decay=0.0).build(fusion.get_optim_params()).step()
    assert _changed_groups(fusion, before) == {"fusion"}
    assert any(
        not torch.equal(p, before[f"fusion.regressor.{n}"])
        for n, p in fusion.fusion.regressor.named_parameters()
    )

    fusion.save_pretrained(tmp_path / "s2")
    loaded = LpafPolicy.from_pretrained(tmp_path / "s2")
    fusion.eval()
    loaded.eval()
    torch.testing.assert_close(loaded.predict_action_chunk(batch), fusion.predict_action_chunk(batch))
    with torch.inference_mode():  # how lerobot-eval's rollout calls select_action: the refinement still runs
        torch.testing.assert_close(loaded.predict_action_chunk(batch), fusion.predict_action_chunk(batch))

    cfg = loaded.config
    cfg.training_stage, cfg.fusion_pose_weight = "joint", 0.5
    joint = LpafPolicy.from_pretrained(tmp_path / "s2", config=cfg)
    joint.train()
    loss, info = joint.forward(batch)
    expected = info["action_loss"] + info["alignment_loss"] + 0.5 * info["pose_loss"]
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_rectify_stage2_on_a_recording_with_fixed_and_per_episode_cameras(poses_root):
    """A dataset recorded with a fixed-pose and a per-episode --aux-camera trains: the roles know which stream
    changes pose per episode, the curriculum places it at its range's farthest azimuth, the preprocessed batch
    carries episode_index to forward, and the rectify fusion caches that stream's alignment per episode."""
    from conftest import REPO_ID
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    high, orbit = "observation.images.global_high", "observation.images.global_orbit"
    meta = LeRobotDatasetMetadata(REPO_ID, root=poses_root)
    policy = make_policy(  # one_pass: both auxiliary streams from step 0
        meta,
        "fusion",
        pretrained_path="unused",
        fusion_type="rectify",
        reference_pair_prob=0.0,
        curriculum="one_pass",
    )
    roles = policy.roles
    assert roles.auxiliary == (high, orbit) and roles.per_episode == (orbit,)
    assert roles.auxiliary_angles == (30.0, -90.0)  # the orbit's range -90..90: 90 deg from the reference
    assert policy.curriculum.groups == [(high,), (orbit,)]
    assert "pose per episode" in roles.describe()

    batch = processed_batch(policy.config, meta, poses_root, batch_size=12)
    assert batch["episode_index"].shape == (12,)  # lerobot's preprocessor passes it on
    policy.train()
    loss, info = policy.forward(batch)
    assert torch.isfinite(loss) and info["alignment_loss"] >= 0 and info["pose_loss"] >= 0
    before = _snapshot(policy)
    loss.backward()
    AdamWConfig(lr=1e-2, weight_decay=0.0).build(policy.get_optim_params()).step()
    assert _changed_groups(policy, before) == {"fusion"}

    cached = set(policy.fusion._targets)
    episodes = set(batch["episode_index"].tolist())
    per_episode = {k for k in cached if isinstance(k, tuple)}
    assert per_episode and all(k[0] == orbit and k[1] in episodes for k in per_episode), cached
    assert cached - per_episode == {high}


def test_action_state_skip_adds_the_state_to_every_action(mv_meta, mv_root, tmp_path):
    from lerobot_lpaf.policy import LpafPolicy

    plain = make_policy(mv_meta, "action")
    skip = make_policy(mv_meta, "action", action_state_skip=True)
    assert plain.state_skip is None and skip.state_skip is not None
    skip.load_state_dict(plain.state_dict(), strict=False)  # same head: the skip is the only difference
    batch = processed_batch(skip.config, mv_meta, mv_root, batch_size=4)
    skip.eval()
    plain.eval()
    with torch.no_grad():
        fused = plain.fusion(plain.encode_views(batch[plain.roles.reference], batch))
        diff = skip.decode_actions(fused, batch) - plain.decode_actions(fused, batch)  # (B, T, A)
    state = batch["observation.state"][:, : diff.shape[-1]]
    assert torch.allclose(diff, state.unsqueeze(1).expand_as(diff), atol=1e-6)  # identity at the start

    skip.train()
    loss, _ = skip.forward(batch)
    loss.backward()
    assert skip.state_skip.weight.grad is not None and skip._module_group("state_skip.weight") == "policy"
    skip.save_pretrained(tmp_path / "ckpt")
    loaded = LpafPolicy.from_pretrained(tmp_path / "ckpt")
    assert loaded.config.action_state_skip and torch.equal(loaded.state_skip.weight, skip.state_skip.weight)


def test_action_state_skip_needs_a_state(tiny_config):
    cfg = tiny_config(action_state_skip=True)
    cfg.input_features = {k: f for k, f in cfg.input_features.items() if k != "observation.state"}
    with pytest.raises(ValueError, match="action_state_skip"):
        cfg.validate_features()


def test_rectify_regressor_steps_train_the_regressor_alone_then_the_fusion(mv_meta, mv_root, monkeypatch):
    """fusion_regressor_steps=2: stage fusion's first two steps run no encoder, give every sample an auxiliary
    stream's image (the curriculum at its end) or the reference, and change only the corner regressor; the third
    step is a normal fusion step (alignment + corner loss) whose curriculum starts at its first view group."""
    policy = make_policy(
        mv_meta,
        "fusion",
        pretrained_path="unused",
        fusion_type="rectify",
        fusion_regressor_steps=2,
        curriculum="progressive",
        curriculum_steps_per_view=100,
    )
    policy.train()
    _perturb_fusion(policy)
    batch = processed_batch(policy.config, mv_meta, mv_root, batch_size=16)
    optimizer = AdamWConfig(lr=1e-2, weight_decay=0.0).build(policy.get_optim_params())
    encode = policy.encode_views
    calls = []
    monkeypatch.setattr(policy, "encode_views", lambda *a, **k: calls.append(1) or encode(*a, **k))
    seen = []
    select = policy.multiview.select
    monkeypatch.setattr(
        policy.multiview, "select", lambda b, step, g: seen.append(step) or select(b, step, g)
    )
    for step in range(3):
        before = _snapshot(policy)
        loss, info = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        policy.update()
        changed = {n for n, p in policy.named_parameters() if not torch.equal(p.detach(), before[n])}
        if step < 2:
            assert info.get("regressor_only") == 1.0 and "alignment_loss" not in info and not calls
            assert changed and all(n.startswith("fusion.regressor.") for n in changed), changed
        else:
            assert "alignment_loss" in info and "regressor_only" not in info and calls
            assert any(n.startswith("fusion.mlp.") for n in changed)
    all_views = policy.multiview.candidate_keys(seen[0])
    assert len(all_views) == len(policy.roles.global_keys)  # every stream during the regressor's steps
    assert seen[2] == 0  # the curriculum counts the steps after them


@pytest.mark.parametrize(
    "overrides", [{"fusion_regressor_steps": -1}, {"fusion_type": "mlp", "fusion_regressor_steps": 5}]
)
def test_regressor_steps_need_rectify_and_a_count(overrides):
    from lerobot_lpaf.policy.configuration_lpaf import LpafConfig

    with pytest.raises(ValueError, match="fusion_regressor_steps"):
        LpafConfig(**{"fusion_type": "rectify", **overrides})

"""``lpaf_adapter``'s one-camera mode (``single_camera``) and the global camera's augmentation
(``global_view_augment``, ``photometric_augment``), the code ``lpaf`` uses, on a tiny ACT trained here: stage 2
with the rectify fusion on an lpaf-record recording with no auxiliary camera (``--aux-azimuths=``), its
checkpoint reloaded and predicting; the same stage without the mode stops with a message naming the option; the
augmentation changes ACT's reference image and never its wrist image."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from conftest import IMAGE_SIZE, REPO_ID
from lerobot.configs import PreTrainedConfig
from test_adapter import (
    FAST_RECTIFY,
    REF,
    WRIST,
    _inference_only,
    act_config,
    processors,
    run_steps,
    train_tiny_base,
    training_batch,
    wrap,
)

from lerobot_lpaf.adapter import LpafAdapterPolicy
from lerobot_lpaf.policy import augmentation


@pytest.fixture(scope="module")
def no_aux_root(tmp_path_factory) -> Path:
    """A tiny buttons3d recording with the reference and wrist cameras only (lpaf-record --aux-azimuths=)."""
    from lerobot_lpaf.tools.record.cli import record

    root = tmp_path_factory.mktemp("datasets") / "no_aux"
    record(
        [
            "--task=buttons3d",
            f"--repo-id={REPO_ID}",
            f"--root={root}",
            "--num-episodes=2",
            f"--image-size={IMAGE_SIZE}",
            "--aux-azimuths=",
            "--max-steps=6",
            "--keep-failed",
        ]
    )
    return root


@pytest.fixture(scope="module")
def no_aux_meta(no_aux_root):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    return LeRobotDatasetMetadata(REPO_ID, root=no_aux_root)


@pytest.fixture(scope="module")
def no_aux_base(no_aux_root, no_aux_meta, tmp_path_factory) -> Path:
    """A tiny ACT on the recording's reference and wrist cameras (the base the adapter wraps)."""
    assert {REF, WRIST} <= set(no_aux_meta.camera_keys) and len(no_aux_meta.camera_keys) == 2
    out = tmp_path_factory.mktemp("bases") / "act"
    return train_tiny_base(act_config(no_aux_meta), no_aux_meta, no_aux_root, out, steps=1)


def test_single_camera_stage2_trains_without_auxiliary_cameras_and_predicts(
    no_aux_base, no_aux_meta, no_aux_root, tmp_path
):
    policy = wrap(no_aux_base, no_aux_meta, single_camera=True, **FAST_RECTIFY)
    assert policy.roles.auxiliary == () and policy.multiview.single_camera
    pre, post = processors(policy, no_aux_meta)
    before = {k: v.clone() for k, v in policy.state_dict().items() if k.startswith("fusion.regressor.")}
    infos = run_steps(policy, pre, no_aux_meta, no_aux_root, steps=2, batch_size=8)
    assert {"alignment_loss", "pose_loss", "aligned_shift"} <= set(infos[-1])
    assert all(i["reference_share"] < 1.0 for i in infos)  # synthetic views were drawn
    assert max(i["aligned_shift"] for i in infos) > 0  # their exact corners are off the identity
    after = policy.state_dict()
    assert any(not torch.equal(v, after[k]) for k, v in before.items())  # the regressor learned

    ckpt = tmp_path / "s2"
    for obj in (policy, pre, post):
        obj.save_pretrained(ckpt)
    loaded = LpafAdapterPolicy.from_pretrained(ckpt)
    assert loaded.config.single_camera and loaded.config.fusion_type == "rectify"
    batch = _inference_only(pre(training_batch(loaded.config, no_aux_meta, no_aux_root)))
    actions = loaded.predict_action_chunk(batch)
    assert actions.shape[:2] == (4, loaded.base.config.chunk_size) and torch.isfinite(actions).all()

    # Stage 3 keeps the mode from the checkpoint's config.json and trains on ACT's loss.
    cfg3 = PreTrainedConfig.from_pretrained(ckpt, cli_overrides=["--training_stage=joint"])
    stage3 = LpafAdapterPolicy.from_pretrained(ckpt, config=cfg3, dataset_meta=no_aux_meta)
    assert stage3.config.single_camera
    infos = run_steps(stage3, pre, no_aux_meta, no_aux_root, steps=1, lr=1e-3)
    assert {"l1_loss", "base_loss", "pose_loss"} <= set(infos[0])


def test_stage2_without_auxiliary_camera_names_the_single_camera_option(no_aux_base, no_aux_meta):
    with pytest.raises(ValueError, match=r"no auxiliary camera is known.*--policy\.single_camera=true"):
        wrap(no_aux_base, no_aux_meta, **FAST_RECTIFY)


@pytest.mark.parametrize("fusion", ["none", "rectify"])
def test_augmentation_changes_the_reference_image_never_the_wrist(
    fusion, request, no_aux_base, no_aux_meta, no_aux_root, tmp_path, monkeypatch
):
    """Stage joint with the augmentation: the act_reference_aug control (fusion none, reference pairs only, on
    the multi-view data) and rectify in one-camera mode (on the recording without auxiliary cameras). Every image
    ACT's backbone encodes for the wrist camera is the batch's own, while the reference images it encodes are
    changed; with the augmentation off, its code does not run."""
    if fusion == "none":
        meta, root = request.getfixturevalue("mv_meta"), request.getfixturevalue("mv_root")
        base = train_tiny_base(act_config(meta), meta, root, tmp_path / "base", steps=1)
        extra = {}
    else:
        meta, root, base = no_aux_meta, no_aux_root, no_aux_base
        extra = {"single_camera": True, **FAST_RECTIFY}
    settings = {"training_stage": "joint", "fusion_type": fusion, "reference_pair_prob": 1.0, **extra}
    policy = wrap(base, meta, global_view_augment=1.0, photometric_augment=1.0, **settings)
    pre, _ = processors(policy, meta)
    batch = pre(training_batch(policy.config, meta, root, batch_size=8))
    seen: list[torch.Tensor] = []  # the backbone's inputs, one call per camera: reference, then wrist

    def spy(module, args):
        seen.append(args[0].detach().clone())

    handle = policy.base.model.backbone.register_forward_pre_hook(spy)
    policy.train()
    loss, info = policy.forward(batch)
    handle.remove()
    assert torch.isfinite(loss) and info["global_view_augment_share"] == 1.0
    reference, wrist = seen[-2:]  # the base's own forward (rectify's earlier calls stop before the encoder)
    assert torch.equal(wrist, batch[WRIST])
    assert not torch.equal(reference, batch[REF])
    assert (reference - batch[REF]).abs().mean() > 0.05

    def forbidden(*args, **kwargs):
        raise AssertionError("augmentation ran")

    off = wrap(base, meta, **settings)
    monkeypatch.setattr(augmentation, "random_view", forbidden)
    monkeypatch.setattr(augmentation, "photometric_jitter", forbidden)
    off.train()
    assert torch.isfinite(off.forward(batch)[0])


def test_diffusion_single_camera_gives_a_sample_one_view_for_its_observation_steps(
    no_aux_meta, no_aux_root, tmp_path
):
    """Diffusion Policy reads 2 observation steps per sample ((b s) encoder rows): a synthetic view, and its exact
    corners, is the same for both steps of a sample (one camera pose), and stage 2 trains on them."""
    pytest.importorskip("diffusers")
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from test_adapter import TINY_DIFFUSION, _features

    from lerobot_lpaf.multiview.transform import view_generator
    from lerobot_lpaf.policy import homography as hg

    cfg = DiffusionConfig(device="cpu", push_to_hub=False, **TINY_DIFFUSION)
    feats = _features(no_aux_meta)
    cfg.input_features = {k: feats[k] for k in (REF, WRIST, "observation.state")}
    cfg.output_features = {"action": feats["action"]}
    base_dir = train_tiny_base(cfg, no_aux_meta, no_aux_root, tmp_path / "base", steps=1)
    policy = wrap(base_dir, no_aux_meta, single_camera=True, single_camera_jitter=0.0, **FAST_RECTIFY)
    pre, _ = processors(policy, no_aux_meta)
    batch = pre(training_batch(policy.config, no_aux_meta, no_aux_root, batch_size=8))  # (B, 2, C, H, W)
    sel = policy.multiview.select(batch, 0, view_generator(0, "fusion", 0))
    inputs, corners = policy._single_camera_views(sel, torch.Generator().manual_seed(0))
    assert inputs.shape == batch[REF].shape and corners.shape == (16, 4, 2)
    per_sample = corners.reshape(8, 2, 4, 2)
    assert torch.equal(per_sample[:, 0], per_sample[:, 1])
    synthetic = sel.view_index != 0
    assert 0 < int(synthetic.sum()) < 8
    identity = hg.canonical().expand(int((~synthetic).sum()), 2, 4, 2)
    assert torch.equal(per_sample[~synthetic], identity) and torch.equal(
        inputs[~synthetic], batch[REF][~synthetic]
    )
    infos = run_steps(policy, pre, no_aux_meta, no_aux_root, steps=1, batch_size=8)
    assert {"alignment_loss", "pose_loss"} <= set(infos[0])

"""The ``lpaf_adapter`` policy on tiny bases built and trained here, offline, on the CPU: ACT (ResNet-18 from
scratch; the warp and the default rectify fusions) and Diffusion Policy (rectify) end to end (wrap, identity at
init, stage 2, save, reload without the base path, stage 3, select_action, reset); the hooks' row bookkeeping
(features and, for rectify, input images) for the VLM towers' layouts; the clear errors for the bases that cannot
be built offline (SmolVLA, pi0, pi0.5) and for unsupported ones; a base whose camera is named otherwise than the
dataset's, through LeRobot's ``rename_map`` and the real lerobot-train / lerobot-eval."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from conftest import REPO_ID
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig
from lerobot.utils.feature_utils import dataset_to_policy_features
from safetensors.torch import load_file
from test_hub import fake_hub  # noqa: F401, F811  (fixture: intercepted Hub uploads)

from lerobot_lpaf.adapter import SUPPORTED_BASE_TYPES, LpafAdapterConfig, LpafAdapterPolicy
from lerobot_lpaf.adapter.vision_sites import FusionHook, VisionSite
from lerobot_lpaf.policy import homography as hg

ROOT = Path(__file__).resolve().parents[1]
REF, WRIST, STATE = "observation.images.global", "observation.images.wrist", "observation.state"
TOP = "observation.images.top"  # the renamed base's camera
AUX = [f"observation.images.global_{s}" for s in ("p45", "m45", "p90", "m90")]
TINY_ACT = {
    "pretrained_backbone_weights": None,
    "dim_model": 32,
    "n_heads": 2,
    "dim_feedforward": 64,
    "n_encoder_layers": 1,
    "n_decoder_layers": 1,
    "chunk_size": 4,
    "n_action_steps": 2,
    "use_vae": False,
}
TINY_DIFFUSION = {
    "pretrained_backbone_weights": None,
    "n_obs_steps": 2,
    "horizon": 8,
    "n_action_steps": 4,
    "down_dims": (16, 32),
    "kernel_size": 3,
    "n_groups": 4,
    "diffusion_step_embed_dim": 16,
    "num_train_timesteps": 10,
    "num_inference_steps": 2,
    "noise_scheduler_type": "DDIM",
    "crop_shape": None,
    "spatial_softmax_num_keypoints": 8,
    "use_separate_rgb_encoder_per_camera": False,  # one encoder for all cameras: (b s n) interleaved rows
}
# Small rectify settings (2 alignment starts, 3 refinement and 2 tracking steps): fast on the CPU.
FAST_RECTIFY = {"fusion_align_starts": 2, "fusion_refine_iters": 3, "fusion_track_iters": 2}
_DATASETS: dict = {}  # (root, delta timestamps) -> LeRobotDataset, opened once per test session


def _features(meta) -> dict[str, PolicyFeature]:
    return dataset_to_policy_features(meta.features)


def train_tiny_base(cfg, meta, root: Path, out: Path, steps: int = 2, rename: dict | None = None) -> Path:
    """Train a tiny in-tree policy a few steps directly on the synthetic dataset and save it (weights, config,
    processors) like lerobot-train does: the base checkpoint an adapter wraps."""
    from lerobot.policies.factory import get_policy_class, make_pre_post_processors
    from lerobot.processor import rename_batch_keys, rename_stats

    torch.manual_seed(0)
    policy = get_policy_class(cfg.type)(cfg)
    stats = rename_stats(meta.stats, rename or {})
    pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    for step in range(steps):
        loss, _ = policy.forward(pre(rename_batch_keys(training_batch(cfg, meta, root, seed=step), rename)))
        opt.zero_grad()
        loss.backward()
        opt.step()
    for obj in (policy, pre, post):
        obj.save_pretrained(out)
    return out


def training_batch(cfg, meta, root: Path, batch_size: int = 4, seed: int = 0) -> dict:
    """One raw collated batch with the delta timestamps ``cfg`` asks for (observation history, action chunk)."""
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    deltas = resolve_delta_timestamps(cfg, meta)
    key = (str(root), json.dumps(deltas, sort_keys=True))
    if key not in _DATASETS:
        _DATASETS[key] = LeRobotDataset(REPO_ID, root=root, delta_timestamps=deltas)
    ds = _DATASETS[key]
    loader = torch.utils.data.DataLoader(
        ds, batch_size=batch_size, shuffle=True, generator=torch.Generator().manual_seed(seed)
    )
    return next(iter(loader))


def act_config(meta, images=(REF, WRIST), rename: dict | None = None, **overrides):
    """A tiny ACT config on the dataset's features (renamed by ``rename``) for the cameras ``images``."""
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.processor import rename_keys

    cfg = ACTConfig(device="cpu", push_to_hub=False, **{**TINY_ACT, **overrides})
    feats = rename_keys(_features(meta), rename or {})
    cfg.input_features = {k: feats[k] for k in (*images, STATE)}
    cfg.output_features = {"action": feats["action"]}
    return cfg


def wrap(base_dir: Path, meta, rename: dict | None = None, **overrides) -> LpafAdapterPolicy:
    """The adapter as lerobot-train's make_policy builds it on the first run (dataset features, renamed)."""
    from lerobot.policies.factory import make_policy

    cfg = LpafAdapterConfig(base_policy_path=str(base_dir), device="cpu", push_to_hub=False, **overrides)
    return make_policy(cfg, ds_meta=meta, rename_map=rename)


def processors(policy: LpafAdapterPolicy, meta, rename: dict | None = None):
    """The adapter's processors as lerobot-train makes them (from its pretrained path, with its overrides)."""
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.processor import rename_stats

    cfg = policy.config
    stats = rename_stats(meta.stats, rename or {})
    return make_pre_post_processors(
        cfg,
        pretrained_path=cfg.pretrained_path,
        preprocessor_overrides={
            "device_processor": {"device": "cpu"},
            "normalizer_processor": {
                "features": {**cfg.input_features, **cfg.output_features},
                "norm_map": cfg.normalization_mapping,
                "stats": stats,
            },
            "rename_observations_processor": {"rename_map": rename or {}},
        },
        postprocessor_overrides={
            "unnormalizer_processor": {
                "features": cfg.output_features,
                "norm_map": cfg.normalization_mapping,
                "stats": stats,
            }
        },
    )


def run_steps(
    policy: LpafAdapterPolicy, pre, meta, root: Path, steps: int, lr: float = 1e-2, batch_size: int = 4
) -> list[dict]:
    """A few optimizer steps the way lerobot-train does them (get_optim_params, forward, update)."""
    from lerobot.processor import rename_batch_keys

    policy.train()
    opt = torch.optim.AdamW(policy.get_optim_params(), lr=lr)
    infos = []
    rename = pre.steps[0].rename_map
    for step in range(steps):
        batch = pre(
            rename_batch_keys(training_batch(policy.config, meta, root, batch_size, seed=step), rename)
        )
        loss, info = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        policy.update()
        infos.append(info)
    return infos


def _inference_only(batch: dict) -> dict:
    return {k: v for k, v in batch.items() if k not in AUX}


def _changed(before: dict, after: dict) -> set[str]:
    return {k for k in before if not torch.equal(before[k], after[k])}


def _state(policy) -> dict:
    return {k: v.detach().clone() for k, v in policy.state_dict().items()}


def _spy_rectify(policy) -> list:
    """Record the corners argument of every rectification the pre-hook asks for (None: the prediction)."""
    calls, rectify = [], policy.hook.rectify

    def spy(images, corners):
        calls.append(corners)
        return rectify(images, corners)

    policy.hook.rectify = spy
    return calls


# ---------------------------------------------------------------------------------------------------------
# ACT and Diffusion Policy end to end
# ---------------------------------------------------------------------------------------------------------
def test_act_base_end_to_end(mv_root, mv_meta, tmp_path):
    from lerobot.policies.act.modeling_act import ACTPolicy

    base_dir = train_tiny_base(act_config(mv_meta), mv_meta, mv_root, tmp_path / "base", steps=1)
    policy = wrap(base_dir, mv_meta, curriculum_steps_per_view=1, fusion_type="warp")
    assert policy.hook.pre_handle is None  # only rectify rewrites the encoder's input
    assert (
        policy.roles.reference == REF
        and policy.roles.wrist == (WRIST,)
        and policy.roles.auxiliary == tuple(AUX)
    )
    assert policy.site.token_shape == (4, 512, (2, 2))  # layer4 of a ResNet-18 at 48x48: 2x2 x 512
    pre, post = processors(policy, mv_meta)
    batch = pre(training_batch(policy.config, mv_meta, mv_root))
    norm = next(s for s in pre.steps if type(s).__name__ == "NormalizerProcessorStep")
    for key in AUX:  # the auxiliary streams are normalised with the reference's statistics
        torch.testing.assert_close(norm.stats[key]["mean"], norm.stats[REF]["mean"])

    # The fusion starts as the identity: the same actions as the base, also on another view under REF.
    base = ACTPolicy.from_pretrained(base_dir)
    inference = _inference_only(batch)
    torch.testing.assert_close(policy.predict_action_chunk(inference), base.predict_action_chunk(inference))
    moved = dict(inference, **{REF: batch[AUX[2]]})
    torch.testing.assert_close(policy.predict_action_chunk(moved), base.predict_action_chunk(moved))

    # Stage 2 trains the fusion only, on the alignment loss (+ the warp turn predictor's).
    before = _state(policy)
    infos = run_steps(policy, pre, mv_meta, mv_root, steps=2, batch_size=8)
    assert {"alignment_loss", "pose_loss"} <= set(infos[0]) and "base_loss" not in infos[0]
    assert [i["active_views"] for i in infos] == [3.0, 5.0]  # +-45, then +-90 (one step per view group)
    changed = _changed(before, _state(policy))
    assert changed and {k.split(".")[0] for k in changed} == {"fusion", "curriculum_position"}
    policy.eval()
    assert not torch.allclose(policy.predict_action_chunk(moved), base.predict_action_chunk(moved))

    # A self-contained checkpoint: it loads with the base checkpoint gone.
    ckpt = tmp_path / "s2"
    for obj in (policy, pre, post):
        obj.save_pretrained(ckpt)
    saved = json.loads((ckpt / "config.json").read_text())
    assert saved["type"] == "lpaf_adapter" and saved["base_config"]["type"] == "act"
    assert set(saved["input_features"]) == {REF, WRIST, STATE} and set(saved["auxiliary_features"]) == set(
        AUX
    )
    shutil.rmtree(base_dir)
    loaded = LpafAdapterPolicy.from_pretrained(ckpt)
    torch.testing.assert_close(loaded.predict_action_chunk(moved), policy.predict_action_chunk(moved))

    # Stage 3: fusion + base on ACT's own loss with the auxiliary views substituted; ACT's own param groups.
    cfg3 = PreTrainedConfig.from_pretrained(ckpt, cli_overrides=["--training_stage=joint"])
    stage3 = LpafAdapterPolicy.from_pretrained(ckpt, config=cfg3)
    groups = stage3.get_optim_params()
    assert len(groups) == 3 and groups[2]["lr"] == stage3.base.config.optimizer_lr_backbone
    before = _state(stage3)
    infos = run_steps(stage3, pre, mv_meta, mv_root, steps=1, lr=1e-3)
    assert "l1_loss" in infos[0] and "base_loss" in infos[0]
    changed = {k.split(".")[0] for k in _changed(before, _state(stage3))}
    assert {"fusion", "base"} <= changed
    stage3.eval()
    stage3.reset()
    assert stage3.select_action(inference).shape == (4, 2)


def test_act_rectify_end_to_end(mv_root, mv_meta, tmp_path):
    """rectify (the default): the reference image ACT's backbone receives is rectified by a pre-hook, at the
    aligned corners in stage 2 (+ corner loss), at the refined prediction in stage 3 and at inference (tracked
    until reset)."""
    from lerobot.policies.act.modeling_act import ACTPolicy

    base_dir = train_tiny_base(act_config(mv_meta), mv_meta, mv_root, tmp_path / "base", steps=1)
    policy = wrap(base_dir, mv_meta, curriculum_steps_per_view=1, **FAST_RECTIFY)
    assert policy.config.fusion_type == "rectify" and policy.hook.pre_handle is not None
    pre, post = processors(policy, mv_meta)
    batch = pre(training_batch(policy.config, mv_meta, mv_root))
    # The pre-hook sees what the backbone receives: the reference image in ACT's normalisation.
    torch.testing.assert_close(policy.encoder_images(batch), batch[REF])

    # Given corners, the backbone reads the image rectified at them.
    turned = hg.turned_canonical(torch.full((4,), 0.5))
    fmap = policy.base.model.backbone(hg.warp_images(batch[REF], turned))["feature_map"]
    torch.testing.assert_close(policy.encoder_tokens(batch, corners=turned), fmap.flatten(2).transpose(1, 2))

    # The identity at init: the same actions as the base, also on another view under REF.
    base = ACTPolicy.from_pretrained(base_dir)
    moved = dict(_inference_only(batch), **{REF: batch[AUX[2]]})
    torch.testing.assert_close(policy.predict_action_chunk(moved), base.predict_action_chunk(moved))

    # Stage 2: the fusion only (regressor and template included), alignment + corner loss, teacher forcing.
    before, calls = _state(policy), _spy_rectify(policy)
    infos = run_steps(policy, pre, mv_meta, mv_root, steps=2, batch_size=8)
    assert {"alignment_loss", "pose_loss", "aligned_shift"} <= set(infos[0]) and "base_loss" not in infos[0]
    assert max(i["aligned_shift"] for i in infos) > 0  # auxiliary views were aligned away from the identity
    assert calls and all(c is not None and c.shape == (8, 4, 2) for c in calls)
    changed = _changed(before, _state(policy))
    assert {k.split(".")[0] for k in changed} == {"fusion", "curriculum_position"}
    assert {"fusion.template", "fusion.template_count"} <= changed
    assert any(k.startswith("fusion.regressor.") for k in changed)
    assert float(policy.fusion.template_count) == 16  # the reference rows of 2 steps x 8

    # Inference: the refined prediction, tracked between calls (also in lerobot-eval's inference mode).
    policy.eval()
    policy.reset()
    first = policy.predict_action_chunk(moved)
    assert calls[-1] is None and policy.fusion._tracked.shape == (4, 4, 2)
    assert not torch.allclose(first, base.predict_action_chunk(moved))
    policy.reset()
    assert policy.fusion._tracked is None
    with torch.inference_mode():
        torch.testing.assert_close(policy.predict_action_chunk(moved), first)

    # Save / reload (the template is in the checkpoint): the same predictions.
    ckpt = tmp_path / "s2"
    for obj in (policy, pre, post):
        obj.save_pretrained(ckpt)
    loaded = LpafAdapterPolicy.from_pretrained(ckpt)
    assert loaded.config.fusion_type == "rectify" and loaded.config.fusion_refine_iters == 3
    policy.reset()
    torch.testing.assert_close(loaded.predict_action_chunk(moved), policy.predict_action_chunk(moved))

    # Stage 3: the base's loss through the predicted rectification, + the corner loss.
    cfg3 = PreTrainedConfig.from_pretrained(ckpt, cli_overrides=["--training_stage=joint"])
    stage3 = LpafAdapterPolicy.from_pretrained(ckpt, config=cfg3)
    before, calls = _state(stage3), _spy_rectify(stage3)
    infos = run_steps(stage3, pre, mv_meta, mv_root, steps=1, lr=1e-3)
    assert {"l1_loss", "base_loss", "pose_loss"} <= set(infos[0])
    assert calls == [None]  # one rectification, at the prediction
    changed = _changed(before, _state(stage3))
    assert {"fusion", "base"} <= {k.split(".")[0] for k in changed}
    assert any(k.startswith("fusion.regressor.") for k in changed)
    stage3.eval()
    stage3.reset()
    assert stage3.select_action(_inference_only(batch)).shape == (4, 2)


def test_act_rectify_regressor_learns_from_jittered_encoder_images(mv_root, mv_meta, tmp_path):
    """fusion_rectify_jitter for the adapter, as for lpaf: in stage 2 the corner regressor reads the base's
    encoder-input images (and their synthetic views) photometrically jittered, mapped to [0, 1] by a black and
    a white frame sent through the base's preprocessing (for ACT: the processor's own normalisation); 0 leaves
    them as they are."""
    base_dir = train_tiny_base(act_config(mv_meta), mv_meta, mv_root, tmp_path / "base", steps=1)
    seen: list[torch.Tensor] = []
    for strength in (0.0, 1.0):
        policy = wrap(base_dir, mv_meta, fusion_rectify_jitter=strength, **FAST_RECTIFY)
        pre, _ = processors(policy, mv_meta)
        batch = pre(training_batch(policy.config, mv_meta, mv_root))
        regress = policy.fusion.regress
        policy.fusion.regress = lambda images, regress=regress: (
            seen.append(images.detach().clone()) or regress(images)
        )
        policy.train()
        policy.forward(batch)
    plain, jittered = seen
    assert plain.shape == jittered.shape and not torch.allclose(plain, jittered, atol=1e-3)

    # The probe's map is the normaliser's: ACT's backbone reads the processor's images unchanged.
    black, scale, taken = policy._encoder_unit_probes[tuple(batch[REF].shape[1:])]  # (1, 3, H, W) each
    expected = policy.augment.stream_range(REF)  # from the dataset statistics, (3, 1, 1)
    assert bool(taken.all())  # no padding: every pixel comes from the image
    torch.testing.assert_close(black[0], expected.offset.expand_as(black[0]), atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(scale[0], expected.scale.expand_as(scale[0]), atol=1e-3, rtol=1e-3)


def test_act_rectify_regressor_steps_train_the_regressor_alone_then_the_fusion(mv_root, mv_meta, tmp_path):
    """fusion_regressor_steps=2 for the adapter, as for lpaf: stage 2's first two steps run no encoder pass,
    draw from every stream and change only the corner regressor (and the template); the third is a normal
    fusion step whose curriculum starts at its first view group."""
    base_dir = train_tiny_base(act_config(mv_meta), mv_meta, mv_root, tmp_path / "base", steps=1)
    policy = wrap(base_dir, mv_meta, fusion_regressor_steps=2, curriculum_steps_per_view=100, **FAST_RECTIFY)
    pre, _ = processors(policy, mv_meta)
    encode, calls, seen = policy.encoder_tokens, [], []
    policy.encoder_tokens = lambda *a, **k: calls.append(1) or encode(*a, **k)
    select = policy.multiview.select
    policy.multiview.select = lambda b, step, g: seen.append(step) or select(b, step, g)
    before = _state(policy)
    infos = run_steps(policy, pre, mv_meta, mv_root, steps=2, batch_size=8)
    assert all(i.get("regressor_only") == 1.0 and "alignment_loss" not in i for i in infos) and not calls
    changed = _changed(before, _state(policy))
    assert any(k.startswith("fusion.regressor.") for k in changed)
    assert not any(k.startswith("base.") for k in changed)
    after = _state(policy)
    for k in (k for k in changed if k.startswith("fusion.mlp.")):  # only AdamW's decay (wd 0.01, lr 1e-2)
        torch.testing.assert_close(after[k], before[k] * (1 - 1e-2 * 1e-2) ** 2)
    assert len(policy.multiview.candidate_keys(seen[0])) == len(policy.roles.global_keys)
    (info,) = run_steps(policy, pre, mv_meta, mv_root, steps=1, batch_size=8)
    assert "alignment_loss" in info and "regressor_only" not in info and calls
    assert seen[2] == 0  # the curriculum counts the steps after them


def test_diffusion_base_end_to_end(mv_root, mv_meta, tmp_path):
    """Diffusion Policy, one encoder for all cameras ((b s n) rows) and a crop: the default rectify fusion
    rectifies the reference rows of the encoder's input, before its crop."""
    pytest.importorskip("diffusers")
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    cfg = DiffusionConfig(device="cpu", push_to_hub=False, **{**TINY_DIFFUSION, "crop_shape": (40, 40)})
    feats = _features(mv_meta)
    cfg.input_features = {k: feats[k] for k in (REF, WRIST, STATE)}
    cfg.output_features = {"action": feats["action"]}
    base_dir = train_tiny_base(cfg, mv_meta, mv_root, tmp_path / "base", steps=1)
    policy = wrap(base_dir, mv_meta, **FAST_RECTIFY)
    assert policy.site.layout == "interleaved" and policy.site.token_shape[2] == (2, 2)
    assert policy.site.input_module is policy.base.diffusion.rgb_encoder
    pre, _ = processors(policy, mv_meta)
    batch = pre(training_batch(policy.config, mv_meta, mv_root))  # images (B, 2 obs steps, C, H, W)
    # The encoder's input rows of the reference camera: (b s), the full 48x48 image before the crop.
    torch.testing.assert_close(policy.encoder_images(batch), batch[REF].flatten(0, 1))
    base = DiffusionPolicy.from_pretrained(base_dir)
    noise = torch.randn(4, cfg.horizon, 2)
    inference = _inference_only(batch)
    torch.testing.assert_close(
        policy.predict_action_chunk(inference, noise=noise), base.predict_action_chunk(inference, noise=noise)
    )
    before = _state(policy)
    infos = run_steps(policy, pre, mv_meta, mv_root, steps=2)
    assert {"alignment_loss", "pose_loss"} <= set(infos[0])
    assert {k.split(".")[0] for k in _changed(before, _state(policy))} == {"fusion", "curriculum_position"}
    assert float(policy.fusion.template_count) == 16  # 2 steps x 4 samples x 2 observation steps

    policy.save_pretrained(tmp_path / "s2")
    cfg3 = PreTrainedConfig.from_pretrained(tmp_path / "s2", cli_overrides=["--training_stage=joint"])
    stage3 = LpafAdapterPolicy.from_pretrained(tmp_path / "s2", config=cfg3)
    before = _state(stage3)
    run_steps(stage3, pre, mv_meta, mv_root, steps=1, lr=1e-3)
    assert {"fusion", "base"} <= {k.split(".")[0] for k in _changed(before, _state(stage3))}
    stage3.eval()
    stage3.reset()
    single = {k: v[:, -1] if k.startswith("observation.") else v for k, v in inference.items()}
    assert stage3.select_action(single).shape == (4, 2)
    assert stage3.fusion._tracked.shape == (8, 4, 2)  # the (b s) reference rows of the observation queue
    stage3.reset()
    assert stage3.fusion._tracked is None


# ---------------------------------------------------------------------------------------------------------
# The hook's rows, for every layout (the VLM towers' included, with a stand-in tower)
# ---------------------------------------------------------------------------------------------------------
class _Tower(torch.nn.Module):
    """Stands in for a SigLIP tower: an output whose ``last_hidden_state`` is (R, N, D)."""

    def forward(self, pixel_values):  # (R, N, D) -> namespace(last_hidden_state=(R, N, D))
        return SimpleNamespace(last_hidden_state=pixel_values * 1.0)


@pytest.mark.parametrize(
    ("layout", "calls", "expected"),
    [
        ("camera_major", [3, 3, 3], [3, 4, 5]),  # one call per camera (ACT, SmolVLA, pi0 training)
        ("camera_major", [9], [3, 4, 5]),  # cameras concatenated (pi0 / pi0.5 inference)
        ("interleaved", [9], [1, 4, 7]),  # (b s n) rows of Diffusion Policy's shared encoder
    ],
)
def test_hook_fuses_only_the_reference_rows(layout, calls, expected):
    tower = _Tower()
    site = VisionSite(tower, ("cam0", "ref", "cam2"), layout, "tokens", (4, 2, (2, 2)))
    hook = FusionHook(site, "ref", lambda tokens: tokens + 100.0)
    rows = torch.arange(sum(calls), dtype=torch.float32)[:, None, None].expand(-1, 4, 2)
    hook.start("fuse", batch_size=3)
    outs = [tower(chunk).last_hidden_state for chunk in rows.split(calls)]
    fused = torch.cat(outs)[:, 0, 0]
    assert [i for i, v in enumerate(fused.tolist()) if v >= 100] == expected
    hook.start("capture", batch_size=3)
    from lerobot_lpaf.adapter.vision_sites import EncoderReached

    with pytest.raises(EncoderReached):
        for chunk in rows.split(calls):
            tower(chunk)
    assert torch.cat(hook.captured)[:, 0, 0].tolist() == [float(i) for i in expected]
    hook.stop()
    assert torch.equal(tower(rows).last_hidden_state, rows)  # off: the base runs as it is


class _ImageTower(torch.nn.Module):
    """Stands in for a SigLIP tower on images: (R, 3, H, W) ``pixel_values`` -> (R, H*W, 3) tokens."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def forward(self, pixel_values, patch_attention_mask=None):
        self.calls += 1
        return SimpleNamespace(last_hidden_state=pixel_values.flatten(2).transpose(1, 2))


@pytest.mark.parametrize(
    "by_keyword", [True, False]
)  # SmolVLA passes pixel_values=, transformers' PaliGemma may not
@pytest.mark.parametrize(
    ("layout", "calls", "expected"),
    [
        ("camera_major", [3, 3, 3], [3, 4, 5]),  # one call per camera (ACT, SmolVLA, pi0 training)
        ("camera_major", [9], [3, 4, 5]),  # cameras concatenated (pi0 / pi0.5 inference)
        ("interleaved", [9], [1, 4, 7]),  # (b s n) rows of Diffusion Policy's shared encoder
    ],
)
def test_pre_hook_rectifies_only_the_reference_rows_of_the_images(layout, calls, expected, by_keyword):
    tower = _ImageTower()
    site = VisionSite(
        tower, ("cam0", "ref", "cam2"), layout, "tokens", (4, 3, (2, 2)), images_kwarg="pixel_values"
    )
    # A stand-in rectification that adds each row's "corner" value: which rows, in which order.
    hook = FusionHook(
        site, "ref", lambda t: t, rectify=lambda images, corners: images + 100.0 * corners[:, :1, :1, None]
    )
    rows = torch.arange(sum(calls), dtype=torch.float32)[:, None, None, None].expand(-1, 3, 2, 2)

    def run(chunk):
        return tower(pixel_values=chunk) if by_keyword else tower(chunk)

    corners = torch.tensor([1.0, 2.0, 3.0])[:, None, None].expand(3, 4, 2)
    hook.start("fuse", batch_size=3, corners=corners, keep_images=True)
    out = torch.cat([run(chunk).last_hidden_state for chunk in rows.split(calls)])[:, 0, 0]
    assert [int(v) // 100 for v in out.tolist()] == [
        1 + expected.index(i) if i in expected else 0 for i in range(sum(calls))
    ]
    assert torch.cat(hook.images)[:, 0, 0, 0].tolist() == [float(i) for i in expected]  # un-rectified

    hook.start("images", batch_size=3)  # stops before the encoder runs on the reference rows
    tower.calls = 0
    from lerobot_lpaf.adapter.vision_sites import EncoderReached

    with pytest.raises(EncoderReached):
        for chunk in rows.split(calls):
            run(chunk)
    assert tower.calls == (1 if len(calls) == 3 else 0)  # camera 0's call only
    assert torch.cat(hook.images)[:, 0, 0, 0].tolist() == [float(i) for i in expected]
    hook.stop()
    assert torch.equal(run(rows).last_hidden_state, rows.flatten(2).transpose(1, 2))  # off: as it is


def test_rectify_says_where_it_cannot_be_applied():
    """A pre-hooked module called without (R, 3, H, W) images, and pi0.5's MEM video path (the tower's forward
    is never called, so no fusion type could work there)."""
    from lerobot_lpaf.adapter.vision_sites import paligemma_site

    tower = _ImageTower()
    site = VisionSite(tower, ("ref",), "camera_major", "tokens", (4, 3, (2, 2)), images_kwarg="pixel_values")
    hook = FusionHook(site, "ref", lambda t: t, rectify=lambda images, corners: images)
    hook.start("fuse", batch_size=2)
    with pytest.raises(RuntimeError, match=r"rectification cannot be applied here.*\['mlp', .*'warp'\]"):
        tower(pixel_values=torch.zeros(2, 1, 4, 4))  # one channel
    hook.stop()
    mem = SimpleNamespace(
        config=SimpleNamespace(type="pi05", image_features={REF: None}, use_visual_memory=True)
    )
    with pytest.raises(ValueError, match="use_visual_memory=True: its MEM video path .* no fusion type"):
        paligemma_site(mem, REF, (3, 224, 224))


# ---------------------------------------------------------------------------------------------------------
# Bases that cannot be built offline, and unsupported ones
# ---------------------------------------------------------------------------------------------------------
def _save_config_only(cfg, out: Path, meta) -> Path:
    feats = _features(meta)
    cfg.input_features = {k: feats[k] for k in (REF, STATE)}
    cfg.output_features = {"action": feats["action"]}
    out.mkdir(parents=True)
    cfg._save_pretrained(out)
    return out


@pytest.mark.parametrize("base_type", ["smolvla", "pi0", "pi05"])
def test_vlm_bases_say_what_cannot_be_done_offline(base_type, mv_meta, tmp_path, monkeypatch):
    """SmolVLA's constructor downloads its VLM's config and processor; pi0 / pi0.5 exist only at 3.3B parameters
    and load a Hub tokenizer; all three need transformers. Here (offline, and without transformers unless it is
    installed) the adapter says so instead of failing somewhere inside the base."""
    from lerobot.policies.factory import make_policy_config

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    base_dir = _save_config_only(make_policy_config(base_type, device="cpu"), tmp_path / "base", mv_meta)
    cfg = LpafAdapterConfig(base_policy_path=str(base_dir), device="cpu")
    feats = _features(mv_meta)
    cfg.input_features = {k: v for k, v in feats.items() if k != "action"}
    cfg.output_features = {"action": feats["action"]}
    if base_type == "smolvla":
        expected = r"AutoConfig.from_pretrained and AutoProcessor.from_pretrained.*offline"
    else:
        expected = r"3.3B parameters, there is no tiny pi0.*tokenizer .*from the Hugging Face Hub"
    with pytest.raises(RuntimeError, match=rf"cannot build its '{base_type}' base policy here: .*{expected}"):
        LpafAdapterPolicy(cfg)


def test_unsupported_base_and_missing_base_path(mv_meta, tmp_path):
    from lerobot.policies.factory import make_policy_config

    base_dir = _save_config_only(make_policy_config("vqbet", device="cpu"), tmp_path / "vqbet", mv_meta)
    supported = str(list(SUPPORTED_BASE_TYPES)).replace("[", r"\[").replace("]", r"\]")
    with pytest.raises(
        ValueError, match=rf"cannot adapt a 'vqbet' policy: .*supports the base policy types {supported}"
    ):
        LpafAdapterConfig(base_policy_path=str(base_dir), device="cpu").base_policy_config()
    with pytest.raises(ValueError, match="pass --policy.base_policy_path="):
        LpafAdapterConfig(device="cpu").observation_delta_indices  # noqa: B018  (what lerobot-train asks first)
    placeholder = json.loads((ROOT / "configs/buttons3d/adapter_stage2_fusion.json").read_text())
    cfg = LpafAdapterConfig(base_policy_path=placeholder["policy"]["base_policy_path"], device="cpu")
    assert cfg.pretrained_path is None
    with pytest.raises(ValueError, match="pass --policy.base_policy_path="):
        cfg.action_delta_indices  # noqa: B018


def test_act_without_images_has_no_encoder_to_hook(mv_meta, tmp_path):
    from lerobot.policies.act.configuration_act import ACTConfig

    act = ACTConfig(device="cpu", pretrained_backbone_weights=None)
    act.input_features = {
        STATE: _features(mv_meta)[STATE],
        "observation.environment_state": PolicyFeature(FeatureType.ENV, (4,)),
    }
    act.output_features = {"action": _features(mv_meta)["action"]}
    (tmp_path / "b").mkdir()
    act._save_pretrained(tmp_path / "b")
    with pytest.raises(ValueError, match="no image input .* no vision encoder"):
        LpafAdapterPolicy(LpafAdapterConfig(base_policy_path=str(tmp_path / "b"), device="cpu"))


# ---------------------------------------------------------------------------------------------------------
# A base with other camera names: LeRobot's rename_map, through lerobot-train and lerobot-eval
# ---------------------------------------------------------------------------------------------------------
RENAME = {REF: TOP}


def test_renamed_base_camera_needs_the_rename_map(mv_root, mv_meta, tmp_path):
    base_dir = train_tiny_base(
        act_config(mv_meta, images=(TOP,), rename=RENAME), mv_meta, mv_root, tmp_path / "b", 0, RENAME
    )
    with pytest.raises(ValueError, match=r"the dataset has no \['observation.images.top'\].*--rename_map="):
        wrap(base_dir, mv_meta)
    policy = wrap(base_dir, mv_meta, rename=RENAME)
    assert policy.roles.reference == TOP and policy.roles.auxiliary == tuple(AUX)
    assert policy.roles.reference_angle == 0.0 and policy.config.auxiliary_view_angles == [
        45.0,
        -45.0,
        90.0,
        -90.0,
    ]
    pre, _ = processors(policy, mv_meta, RENAME)
    infos = run_steps(policy, pre, mv_meta, mv_root, steps=1)
    assert infos[0]["alignment_loss"] >= 0


@pytest.mark.slow
def test_adapter_stage_configs_with_rename_map_through_lerobot_train_and_eval(
    mv_root,
    mv_meta,
    tmp_path,
    monkeypatch,
    fake_hub,  # noqa: F811  (the fixture imported from test_hub)
):
    """configs/buttons3d/adapter_stage{2,3}_*.json chained by lerobot-train (in this process) on a base whose
    camera is observation.images.top, stage 3 pushed to the (intercepted) Hub, then lerobot-eval of the Hub id
    from an offline HF cache on pusht3d with the base checkpoint gone, all with --rename_map."""
    import huggingface_hub.constants
    from test_hub import _populate_hf_cache

    pytest.importorskip("mujoco")
    from lerobot.scripts.lerobot_eval import eval_main
    from lerobot.scripts.lerobot_train import train
    from lerobot.utils.import_utils import register_third_party_plugins

    base_dir = train_tiny_base(
        act_config(mv_meta, images=(TOP, WRIST), rename=RENAME), mv_meta, mv_root, tmp_path / "b", 0, RENAME
    )
    rename = f"--rename_map={json.dumps(RENAME)}"
    common = [
        f"--dataset.repo_id={REPO_ID}",
        f"--dataset.root={mv_root}",
        "--batch_size=4",
        "--num_workers=0",
        "--log_freq=1",
        "--policy.device=cpu",
        "--steps=1",
        "--save_freq=1",
        rename,
    ]
    register_third_party_plugins()
    configs = ROOT / "configs" / "buttons3d"
    argv = [
        "lerobot-train",
        f"--config_path={configs / 'adapter_stage2_fusion.json'}",
        f"--policy.base_policy_path={base_dir}",
        "--policy.curriculum_steps_per_view=1",
        f"--output_dir={tmp_path / 's2'}",
        *common,
    ]
    monkeypatch.setattr(sys, "argv", argv)
    train()
    s2 = tmp_path / "s2" / "checkpoints" / "last" / "pretrained_model"
    assert load_file(str(s2 / "model.safetensors"))["curriculum_position"].tolist() == [1, 1]
    assert json.loads((s2 / "config.json").read_text())["reference_image_key"] == TOP

    argv = [
        "lerobot-train",
        f"--config_path={configs / 'adapter_stage3_joint.json'}",
        f"--policy.path={s2}",
        f"--output_dir={tmp_path / 's3'}",
        "--policy.push_to_hub=true",
        "--policy.repo_id=lpaf-test/tiny-adapter",
        *common,
    ]
    monkeypatch.setattr(sys, "argv", argv)
    train()
    s3 = tmp_path / "s3" / "checkpoints" / "last" / "pretrained_model"
    w2, w3 = load_file(str(s2 / "model.safetensors")), load_file(str(s3 / "model.safetensors"))
    assert {k.split(".")[0] for k in w2 if not torch.equal(w2[k], w3[k])} >= {"fusion", "base"}

    uploaded = {name: data for commit in fake_hub["commits"] for name, data in commit["files"].items()}
    assert {"config.json", "model.safetensors", "policy_preprocessor.json", "README.md"} <= set(uploaded)
    _populate_hf_cache(tmp_path / "hub", "lpaf-test/tiny-adapter", uploaded)
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path / "hub"))
    shutil.rmtree(base_dir)  # lerobot-eval needs the adapter checkpoint only
    argv = [
        "lerobot-eval",
        "--policy.path=lpaf-test/tiny-adapter",
        "--env.type=pusht3d",
        "--env.image_size=48",
        "--env.episode_length=4",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--policy.device=cpu",
        rename,
        f"--output_dir={tmp_path / 'eval'}",
    ]
    monkeypatch.setattr(sys, "argv", argv)
    eval_main()
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert "pc_success" in json.dumps(info)


def test_delta_indices_are_the_bases(mv_meta, tmp_path):
    cfg = act_config(mv_meta)
    base_dir = tmp_path / "b"
    base_dir.mkdir()
    cfg._save_pretrained(base_dir)
    adapter = LpafAdapterConfig(base_policy_path=str(base_dir), device="cpu")
    assert adapter.action_delta_indices == list(range(TINY_ACT["chunk_size"]))
    assert adapter.observation_delta_indices is None and adapter.pretrained_path == base_dir


def test_act_reference_config_reads_only_the_reference_and_wrist_cameras():
    """configs/buttons3d/act_reference.json (the ACT base of the adapter's buttons3d runs) names its inputs, so
    that ACT is not built on every camera stream of the multiview dataset."""
    import draccus
    from lerobot.policies.act.configuration_act import ACTConfig

    block = json.loads((ROOT / "configs/buttons3d/act_reference.json").read_text())["policy"]
    assert block.pop("type") == "act"
    cfg = draccus.decode(ACTConfig, block)
    assert list(cfg.input_features) == [REF, WRIST, STATE] and cfg.pretrained_backbone_weights is None

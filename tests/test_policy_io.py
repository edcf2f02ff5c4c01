"""Inference path, checkpoints, bad inputs, the pretrained (timm) encoder and lerobot's generic policy
contract (mirrors tests/policies/test_policies.py of the lerobot repository)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import IMAGE_SIZE, REPO_ID, TINY, make_config, make_policy, processed_batch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS

from lerobot_lpaf.policy import LpafPolicy, make_lpaf_pre_post_processors
from lerobot_lpaf.policy.processor_lpaf import hash_words

AUX_KEYS = [f"observation.images.global_{s}" for s in ("p45", "m45", "p90", "m90")]


def _inference_only(batch):
    return {k: v for k, v in batch.items() if k not in AUX_KEYS}


def test_save_load_gives_same_actions(mv_meta, mv_root, tmp_path):
    policy = make_policy(mv_meta).eval()
    batch = processed_batch(policy.config, mv_meta, mv_root)
    chunk = policy.predict_action_chunk(batch)
    assert chunk.shape == (4, TINY["chunk_size"], 2)
    policy.save_pretrained(tmp_path / "ckpt")
    loaded = LpafPolicy.from_pretrained(tmp_path / "ckpt")
    assert not loaded.training
    torch.testing.assert_close(loaded.predict_action_chunk(batch), chunk, rtol=0, atol=0)
    assert loaded.config.reference_image_key == "observation.images.global"
    assert loaded.config.auxiliary_view_angles == [45.0, -45.0, 90.0, -90.0]  # roles travel in config.json


def test_checkpoint_of_the_lerobot_06_plugin_loads(mv_meta, mv_root, tmp_path):
    """A checkpoint written before the 0.7 port (auxiliary streams inside ``input_features``, no
    ``auxiliary_features`` field) loads, and its inference inputs are only what a simulator provides."""
    import json

    from lerobot.configs.policies import PreTrainedConfig

    policy = make_policy(mv_meta).eval()
    batch = processed_batch(policy.config, mv_meta, mv_root)
    policy.save_pretrained(tmp_path / "ckpt")
    cfg_file = tmp_path / "ckpt" / "config.json"
    saved = json.loads(cfg_file.read_text())
    assert set(saved["auxiliary_features"]) == set(saved["auxiliary_image_keys"]) != set()
    saved["input_features"].update(saved.pop("auxiliary_features"))  # the pre-0.7 layout
    cfg_file.write_text(json.dumps(saved))

    cfg = PreTrainedConfig.from_pretrained(tmp_path / "ckpt")  # what lerobot-eval validates
    assert not set(cfg.input_features) & set(cfg.auxiliary_image_keys)
    assert set(cfg.auxiliary_features) == set(cfg.auxiliary_image_keys)
    loaded = LpafPolicy.from_pretrained(tmp_path / "ckpt")
    torch.testing.assert_close(loaded.predict_action_chunk(batch), policy.predict_action_chunk(batch))


def test_stage2_normalizer_override_keeps_the_auxiliary_streams(mv_meta, mv_root, tmp_path):
    """lerobot-train, starting a stage from ``--policy.path``, replaces the saved normalizer's features by the
    policy's ``input_features``: the auxiliary streams must be among them while the policy trains (else they
    would reach the fusion unnormalised), and still be out of the saved config.json's ``input_features``."""
    import json

    from conftest import dataset_batch
    from lerobot.policies.factory import make_pre_post_processors

    policy = make_policy(mv_meta)
    aux = policy.config.auxiliary_image_keys
    assert aux and set(aux) <= set(policy.config.input_features)
    pre, post = make_lpaf_pre_post_processors(policy.config, dataset_stats=mv_meta.stats)
    policy.save_pretrained(tmp_path / "ckpt")
    pre.save_pretrained(tmp_path / "ckpt")
    post.save_pretrained(tmp_path / "ckpt")
    saved = json.loads((tmp_path / "ckpt" / "config.json").read_text())
    assert not set(saved["input_features"]) & set(aux) and set(saved["auxiliary_features"]) == set(aux)

    stage2 = make_policy(mv_meta, stage="fusion", pretrained_path=str(tmp_path / "ckpt"))
    pre2, _ = make_pre_post_processors(  # what lerobot-train does for a stage started from --policy.path
        policy_cfg=stage2.config,
        pretrained_path=str(tmp_path / "ckpt"),
        preprocessor_overrides={
            "device_processor": {"device": "cpu"},
            "normalizer_processor": {
                "features": {**stage2.config.input_features, **stage2.config.output_features},
                "norm_map": stage2.config.normalization_mapping,
                "stats": mv_meta.stats,
            },
            "rename_observations_processor": {"rename_map": {}},
        },
    )
    raw = dataset_batch(mv_root, TINY["chunk_size"], 4, 0)
    out = pre2(dict(raw))
    for key in aux:  # normalised like the reference stream (ImageNet-style mean/std of the stats)
        stats = mv_meta.stats[key]
        mean = torch.as_tensor(stats["mean"], dtype=torch.float32)
        std = torch.as_tensor(stats["std"], dtype=torch.float32)
        torch.testing.assert_close(out[key], (raw[key] - mean) / (std + 1e-8), rtol=1e-4, atol=1e-4)


def test_select_action_queue_and_reset(mv_meta, mv_root, monkeypatch):
    policy = make_policy(mv_meta).eval()  # chunk 4, n_action_steps 2
    batch = processed_batch(policy.config, mv_meta, mv_root)
    chunk = policy.predict_action_chunk(batch)
    calls = []
    original = policy.predict_action_chunk
    monkeypatch.setattr(policy, "predict_action_chunk", lambda b: calls.append(1) or original(b))
    first, second = policy.select_action(batch), policy.select_action(batch)
    assert len(calls) == 1
    torch.testing.assert_close(first, chunk[:, 0])
    torch.testing.assert_close(second, chunk[:, 1])
    policy.select_action(batch)
    assert len(calls) == 2  # queue ran empty after n_action_steps
    policy.reset()
    policy.select_action(batch)
    assert len(calls) == 3 and len(policy._action_queue) == 1


def test_inference_needs_only_reference_and_wrist(mv_meta, mv_root):
    policy = make_policy(mv_meta, "joint", pretrained_path="unused").eval()
    batch = processed_batch(policy.config, mv_meta, mv_root)
    full = policy.predict_action_chunk(batch)
    torch.testing.assert_close(policy.predict_action_chunk(_inference_only(batch)), full)
    # The global image under the reference key is what the policy looks at (from any viewpoint).
    moved = dict(batch, **{"observation.images.global": batch["observation.images.global_p90"]})
    assert not torch.allclose(policy.predict_action_chunk(moved), full)
    missing = {k: v for k, v in batch.items() if k != "observation.images.wrist"}
    with pytest.raises(KeyError, match=r"missing \['observation.images.wrist'\]"):
        policy.predict_action_chunk(missing)


def test_eval_style_observation_reaches_tokenizer_and_policy(mv_meta):
    """Mirror of lerobot-eval's rollout: env obs -> preprocess_observation -> obs['task'] -> preprocessor ->
    select_action -> postprocessor, with only the env's cameras (global + wrist)."""
    from lerobot.envs.utils import preprocess_observation

    policy = make_policy(mv_meta).eval()
    pre, post = make_lpaf_pre_post_processors(policy.config, dataset_stats=mv_meta.stats)
    rng = np.random.default_rng(0)
    env_obs = {
        "pixels": {
            cam: rng.integers(0, 255, (2, IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8)
            for cam in ("global", "wrist")
        },
        "agent_pos": rng.uniform(0, 1, (2, 2)).astype(np.float32),
    }
    obs = preprocess_observation(env_obs)
    obs["task"] = ["Press the red button", "push the block to the goal"]
    processed = pre(obs)
    expected = torch.tensor(
        [
            hash_words(t, policy.config.language_vocab_size, policy.config.language_max_tokens)[0]
            for t in obs["task"]
        ]
    )
    torch.testing.assert_close(processed[OBS_LANGUAGE_TOKENS], expected)
    assert processed[OBS_LANGUAGE_ATTENTION_MASK].sum(1).tolist() == [4, 6]
    action = post(policy.select_action(processed))
    assert action.shape == (2, 2) and torch.isfinite(action).all()
    # The task changes the action: the language token is used.
    other = pre(dict(preprocess_observation(env_obs), task=["press the blue button"] * 2))
    policy.reset()
    assert not torch.allclose(policy.predict_action_chunk(other), policy.predict_action_chunk(processed))


def test_saved_preprocessor_rebuilds_tokenizer(mv_meta, tmp_path):
    from lerobot.processor import PolicyProcessorPipeline

    cfg = make_config(mv_meta, language_max_tokens=5)
    pre, _ = make_lpaf_pre_post_processors(cfg, dataset_stats=mv_meta.stats)
    pre.save_pretrained(tmp_path)
    names = [
        type(s).__name__
        for s in PolicyProcessorPipeline.from_pretrained(
            tmp_path, config_filename="policy_preprocessor.json"
        ).steps
    ]
    assert "LpafTaskTokenizerStep" in names
    import json

    saved = json.loads((tmp_path / "policy_preprocessor.json").read_text())
    regs = [s.get("registry_name") for s in saved["steps"]]
    assert regs == [
        "rename_observations_processor",
        "to_batch_processor",
        "lpaf_task_tokenizer",
        "device_processor",
        "normalizer_processor",
    ]
    assert saved["steps"][2]["config"]["max_length"] == 5


# ---------------------------------------------------------------------------------------------------------
# Checkpoint and input errors
# ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("stage", ["fusion", "joint"])
def test_fusion_stages_need_a_checkpoint(mv_meta, stage):
    with pytest.raises(
        ValueError,
        match=rf"stage '{stage}' .* pass --policy.path=<run>/checkpoints/last/"
        "pretrained_model",
    ):
        make_policy(mv_meta, stage)


def test_checkpoint_of_another_policy_type(tmp_path):
    from lerobot.policies.act.configuration_act import ACTConfig

    act = ACTConfig(device="cpu", pretrained_backbone_weights=None)
    act.input_features = {"observation.images.global": PolicyFeature(FeatureType.VISUAL, (3, 48, 48))}
    act.output_features = {"action": PolicyFeature(FeatureType.ACTION, (2,))}
    act._save_pretrained(tmp_path)
    with pytest.raises(ValueError, match="holds a 'act' policy checkpoint; LpafPolicy loads 'lpaf'"):
        LpafPolicy.from_pretrained(tmp_path)


def test_fusion_type_mismatch(mv_meta, tmp_path):
    stage2 = make_policy(mv_meta, "fusion", pretrained_path="unused", fusion_type="mlp")
    with torch.no_grad():
        stage2.fusion.fc2.weight.fill_(0.1)
    stage2.update()
    stage2.save_pretrained(tmp_path / "s2")
    cfg = LpafPolicy.from_pretrained(tmp_path / "s2").config
    cfg.fusion_type = "mixer"
    with pytest.raises(ValueError, match="trained with fusion_type='mlp' .* asks for fusion_type='mixer'"):
        LpafPolicy.from_pretrained(tmp_path / "s2", config=cfg)
    # A stage-1 checkpoint never trained its fusion: switching type there starts a fresh identity fusion.
    stage1 = make_policy(mv_meta, "action", fusion_type="mlp")
    stage1.save_pretrained(tmp_path / "s1")
    cfg1 = LpafPolicy.from_pretrained(tmp_path / "s1").config
    cfg1.fusion_type, cfg1.training_stage = "mixer", "fusion"
    switched = LpafPolicy.from_pretrained(tmp_path / "s1", config=cfg1)
    assert switched.config.fusion_type == "mixer" and int(switched.fusion_type_id) == 1
    torch.testing.assert_close(switched.head.out.weight, stage1.head.out.weight)


def test_validate_features_errors(mv_meta):
    cfg = make_config(mv_meta)
    cfg.input_features = {k: v for k, v in cfg.input_features.items() if v.type is not FeatureType.VISUAL}
    with pytest.raises(ValueError, match="needs at least one image feature"):
        LpafPolicy(cfg)
    with pytest.raises(
        ValueError,
        match=r"`reference_image_key` names image features the dataset does not have: "
        r"\['observation.images.top'\]",
    ):
        make_config(mv_meta, reference_image_key="observation.images.top").validate_features()
    with pytest.raises(
        ValueError, match=r"auxiliary camera keys \['observation.images.side'\] are not image"
    ):
        LpafPolicy(make_config(mv_meta, auxiliary_image_keys=["observation.images.side"]))
    cfg = make_config(mv_meta)
    cfg.input_features["observation.images.global_p45"] = PolicyFeature(FeatureType.VISUAL, (3, 24, 24))
    with pytest.raises(ValueError, match="global camera streams .* must have the same image size"):
        LpafPolicy(cfg, dataset_meta=mv_meta)
    with pytest.raises(ValueError, match="not divisible by vision_patch_size=7"):
        LpafPolicy(make_config(mv_meta, vision_patch_size=7, vision_stem="patch"))


# ---------------------------------------------------------------------------------------------------------
# Pretrained encoder (optional extra: timm)
# ---------------------------------------------------------------------------------------------------------
def test_pretrained_timm_encoder_from_local_file(mv_meta, tmp_path):
    timm = pytest.importorskip("timm")
    from safetensors.torch import save_file

    source = timm.create_model("vit_tiny_patch16_224", pretrained=False, num_classes=0, img_size=IMAGE_SIZE)
    weights = tmp_path / "vit_tiny.safetensors"
    save_file({k: v.contiguous() for k, v in source.state_dict().items()}, str(weights))
    policy = make_policy(mv_meta, vision_pretrained=str(weights), vision_timm_model="vit_tiny_patch16_224")
    torch.testing.assert_close(
        policy.vision.model.blocks[0].attn.qkv.weight, source.blocks[0].attn.qkv.weight
    )
    assert policy.vision.out_dim == 192 and policy.num_visual_tokens == 2 * (IMAGE_SIZE // 16) ** 2
    assert not any(p.requires_grad for p in policy.vision.parameters())  # frozen by default when pretrained
    assert all(p.requires_grad for p in policy.head.parameters())


def test_pretrained_weights_that_cannot_load_raise(mv_meta, tmp_path):
    pytest.importorskip("timm")
    with pytest.raises(FileNotFoundError, match="no such file or directory"):
        make_policy(
            mv_meta,
            vision_pretrained=str(tmp_path / "missing.safetensors"),
            vision_timm_model="vit_tiny_patch16_224",
        )
    with pytest.raises(ValueError, match="set vision_timm_model"):
        (tmp_path / "w.pth").write_bytes(b"")
        make_policy(mv_meta, vision_pretrained=str(tmp_path / "w.pth"))
    with pytest.raises(RuntimeError, match="Could not load pretrained vision weights"):
        make_policy(mv_meta, vision_pretrained="vit_tiny_patch16_224.augreg_in21k")  # offline: not cached


# ---------------------------------------------------------------------------------------------------------
# lerobot's generic policy contract (tests/policies/test_policies.py)
# ---------------------------------------------------------------------------------------------------------
def test_get_policy_and_config_classes():
    import typing

    from lerobot.policies.factory import get_policy_class, make_policy_config

    policy_cls = get_policy_class("lpaf")
    cfg = make_policy_config("lpaf")
    assert policy_cls is LpafPolicy and policy_cls.name == "lpaf" and cfg.type == "lpaf"
    assert issubclass(cfg.__class__, typing.get_type_hints(policy_cls.__init__)["config"])


def _dummy_features():
    return {
        "observation.images.laptop": PolicyFeature(FeatureType.VISUAL, (3, 84, 84)),
        "observation.state": PolicyFeature(FeatureType.STATE, (6,)),
    }, {"action": PolicyFeature(FeatureType.ACTION, (6,))}


def test_policy_defaults_construct():
    from lerobot.policies.factory import make_policy_config

    cfg = make_policy_config("lpaf", device="cpu")
    cfg.input_features, cfg.output_features = _dummy_features()
    policy = LpafPolicy(cfg)
    assert policy.roles.reference == "observation.images.laptop" and policy.roles.auxiliary == ()
    # 84x84 is not a multiple of the default patch 8: the conv stem gives an 11x11 grid and the model runs.
    assert policy.token_counts == [121]
    batch = {"observation.images.laptop": torch.rand(2, 3, 84, 84), "observation.state": torch.rand(2, 6)}
    assert policy.predict_action_chunk(batch).shape == (2, cfg.chunk_size, 6)


def test_save_and_load_pretrained_parameters(tmp_path):
    from lerobot.policies.factory import make_policy_config

    cfg = make_policy_config("lpaf", device="cpu")
    cfg.input_features, cfg.output_features = _dummy_features()
    policy = LpafPolicy(cfg)
    policy.save_pretrained(tmp_path / "p")
    loaded = LpafPolicy.from_pretrained(tmp_path / "p", config=cfg)
    torch.testing.assert_close(list(policy.parameters()), list(loaded.parameters()), rtol=0, atol=0)


def test_policy_via_lerobot_factory_on_dataset_batch(mv_root):
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig
    from lerobot.datasets.factory import make_dataset
    from lerobot.policies.factory import make_policy as lerobot_make_policy
    from lerobot.policies.factory import make_policy_config, make_pre_post_processors
    from lerobot.policies.pretrained import PreTrainedPolicy

    train_cfg = TrainPipelineConfig(
        dataset=DatasetConfig(repo_id=REPO_ID, root=str(mv_root)),
        policy=make_policy_config("lpaf", **TINY),
    )
    train_cfg.validate()
    dataset = make_dataset(train_cfg)
    policy = lerobot_make_policy(train_cfg.policy, ds_meta=dataset.meta)
    assert isinstance(policy, PreTrainedPolicy) and policy.roles.wrist == ("observation.images.wrist",)
    preprocessor, _ = make_pre_post_processors(train_cfg.policy, dataset_stats=dataset.meta.stats)
    batch = next(iter(torch.utils.data.DataLoader(dataset, batch_size=2, shuffle=True)))
    raw = {k: v.clone() if isinstance(v, torch.Tensor) else v for k, v in batch.items()}
    policy.forward(batch)  # the raw collated batch works too (no language tokens = empty instruction)
    assert all(torch.equal(batch[k], raw[k]) for k in batch if isinstance(batch[k], torch.Tensor))
    loss, _ = policy.forward(preprocessor(batch))
    assert torch.isfinite(loss)
    policy.reset()
    with torch.inference_mode():
        action = policy.select_action(_inference_only(preprocessor(batch)))
    assert action.shape == (2, 2)
    assert Path(dataset.meta.root) == Path(mv_root)


def test_incomplete_checkpoint_is_refused_not_half_loaded(mv_meta, tmp_path):
    from safetensors.torch import load_file, save_file

    make_policy(mv_meta).save_pretrained(tmp_path / "ckpt")
    weights = tmp_path / "ckpt" / "model.safetensors"
    state = load_file(weights)
    del state["vision.blocks.0.attn.qkv.weight"]  # e.g. saved by an older layout of the encoder
    save_file(state, weights)
    with pytest.raises(
        RuntimeError, match=r"does not match this lpaf model: missing keys \['vision.blocks.0.attn"
    ):
        LpafPolicy.from_pretrained(tmp_path / "ckpt")

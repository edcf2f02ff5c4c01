"""Nothing lost, nothing silent: every way of getting the camera roles, checkpoints, image sizes, tasks or
config values wrong ends in a message that names what was expected, what was found and what to do."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import pytest
import torch
from conftest import REPO_ID, make_multiview_dataset, make_policy, processed_batch
from lerobot.configs import PreTrainedConfig
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

from lerobot_lpaf.paths import require_checkpoint_dir, require_dataset_root
from lerobot_lpaf.policy import LpafConfig, LpafPolicy

GLOBAL = "observation.images.global"
P45 = "observation.images.global_p45"
WRIST = "observation.images.wrist"
TWO_GLOBALS = {GLOBAL: 0.0, P45: 45.0}


@pytest.fixture(scope="module")
def plain_root(tmp_path_factory) -> Path:
    """A dataset with two global cameras and a wrist camera but no meta/lpaf_cameras.json."""
    root = tmp_path_factory.mktemp("plain") / "ds"
    make_multiview_dataset(root, n_episodes=2, n_frames=8, with_meta=False, global_keys=TWO_GLOBALS)
    return root


@pytest.fixture(scope="module")
def plain_meta(plain_root):
    return LeRobotDatasetMetadata(REPO_ID, root=plain_root)


def _stage(ckpt: Path, meta, *overrides: str) -> LpafPolicy:
    """Load ``ckpt`` for another stage the way lerobot-train does with --policy.path + --policy.* flags."""
    cfg = PreTrainedConfig.from_pretrained(str(ckpt), cli_overrides=list(overrides))
    cfg.pretrained_path = ckpt
    return LpafPolicy.from_pretrained(ckpt, config=cfg, dataset_meta=meta)


def _messages(caplog, level: int) -> str:
    """The lpaf log messages of ``level`` (LeRobot's own, e.g. about torchcodec, left out)."""
    return "\n".join(
        r.getMessage() for r in caplog.records if r.levelno == level and "lpaf" in r.getMessage()
    )


# --------------------------------------------------------------------------------------------------------------
# 1. Camera roles
# --------------------------------------------------------------------------------------------------------------
def test_stage1_logs_each_role_and_warns_about_guessed_wrist_cameras(plain_meta, mv_meta, caplog):
    with caplog.at_level(logging.INFO):
        make_policy(plain_meta)
    info, warning = _messages(caplog, logging.INFO), _messages(caplog, logging.WARNING)
    assert f"lpaf camera roles (no meta/lpaf_cameras.json under {plain_meta.root})" in info
    assert f"reference {GLOBAL} (0 deg)" in info and f"wrist/extra policy inputs ['{P45}', '{WRIST}']" in info
    assert f"['{P45}', '{WRIST}'] have no role in the dataset" in warning
    assert (
        f"""--policy.reference_image_key={GLOBAL} --policy.auxiliary_image_keys='["{P45}"]' """
        f"""--policy.wrist_image_keys='["{WRIST}"]'"""
    ) in warning
    assert "stage 1 builds and trains the model on them" in warning

    caplog.clear()
    with caplog.at_level(logging.INFO):
        make_policy(mv_meta)  # lpaf_cameras.json names every role: no warning, the roles and flags logged
    info = _messages(caplog, logging.INFO)
    assert not _messages(caplog, logging.WARNING)
    assert "meta/lpaf_cameras.json)" in info and f"{P45} (45 deg)" in info
    assert "change the camera roles at stage 1 (this run) with --policy.reference_image_key" in info


def test_following_the_stage2_messages_never_ends_in_a_torch_error(plain_meta, tmp_path):
    stage1 = make_policy(plain_meta)
    stage1.save_pretrained(tmp_path / "s1")
    ckpt = tmp_path / "s1"
    fix = (
        f"""run stage 1 with --policy.reference_image_key={GLOBAL} --policy.auxiliary_image_keys='["{P45}"]' """
        f"""--policy.wrist_image_keys='["{WRIST}"]'"""
    )
    with pytest.raises(ValueError, match="no auxiliary global camera is known") as err:
        _stage(ckpt, plain_meta, "--training_stage=fusion")
    assert fix in str(err.value) and "stage 1 builds and trains the model on them" in str(err.value)

    # The tempting shortcut, making the stage-1 wrist camera auxiliary at stage 2, says the same.
    with pytest.raises(ValueError, match="more than one role") as err:
        _stage(ckpt, plain_meta, "--training_stage=fusion", f'--auxiliary_image_keys=["{P45}"]')
    assert fix in str(err.value)

    # ... and forcing it with the wrist list too: our shape message with the file, not torch's size mismatch.
    with pytest.raises(ValueError, match="camera slots") as err:
        _stage(
            ckpt,
            plain_meta,
            "--training_stage=fusion",
            f'--auxiliary_image_keys=["{P45}"]',
            f'--wrist_image_keys=["{WRIST}"]',
        )
    assert str(ckpt / "model.safetensors") in str(err.value)
    assert "Keep the checkpoint's wrist_image_keys" in str(err.value) and "size mismatch" not in str(
        err.value
    )

    # Doing what the message says works: stage 1 with the roles, then stage 2 from its checkpoint.
    make_policy(plain_meta, auxiliary_image_keys=[P45], wrist_image_keys=[WRIST]).save_pretrained(
        tmp_path / "r1"
    )
    stage2 = _stage(tmp_path / "r1", plain_meta, "--training_stage=fusion")
    assert stage2.roles.auxiliary == (P45,) and stage2.roles.wrist == (WRIST,)
    loss, info = stage2.forward(processed_batch(stage2.config, plain_meta, plain_meta.root))
    assert torch.isfinite(loss) and "alignment_loss" in info


def test_auxiliary_cameras_can_be_named_at_stage2_when_stage1_gave_them_no_role(plain_meta, tmp_path):
    make_policy(plain_meta, wrist_image_keys=[WRIST]).save_pretrained(tmp_path / "s1")  # P45: no role
    with pytest.raises(ValueError, match=rf"""at this stage: --policy.auxiliary_image_keys='\["{P45}"\]'"""):
        _stage(tmp_path / "s1", plain_meta, "--training_stage=fusion")
    stage2 = _stage(
        tmp_path / "s1", plain_meta, "--training_stage=fusion", f'--auxiliary_image_keys=["{P45}"]'
    )
    assert stage2.roles.auxiliary == (P45,) and stage2.roles.auxiliary_angles == (None,)


def test_auxiliary_angle_count_message_says_how_to_fix(mv_meta, tmp_path):
    make_policy(mv_meta).save_pretrained(tmp_path / "s1")  # four auxiliary cameras with their angles
    with pytest.raises(ValueError, match=r"--policy.auxiliary_view_angles=null to take them"):
        LpafConfig(auxiliary_image_keys=[P45], auxiliary_view_angles=[45.0, 90.0], device="cpu")
    # The advice works through the CLI parser: null reads the angles from lpaf_cameras.json again.
    aux = f'--auxiliary_image_keys=["{P45}"]'
    stage2 = _stage(tmp_path / "s1", mv_meta, "--training_stage=fusion", aux, "--auxiliary_view_angles=null")
    assert stage2.roles.auxiliary_angles == (45.0,)
    # A stage 1 without auxiliary cameras saved angles=[]: naming auxiliary keys later must not trip on it.
    assert (
        LpafConfig(auxiliary_image_keys=[P45], auxiliary_view_angles=[], device="cpu").auxiliary_view_angles
        is None
    )


# --------------------------------------------------------------------------------------------------------------
# 2. Checkpoints, stages, inference inputs
# --------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("damage", ["truncate", "garbage"])
def test_corrupt_weights_name_the_file(mv_meta, tmp_path, damage):
    make_policy(mv_meta).save_pretrained(tmp_path / "ckpt")
    weights = tmp_path / "ckpt" / "model.safetensors"
    data = weights.read_bytes()
    weights.write_bytes(data[: len(data) // 2] if damage == "truncate" else b"\x08" + data[1:200])
    with pytest.raises(ValueError, match="truncated or corrupt") as err:
        LpafPolicy.from_pretrained(tmp_path / "ckpt")
    assert str(weights) in str(err.value)


def test_other_model_sizes_give_our_shape_message(mv_meta, tmp_path):
    make_policy(mv_meta).save_pretrained(tmp_path / "ckpt")
    with pytest.raises(ValueError, match="other model sizes") as err:
        _stage(tmp_path / "ckpt", mv_meta, "--dim_feedforward=48")
    assert str(tmp_path / "ckpt" / "model.safetensors") in str(err.value) and "dim_feedforward" in str(
        err.value
    )


def test_stage3_from_a_stage1_checkpoint_warns(mv_meta, tmp_path, caplog):
    make_policy(mv_meta).save_pretrained(tmp_path / "s1")
    with caplog.at_level(logging.WARNING):
        stage3 = _stage(tmp_path / "s1", mv_meta, "--training_stage=joint")
    assert "STAGE 2 SKIPPED?" in _messages(caplog, logging.WARNING)
    assert str(tmp_path / "s1" / "model.safetensors") in _messages(caplog, logging.WARNING)
    stage3.update()  # one optimizer step: the position now records stage 'joint'
    stage3.save_pretrained(tmp_path / "s3")
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        _stage(tmp_path / "s3", mv_meta, "--training_stage=joint")  # a stage-3 resume: quiet
        _stage(tmp_path / "s1", mv_meta, "--training_stage=fusion")
    assert "SKIPPED" not in _messages(caplog, logging.WARNING)


def test_inference_image_size_and_cameras_are_checked(mv_meta, mv_root):
    policy = make_policy(mv_meta).eval()
    batch = processed_batch(policy.config, mv_meta, mv_root)
    small = dict(batch, **{GLOBAL: batch[GLOBAL][..., :32, :32]})
    with pytest.raises(ValueError, match=r"is 32x32 .* trained on 48x48 images.*--env.image_size=48"):
        policy.predict_action_chunk(small)
    with pytest.raises(KeyError, match=r"missing \['observation.images.wrist'\].*--env.wrist_enabled"):
        policy.predict_action_chunk({k: v for k, v in batch.items() if k != WRIST})


def test_unknown_images_and_unseen_tasks_warn_once(mv_meta, mv_root, tmp_path, caplog):
    policy = make_policy(mv_meta).eval()
    assert policy.config.training_tasks == ["push the block to the goal", "press the red button"]
    policy.save_pretrained(tmp_path / "ckpt")
    policy = LpafPolicy.from_pretrained(tmp_path / "ckpt")  # the tasks travel in config.json
    batch = processed_batch(policy.config, mv_meta, mv_root)
    with caplog.at_level(logging.WARNING):
        policy.predict_action_chunk(dict(batch, task=["Press the RED button."] * 4))  # same words: quiet
    assert not _messages(caplog, logging.WARNING)
    odd = dict(batch, task=["Push the T-shaped block onto the target."] * 4)
    odd["observation.images.top"] = batch[GLOBAL]
    with caplog.at_level(logging.WARNING):
        policy.predict_action_chunk(odd)
        policy.predict_action_chunk(odd)
    warnings = _messages(caplog, logging.WARNING).split("\n")
    assert len(warnings) == 2, warnings
    assert "ignoring the image inputs ['observation.images.top']" in warnings[0]
    assert "'Push the T-shaped block onto the target.' is none of the 2 task(s)" in warnings[1]
    assert "--env.type" in warnings[1]


def test_training_scene_travels_in_the_config_and_another_env_scene_is_named(tmp_path, caplog):
    """Training records the dataset's scene (meta/lpaf_record.json) in config.json; loading the checkpoint says
    which it was; an env of the other scene gets a message with both scenes and the flag that matches."""
    from lerobot_lpaf.policy.modeling_lpaf import scene_mismatch_message

    root = tmp_path / "ds"
    make_multiview_dataset(root, n_episodes=1, n_frames=8)
    log = root / "meta" / "lpaf_record.json"
    log.write_text(json.dumps({"settings": {"landmark": True}}))
    policy = make_policy(LeRobotDatasetMetadata(REPO_ID, root=root))
    assert policy.config.training_landmark is True
    policy.save_pretrained(tmp_path / "s1")
    with caplog.at_level(logging.INFO):
        loaded = LpafPolicy.from_pretrained(tmp_path / "s1")
    assert loaded.config.training_landmark is True
    assert "lpaf: trained on the scene with the landmark" in _messages(caplog, logging.INFO)
    assert scene_mismatch_message(loaded.config, True, "s1") is None
    message = scene_mismatch_message(loaded.config, False, "s1")
    assert message is not None
    assert message.startswith(
        "s1 was trained on the scene with the landmark (--env.landmark=true, the default)"
    )
    assert "config.json), but the env shows the 4-fold-symmetric table without the landmark" in message
    assert "pass --env.landmark=true to evaluate it on the scene it was trained on" in message
    # A later stage on a dataset of the other scene (a log from before the flag: the symmetric table) has seen
    # both: not known, so nothing to warn about at evaluation.
    log.write_text(json.dumps({"settings": {}}))
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        stage2 = _stage(
            tmp_path / "s1", LeRobotDatasetMetadata(REPO_ID, root=root), "--training_stage=fusion"
        )
    assert stage2.config.training_landmark is None
    assert "training_landmark is set to None" in _messages(caplog, logging.WARNING)
    assert scene_mismatch_message(stage2.config, False, "s2") is None


# --------------------------------------------------------------------------------------------------------------
# 2b. Paths that do not exist (the tools and LpafPolicy.from_pretrained; see lerobot_lpaf/paths.py)
# --------------------------------------------------------------------------------------------------------------
def test_missing_local_paths_are_reported_as_missing(tmp_path):
    missing = "outputs/lpaf/buttons3d/stage1_action/checkpoints/last/pretrained_model"
    with pytest.raises(FileNotFoundError, match=f"--policy.path={missing}: no such directory"):
        LpafPolicy.from_pretrained(missing)
    with pytest.raises(FileNotFoundError, match="no such directory"):
        require_checkpoint_dir(tmp_path / "nope")
    require_checkpoint_dir("someone/lpaf_policy")  # a Hub id: left to the Hub
    with pytest.raises(
        FileNotFoundError, match=r"--dataset.root=.*nope: no LeRobotDataset there \(does not exist\)"
    ):
        require_dataset_root(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match=r"holds no meta/info.json"):
        require_dataset_root(tmp_path)


def test_tools_check_dataset_roots_before_loading(tmp_path):
    from lerobot_lpaf.tools.evaluate import heatmap, offline_error

    missing = tmp_path / "data" / "probe"
    args = [f"--dataset.root={missing}", f"--output-dir={tmp_path / 'out'}"]
    with pytest.raises(FileNotFoundError, match=f"--dataset.root={missing}: no LeRobotDataset there"):
        offline_error.main(["--policy.path=someone/policy", *args])
    with pytest.raises(SystemExit, match=f"lpaf-heatmap: error: --dataset.root={missing}: no LeRobotDataset"):
        heatmap.main(["--policy.path=someone/policy", *args])


# --------------------------------------------------------------------------------------------------------------
# 3. Config validation messages reach the user through lerobot's parser (draccus)
# --------------------------------------------------------------------------------------------------------------
def test_config_errors_are_logged_where_draccus_hides_them(caplog):
    import draccus
    from lerobot.configs.train import TrainPipelineConfig

    expected = "invalid lpaf policy config: `fusion_type` must be one of ['mlp', "
    with caplog.at_level(logging.ERROR), pytest.raises(draccus.utils.ParsingError):
        draccus.parse(
            TrainPipelineConfig,
            args=["--policy.type=lpaf", "--policy.fusion_type=foo", "--dataset.repo_id=a/b"],
        )
    assert expected in _messages(caplog, logging.ERROR)
    caplog.clear()
    stage1 = Path(__file__).resolve().parents[1] / "configs" / "buttons3d" / "stage1_action.json"
    with caplog.at_level(logging.ERROR), pytest.raises(draccus.utils.ParsingError):
        TrainPipelineConfig.from_pretrained(str(stage1), cli_args=["--policy.fusion_type=foo"])
    assert expected in _messages(caplog, logging.ERROR)

"""End-to-end runs through the real CLIs: lerobot-train with --policy.type=lpaf, the three stage configs of
configs/buttons3d chained with --config_path + --policy.path, --resume=true in the middle of stage 2, and
lerobot-eval on the PushT-3D env with only the env's cameras (global + wrist)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO_ID, TINY
from safetensors.torch import load_file

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
TINY_FLAGS = [f"--policy.{k}={v}" for k, v in TINY.items() if k not in ("device", "push_to_hub")]
RUN_FLAGS = [
    "--batch_size=4",
    "--num_workers=0",
    "--log_freq=1",
    "--policy.device=cpu",
    "--trackio.enable=false",
]


def _run(cmd: list[str], timeout: int = 240) -> str:
    env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{' '.join(cmd)} failed ({proc.returncode}):\n{out[-4000:]}"
    return out


def _position(ckpt: Path) -> list[int]:
    return load_file(str(ckpt / "model.safetensors"))["curriculum_position"].tolist()


@pytest.mark.parametrize("policy_type", ["lpaf", "lpaf_adapter"])
def test_help_documents_every_shared_fusion_field_for_both_policy_types(policy_type):
    """The fusion fields live once (FusionFields); --help shows each one's comment for lpaf and lpaf_adapter, and
    lpaf's lists its own fields too (one lerobot-train --help per policy type)."""
    import re
    from dataclasses import fields

    from lerobot_lpaf.policy.configuration_fusion import FusionFields

    out = _run([str(BIN / "lerobot-train"), f"--policy.type={policy_type}", "--help"], timeout=120)
    options = out[out.index("options:") :] if "options:" in out else out
    for f in fields(FusionFields):
        match = re.search(rf"^  --policy\.{f.name} \S+\n((?:\s{{20,}}\S.*\n)+)", options, re.M)
        assert match, f"--policy.{f.name} has no help text for {policy_type}"
        assert "(default:" in match.group(1), f.name
    # lpaf: the options its docs and configs name, its own fields and the fusion ones
    lpaf_flags = (
        "--policy.fusion_type",
        "--policy.training_stage",
        "--policy.curriculum",
        "--policy.alignment_loss",
        "--policy.reference_pair_prob",
        "--policy.vision_pretrained",
        "--policy.auxiliary_image_keys",
        "--policy.view_mixing",
        "--policy.freeze_policy",
        "--policy.global_view_augment",
        "--policy.global_view_augment_turn_deg",
        "--policy.photometric_augment",
        "--policy.single_camera",
        "--policy.single_camera_jitter",
        "--policy.action_head",
        "--policy.flow_steps",
    )
    for flag in lpaf_flags if policy_type == "lpaf" else ():
        assert flag in out, flag


def test_plain_policy_type_run(mv_root, tmp_path):
    out_dir = tmp_path / "plain"
    log = _run(
        [
            str(BIN / "lerobot-train"),
            "--policy.type=lpaf",
            f"--dataset.repo_id={REPO_ID}",
            f"--dataset.root={mv_root}",
            "--steps=3",
            "--save_freq=3",
            "--policy.push_to_hub=false",
            f"--output_dir={out_dir}",
            *TINY_FLAGS,
            *RUN_FLAGS,
        ]
    )
    assert "action_loss:" in log
    ckpt = out_dir / "checkpoints" / "last" / "pretrained_model"
    names = {p.name for p in ckpt.iterdir()}
    assert {
        "config.json",
        "model.safetensors",
        "train_config.json",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
    } <= names
    cfg = json.loads((ckpt / "config.json").read_text())
    assert cfg["type"] == "lpaf" and cfg["wrist_image_keys"] == ["observation.images.wrist"]
    assert _position(ckpt) == [0, 3]


def test_three_stage_configs_chain_resume_and_eval(mv_root, tmp_path):
    configs = ROOT / "configs" / "buttons3d"
    common = [f"--dataset.repo_id={REPO_ID}", f"--dataset.root={mv_root}", *RUN_FLAGS]
    train = str(BIN / "lerobot-train")

    s1 = tmp_path / "stage1"
    _run(
        [
            train,
            f"--config_path={configs / 'stage1_action.json'}",
            *common,
            *TINY_FLAGS,
            "--steps=3",
            "--save_freq=3",
            f"--output_dir={s1}",
        ]
    )
    s1_ckpt = s1 / "checkpoints" / "last" / "pretrained_model"

    # Stage 2 for 2 steps, then resumed to 4: the curriculum (+-90 added at step 3) must continue.
    s2 = tmp_path / "stage2"
    log = _run(
        [
            train,
            f"--config_path={configs / 'stage2_fusion.json'}",
            f"--policy.path={s1_ckpt}",
            *common,
            "--policy.curriculum_steps_per_view=3",
            "--steps=2",
            "--save_freq=2",
            f"--output_dir={s2}",
        ]
    )
    assert "alignment_loss:" in log and "action_loss:" not in log
    assert "num_learnable_params=" in log
    s2_cfg = json.loads((s2 / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text())
    assert s2_cfg["training_stage"] == "fusion" and s2_cfg["optimizer_lr"] == pytest.approx(1e-3)
    assert _position(s2 / "checkpoints" / "last" / "pretrained_model") == [1, 2]
    resumed = _run(
        [
            train,
            f"--config_path={s2 / 'checkpoints' / 'last' / 'pretrained_model' / 'train_config.json'}",
            "--resume=true",
            "--steps=4",
            "--save_freq=2",
            "--log_freq=1",
        ]
    )
    # lerobot logs "step:N" after the N-th update; that update's forward saw curriculum position N - 1.
    pattern = r" step:(\d+) .*?curriculum_step:([\d.]+) active_views:([\d.]+)"
    logged = {step: (pos, views) for step, pos, views in re.findall(pattern, resumed)}
    assert logged == {"3": ("2.000", "3.000"), "4": ("3.000", "5.000")}  # resumed at 2, +-90 joins at 3
    s2_ckpt = s2 / "checkpoints" / "last" / "pretrained_model"
    assert _position(s2_ckpt) == [1, 4]
    state = json.loads((s2 / "checkpoints" / "last" / "training_state" / "training_step.json").read_text())
    assert state["step"] == 4

    # Stage 1 weights outside the fusion are untouched by stage 2, which trains the stage-2 config's fusion
    # (rectify: the corner regressor and the per-token MLP) in place of stage 1's untrained one.
    w1, w2 = load_file(str(s1_ckpt / "model.safetensors")), load_file(str(s2_ckpt / "model.safetensors"))
    outside = [k for k in w1 if not k.startswith("fusion") and k != "curriculum_position"]
    assert outside and all((w1[k] == w2[k]).all() for k in outside)
    assert s2_cfg["fusion_type"] == "rectify" and any(k.startswith("fusion.regressor.") for k in w2)

    s3 = tmp_path / "stage3"
    log = _run(
        [
            train,
            f"--config_path={configs / 'stage3_joint.json'}",
            f"--policy.path={s2_ckpt}",
            *common,
            "--steps=2",
            "--save_freq=2",
            f"--output_dir={s3}",
        ]
    )
    assert "alignment_loss:" in log and "action_loss:" in log
    s3_ckpt = s3 / "checkpoints" / "last" / "pretrained_model"
    assert json.loads((s3_ckpt / "config.json").read_text())["training_stage"] == "joint"
    assert _position(s3_ckpt) == [2, 2]

    # lerobot-eval on the env: only the env's cameras, the task string reaches the tokenizer.
    pytest.importorskip("mujoco")
    log = _run(
        [
            str(BIN / "lerobot-eval"),
            f"--policy.path={s3_ckpt}",
            "--env.type=pusht3d",
            "--env.image_size=48",
            "--env.episode_length=4",
            "--eval.n_episodes=1",
            "--eval.batch_size=1",
            "--policy.device=cpu",
            f"--output_dir={tmp_path / 'eval'}",
        ]
    )
    assert "pc_success" in log and "no task in the transition" not in log

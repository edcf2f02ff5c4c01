"""The messages of tests/test_messages.py as a user meets them: through lerobot-train and lerobot-eval."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO_ID, TINY, make_multiview_dataset, make_policy
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs" / "buttons3d"
TINY_FLAGS = [f"--policy.{k}={v}" for k, v in TINY.items() if k not in ("device", "push_to_hub")]
RUN_FLAGS = ["--batch_size=4", "--num_workers=0", "--policy.device=cpu", "--trackio.enable=false"]


def _run(cmd: list[str], ok: bool = True, timeout: int = 180) -> str:
    """stdout + stderr of ``cmd`` run from the repository root; asserts its exit status is 0 iff ``ok``."""
    env = dict(os.environ, HF_HUB_OFFLINE="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)
    out = proc.stdout + proc.stderr
    assert (proc.returncode == 0) == ok, f"{' '.join(cmd)} exited {proc.returncode}:\n{out[-4000:]}"
    return out


def _train(config: str, root: Path, out: Path, *flags: str, ok: bool = True) -> str:
    cmd = [str(BIN / "lerobot-train"), f"--config_path={CONFIGS / config}", f"--dataset.repo_id={REPO_ID}"]
    cmd += [f"--dataset.root={root}", *RUN_FLAGS, "--steps=2", "--save_freq=2", f"--output_dir={out}", *flags]
    return _run(cmd, ok=ok)


def test_bad_config_value_is_printed_by_lerobot_train():
    for cmd in (
        ["--policy.type=lpaf", "--policy.fusion_type=foo", "--dataset.repo_id=a/b"],
        [f"--config_path={CONFIGS / 'stage1_action.json'}", "--policy.fusion_type=foo"],
    ):
        out = _run([str(BIN / "lerobot-train"), *cmd], ok=False, timeout=120)
        assert "`fusion_type` must be one of ['mlp', 'mixer'" in out, out[-2000:]


def test_stage_config_without_policy_path_says_which_flag_to_pass(tmp_path):
    """The stage-2/3 configs' placeholder path reaches the user through LeRobot's own Hub-id error."""
    for config, previous in (("stage2_fusion.json", "stage-1"), ("stage3_joint.json", "stage-2")):
        out = _train(config, tmp_path / "data", tmp_path / config, ok=False)
        assert f"MISSING: pass --policy.path=<{previous} run>/checkpoints/last/pretrained_model" in out, out[
            -2000:
        ]


@pytest.mark.slow
def test_stage2_message_gives_stage1_flags_that_work(tmp_path):
    """Two global cameras, no lpaf_cameras.json: stage 1 warns, stage 2 says which stage-1 flags to pass, and
    passing exactly those (copied from the message) makes stage 2 run."""
    root = tmp_path / "ds"
    make_multiview_dataset(
        root,
        n_episodes=2,
        n_frames=8,
        with_meta=False,
        global_keys={"observation.images.global": 0.0, "observation.images.global_p45": 45.0},
    )
    log = _train("stage1_action.json", root, tmp_path / "s1", *TINY_FLAGS)
    assert "lpaf camera roles (no meta/lpaf_cameras.json under" in log
    assert "have no role in the dataset" in log
    s1 = tmp_path / "s1" / "checkpoints" / "last" / "pretrained_model"
    err = _train("stage2_fusion.json", root, tmp_path / "s2", f"--policy.path={s1}", ok=False)
    found = re.search(
        r"run stage 1 with (--policy\.reference_image_key=\S+ --policy\.auxiliary_image_keys='[^']*' "
        r"--policy\.wrist_image_keys='[^']*')",
        err,
    )
    assert found, err[-3000:]
    flags = shlex.split(found.group(1))
    assert flags[1] == '--policy.auxiliary_image_keys=["observation.images.global_p45"]'
    _train("stage1_action.json", root, tmp_path / "r1", *TINY_FLAGS, *flags)
    r1 = tmp_path / "r1" / "checkpoints" / "last" / "pretrained_model"
    log = _train("stage2_fusion.json", root, tmp_path / "r2", f"--policy.path={r1}", "--log_freq=1")
    assert "alignment_loss:" in log


@pytest.mark.slow
def test_eval_on_another_image_size_or_env_says_so(mv_root, tmp_path):
    """lerobot-eval of a policy trained on 48x48 images: at --env.image_size=32 our message, not a tensor size
    error; in an env whose instruction the policy never saw, a warning."""
    pytest.importorskip("mujoco")
    from lerobot_lpaf.policy import make_lpaf_pre_post_processors

    meta = LeRobotDatasetMetadata(REPO_ID, root=mv_root)
    ckpt = tmp_path / "ckpt"
    policy = make_policy(meta)
    policy.save_pretrained(ckpt)
    for pipeline in make_lpaf_pre_post_processors(policy.config, dataset_stats=meta.stats):
        pipeline.save_pretrained(ckpt)
    cmd = [
        str(BIN / "lerobot-eval"),
        f"--policy.path={ckpt}",
        "--env.episode_length=2",
        "--eval.n_episodes=1",
    ]
    cmd += ["--eval.batch_size=1", "--policy.device=cpu", f"--output_dir={tmp_path / 'eval'}"]
    out = _run([*cmd, "--env.type=pusht3d", "--env.image_size=32"], ok=False)
    assert "is 32x32 (channels 3) but this policy was trained on 48x48 images" in out, out[-3000:]
    assert "--env.image_size=48" in out and "must match the size of tensor" not in out
    out = _run(
        [*cmd[:-1], f"--output_dir={tmp_path / 'eval2'}", "--env.type=buttons3d", "--env.image_size=48"]
    )
    assert "is none of the 2 task(s) this policy was trained on" in out and "pc_success" in out

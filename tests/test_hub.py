"""Hub round trip without a network: a real lerobot-train run with --policy.push_to_hub=true whose HfApi calls
are intercepted (what would be uploaded), then the download path from a populated offline HF cache."""

from __future__ import annotations

import fnmatch
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from conftest import REPO_ID, TINY, processed_batch

pytestmark = pytest.mark.slow
HUB_REPO = "lpaf-test/tiny-lpaf"


@pytest.fixture
def fake_hub(monkeypatch):
    """Intercept HfApi.create_repo / upload_folder and ModelCard.validate; return what was uploaded."""
    from huggingface_hub import HfApi, ModelCard

    record = {"repos": [], "commits": [], "validated": 0}

    def create_repo(self, repo_id, **kwargs):
        record["repos"].append(repo_id)
        return SimpleNamespace(repo_id=repo_id)

    def upload_folder(
        self,
        *,
        repo_id,
        folder_path,
        allow_patterns=None,
        ignore_patterns=None,
        commit_message=None,
        **kwargs,
    ):
        files = {}
        for path in Path(folder_path).rglob("*"):
            rel = path.relative_to(folder_path).as_posix()
            if path.is_file() and (
                allow_patterns is None or any(fnmatch.fnmatch(rel, p) for p in allow_patterns)
            ):
                files[rel] = path.read_bytes()
        record["commits"].append({"repo_id": repo_id, "message": commit_message, "files": files})
        return SimpleNamespace(repo_url=SimpleNamespace(url=f"https://huggingface.co/{repo_id}"))

    def validate(self, *args, **kwargs):
        record["validated"] += 1

    monkeypatch.setattr(HfApi, "create_repo", create_repo)
    monkeypatch.setattr(HfApi, "upload_folder", upload_folder)
    monkeypatch.setattr(ModelCard, "validate", validate)
    return record


def _populate_hf_cache(cache: Path, repo_id: str, files: dict[str, bytes]) -> None:
    """Write files in huggingface_hub's cache layout (models--org--name/{refs/main, snapshots/<sha>/...})."""
    commit = "0123456789abcdef0123456789abcdef01234567"
    repo_dir = cache / f"models--{repo_id.replace('/', '--')}"
    (repo_dir / "refs").mkdir(parents=True)
    (repo_dir / "refs" / "main").write_text(commit)
    for name, data in files.items():
        target = repo_dir / "snapshots" / commit / name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)


def test_push_to_hub_then_offline_download(mv_root, mv_meta, tmp_path, monkeypatch, fake_hub):
    from lerobot.scripts.lerobot_train import train
    from lerobot.utils.import_utils import register_third_party_plugins

    out_dir = tmp_path / "run"
    flags = [f"--policy.{k}={v}" for k, v in TINY.items() if k not in ("device", "push_to_hub")]
    monkeypatch.setattr(
        sys,
        "argv",
        [
            "lerobot-train",
            "--policy.type=lpaf",
            f"--dataset.repo_id={REPO_ID}",
            f"--dataset.root={mv_root}",
            "--steps=2",
            "--batch_size=4",
            "--num_workers=0",
            "--save_freq=2",
            "--log_freq=1",
            "--policy.device=cpu",
            "--trackio.enable=false",
            "--policy.push_to_hub=true",
            f"--policy.repo_id={HUB_REPO}",
            f"--output_dir={out_dir}",
            *flags,
        ],
    )
    register_third_party_plugins()
    train()

    assert fake_hub["repos"] and set(fake_hub["repos"]) == {HUB_REPO}
    assert fake_hub["validated"] == 1
    commits = fake_hub["commits"]
    # LeRobot 0.7: policy (weights, config), preprocessor, postprocessor, then model card + train config
    assert len(commits) == 4
    files = {name: data for commit in commits for name, data in commit["files"].items()}
    expected = {
        "config.json",
        "model.safetensors",
        "train_config.json",
        "README.md",
        "policy_preprocessor.json",
        "policy_postprocessor.json",
        "policy_preprocessor_step_4_normalizer_processor.safetensors",
        "policy_postprocessor_step_0_unnormalizer_processor.safetensors",
    }
    assert expected <= set(files), set(files)
    card = files["README.md"].decode()
    # LeRobot 0.7 renders the card from the policy config (its own template).
    assert "library_name: lerobot" in card and "model_name: lpaf" in card and "lerobot-rollout" in card
    assert b"lpaf_task_tokenizer" in files["policy_preprocessor.json"]

    # Download path: the uploaded files in an offline HF cache, loaded by repo id in a fresh process.
    cache = tmp_path / "hf_home" / "hub"
    _populate_hf_cache(cache, HUB_REPO, files)
    from lerobot_lpaf.policy import LpafPolicy

    local = LpafPolicy.from_pretrained(out_dir / "checkpoints" / "last" / "pretrained_model")
    batch = processed_batch(local.config, mv_meta, mv_root)
    torch.save({k: v for k, v in batch.items() if isinstance(v, torch.Tensor)}, tmp_path / "batch.pt")
    script = (
        "import sys, torch\n"
        "import lerobot_lpaf\n"
        "from lerobot.processor import PolicyProcessorPipeline\n"
        "from lerobot_lpaf.policy import LpafPolicy\n"
        f"p = LpafPolicy.from_pretrained({HUB_REPO!r})\n"
        f"pre = PolicyProcessorPipeline.from_pretrained({HUB_REPO!r}, config_filename='policy_preprocessor.json')\n"
        "assert any(type(s).__name__ == 'LpafTaskTokenizerStep' for s in pre.steps)\n"
        "b = torch.load(sys.argv[1])\n"
        "torch.save(p.predict_action_chunk(b), sys.argv[2])\n"
    )
    env = dict(os.environ, HF_HOME=str(tmp_path / "hf_home"), HF_HUB_CACHE=str(cache), HF_HUB_OFFLINE="1")
    proc = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "batch.pt"), str(tmp_path / "out.pt")],
        capture_output=True,
        text=True,
        env=env,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    torch.testing.assert_close(
        torch.load(tmp_path / "out.pt"), local.predict_action_chunk(batch), rtol=0, atol=0
    )

"""Hub round trip without a network: a real lerobot-train run with --policy.push_to_hub=true whose HfApi calls
are intercepted (what would be uploaded), then the download path from a populated offline HF cache; and the model
card LeRobot 0.7.1 writes for an lpaf policy (``lerobot.common.train_utils.generate_model_card``).

The card is checked, not waved through: ``ModelCard.validate`` (which generate_model_card calls) posts the card to
the Hub's ``/api/validate-yaml`` and cannot run offline, so the tests replace that one request by
:func:`validate_card_offline`, the same metadata checks done locally, and check the card's content."""

from __future__ import annotations

import fnmatch
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
import yaml
from conftest import REPO_ID, TINY, make_config, processed_batch

HUB_REPO = "lpaf-test/tiny-lpaf"
# Card metadata fields of the Hub's model card spec (hub-docs modelcard.md) and the types it accepts.
CARD_FIELD_TYPES: dict[str, tuple[type, ...]] = {
    "library_name": (str,),
    "pipeline_tag": (str,),
    "license": (str,),
    "license_name": (str,),
    "model_name": (str,),
    "tags": (list,),
    "metrics": (list,),
    "datasets": (str, list),
    "language": (str, list),
    "base_model": (str, list),
    "base_model_relation": (str,),
}
REPO_ID_PATTERN = re.compile(r"[A-Za-z0-9][\w.-]*/[\w.-]+")


def validate_card_offline(card: object) -> dict:
    """What the Hub's card validation checks that needs no network, checked locally: a YAML metadata block at
    the top that parses to a mapping; the spec's fields with the types it accepts (lists of non-empty strings,
    no repeated tag); dataset and base-model ids of the form owner/name; huggingface_hub reading back the same
    metadata. ``card``: a ModelCard or its text. Returns the metadata; raises ValueError, as ``ModelCard.validate``
    does for a card the Hub rejects."""
    from huggingface_hub import ModelCard

    text = card if isinstance(card, str) else str(card)
    block = re.match(r"---\n(.*?)\n---\n", text, re.S)
    if block is None:
        raise ValueError("the card has no YAML metadata block at its top")
    meta = yaml.safe_load(block.group(1))
    if not isinstance(meta, dict):
        raise ValueError(f"the card's metadata is not a mapping: {meta!r}")
    for key, types in CARD_FIELD_TYPES.items():
        if key in meta and not isinstance(meta[key], types):
            raise ValueError(
                f"card metadata {key}: expected {'/'.join(t.__name__ for t in types)}, found {meta[key]!r}"
            )
    lists = {
        key: [meta[key]] if isinstance(meta.get(key), str) else meta.get(key, []) for key in CARD_FIELD_TYPES
    }
    for key in ("tags", "metrics", "datasets", "language", "base_model"):
        if not all(isinstance(item, str) and item.strip() for item in lists[key]):
            raise ValueError(f"card metadata {key}: expected non-empty strings, found {meta[key]!r}")
    if len(set(lists["tags"])) != len(lists["tags"]):
        raise ValueError(f"card metadata tags: a tag is repeated in {meta['tags']!r}")
    for repo in lists["datasets"] + lists["base_model"]:
        if not REPO_ID_PATTERN.fullmatch(repo):
            raise ValueError(f"card metadata: {repo!r} is not a Hub repo id (owner/name)")
    if ModelCard(text).data.to_dict() != meta:
        raise ValueError("huggingface_hub reads other metadata from the card than its YAML block holds")
    return meta


def _check_lpaf_card(text: str, meta: dict) -> None:
    """The content of LeRobot 0.7.1's card for the tiny lpaf policy trained on the synthetic multiview set."""
    assert meta["library_name"] == "lerobot" and meta["pipeline_tag"] == "robotics"
    assert meta["model_name"] == "lpaf" and {"lpaf", "lerobot", "robotics"} <= set(meta["tags"])
    assert meta["datasets"] in (REPO_ID, [REPO_ID])
    assert "This is a **lpaf** policy trained with [LeRobot]" in text
    assert "**Cameras:** `global`, `global_p45`, `global_m45`, `global_p90`, `global_m90`, `wrist`" in text
    assert "| `observation.images.wrist` | VISUAL | `(3, 48, 48)` |" in text
    assert "| `observation.state` | STATE | `(2,)` |" in text and "| `action` | ACTION | `(2,)` |" in text
    assert f"- **Repository:** [{REPO_ID}](https://huggingface.co/datasets/{REPO_ID})" in text
    assert "- **Episodes:** 3" in text and "- **Frames:** 48" in text and "- **Frame rate:** 10 FPS" in text
    assert "--policy.type=lpaf" in text and f"--policy.path={HUB_REPO}" in text


def test_offline_card_validation_rejects_what_the_hub_rejects():
    from huggingface_hub import ModelCard

    good = "---\nlibrary_name: lerobot\ntags:\n- lpaf\ndatasets: a/b\n---\n\n# Card\n"
    assert validate_card_offline(ModelCard(good)) == {
        "library_name": "lerobot",
        "tags": ["lpaf"],
        "datasets": "a/b",
    }
    for bad, message in (
        ("# no metadata\n", "no YAML metadata block"),
        ("---\n- a\n- b\n---\n", "not a mapping"),
        ("---\ntags: lpaf\n---\n", "tags: expected list"),
        ("---\ntags:\n- lpaf\n- lpaf\n---\n", "repeated"),
        ("---\ntags:\n- ''\n---\n", "non-empty strings"),
        ("---\ndatasets: [not a repo id]\n---\n", "not a Hub repo id"),
    ):
        with pytest.raises(ValueError, match=message):
            validate_card_offline(bad)


def test_model_card_of_an_lpaf_policy(mv_root, mv_meta, monkeypatch):
    """LeRobot's card for an lpaf policy (what lerobot-train pushes), validated offline, with the policy's type,
    cameras, features and training dataset."""
    from huggingface_hub import ModelCard
    from lerobot.common.train_utils import generate_model_card
    from lerobot.configs.default import DatasetConfig
    from lerobot.configs.train import TrainPipelineConfig

    validated = []
    monkeypatch.setattr(
        ModelCard, "validate", lambda self, *a, **k: validated.append(validate_card_offline(self))
    )
    policy_cfg = make_config(mv_meta)
    policy_cfg.repo_id = HUB_REPO
    train_cfg = TrainPipelineConfig(
        dataset=DatasetConfig(repo_id=REPO_ID, root=str(mv_root)), policy=policy_cfg
    )
    card = generate_model_card(policy_cfg, cfg=train_cfg, dataset_meta=mv_meta)
    assert len(validated) == 1
    _check_lpaf_card(str(card), validated[0])


@pytest.fixture
def fake_hub(monkeypatch):
    """Intercept HfApi.create_repo / upload_folder (what would be uploaded) and replace the network request of
    ModelCard.validate by :func:`validate_card_offline` (the metadata of each card validated)."""
    from huggingface_hub import HfApi, ModelCard

    record = {"repos": [], "commits": [], "validated": []}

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
        record["validated"].append((str(self), validate_card_offline(self)))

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


@pytest.mark.slow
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
    assert len(fake_hub["validated"]) == 1
    commits = fake_hub["commits"]
    # LeRobot 0.7.1: the policy (weights, config), preprocessor, postprocessor, then model card + train config.
    assert len(commits) == 4, [c["message"] for c in commits]
    assert set(commits[-1]["files"]) >= {"README.md", "train_config.json"}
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
    validated_text, metadata = fake_hub["validated"][0]
    assert card.strip() == validated_text.strip()  # the card uploaded is the one validated
    _check_lpaf_card(card, metadata)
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

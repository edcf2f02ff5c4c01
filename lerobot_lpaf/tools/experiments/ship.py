"""Ship trained policies with the project: checkpoint files, a model card and a regression sample.

``lpaf-reproduce ... --ship DIR --ship-policies reference,mixing,...`` copies each policy's final
``pretrained_model`` (config, weights, processors) to ``DIR/<policy>/`` and writes there:

- ``README.md``: a model card with the command that trained it, the commit and dirty flag of every run in its
  chain, the LeRobot version, and its measured success per azimuth from the same command's sweep;
- ``regression_sample.safetensors``: one rendered observation (uint8 images, state) with its task, and the
  action chunk the policy predicted for it when shipped. ``tests/test_shipped_checkpoints.py`` loads every
  shipped checkpoint and checks that the current model code still predicts that chunk, so a change of the
  policy code that breaks them is caught; they are then regenerated with the command in their card.

A shipped folder loads like a Hub checkpoint: ``LpafPolicy.from_pretrained(DIR/<policy>)`` and
``lerobot-eval --policy.path=DIR/<policy>``.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from lerobot_lpaf.tools.common.portable import copy_portable, portable_text

SAMPLE_FILE = "regression_sample.safetensors"
CHECKPOINT_GLOBS = ("config.json", "model.safetensors", "train_config.json", "policy_*processor*")


def trained_landmark(summary: dict) -> bool | None:
    """Whether the run of ``summary`` (its summary.json) recorded and evaluated the scene with the landmark; a summary
    without the key is from before the landmark existed: the symmetric table. None: a task without a landmark
    (metaworld_mv)."""
    landmark = summary.get("landmark", False)
    return None if landmark is None else bool(landmark)


def scene_flags(task: str, landmark: bool | None, image_size: int) -> list[str]:
    """The ``--env.*`` flags of the experiment's evaluation scene at the reference view (the landmark, the task
    recipe's MetaWorld tasks and time limit, the image size): :meth:`.parts.EvalScene.env_args`, ``--env.type``
    included."""
    from lerobot_lpaf.tools.experiments.parts import EvalScene

    return EvalScene(task, 0, landmark, image_size=image_size if image_size != 96 else None).env_args()


def render_sample(task: str, landmark: bool | None, image_size: int, seed: int = 0) -> dict[str, Any]:
    """One observation of ``task``'s evaluation scene at the reference view (episode seed ``seed``): uint8 images
    (H, W, 3), the state, the instruction."""
    import gymnasium as gym

    from lerobot_lpaf.tools.evaluate.rollout import make_base_env_config

    flags = scene_flags(task, landmark, image_size)
    cfg = make_base_env_config(task, [f for f in flags if not f.startswith("--env.type=")])
    env = gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)
    try:
        obs, _ = env.reset(seed=seed)
        return {
            "observation.images.global": torch.from_numpy(obs["pixels"]["global"].copy()),
            "observation.images.wrist": torch.from_numpy(obs["pixels"]["wrist"].copy()),
            "observation.state": torch.from_numpy(obs["agent_pos"].copy()),
            "task": env.unwrapped.task_description,
        }
    finally:
        env.close()


def predict_sample(policy_dir: Path, sample: dict[str, Any]) -> torch.Tensor:
    """The normalised action chunk (1, T, A) the checkpoint in ``policy_dir`` predicts for ``sample``."""
    from lerobot_lpaf.tools.common.loading import load_policy

    policy, pre, _ = load_policy(str(policy_dir), "cpu", required_type="lpaf", tool="the regression check")
    batch: dict[str, Any] = {"task": [sample["task"]]}
    for key, value in sample.items():
        if key.startswith("observation.images."):
            batch[key] = value.permute(2, 0, 1).float().div(255.0).unsqueeze(0)  # (1, 3, H, W) in [0, 1]
        elif key == "observation.state":
            batch[key] = value.float().unsqueeze(0)
    with torch.no_grad():
        return policy.predict_action_chunk(pre(batch))


def save_sample(path: Path, sample: dict[str, Any], chunk: torch.Tensor) -> None:
    tensors = {k: v.contiguous() for k, v in sample.items() if isinstance(v, torch.Tensor)}
    tensors["expected_action_chunk"] = chunk.contiguous()
    save_file(tensors, str(path), metadata={"task": sample["task"]})


def load_sample(path: Path) -> tuple[dict[str, Any], torch.Tensor]:
    """(sample, expected chunk) written by :func:`save_sample`."""
    from safetensors import safe_open

    tensors = load_file(str(path))
    with safe_open(str(path), "pt") as f:
        task = f.metadata()["task"]
    chunk = tensors.pop("expected_action_chunk")
    return {**tensors, "task": task}, chunk


def _results_rows(sweep: dict, label: str) -> list[str]:
    rows = [
        e
        for e in sweep.get("entries", [])
        if e.get("label") == label and "azimuth_deg" in e and e.get("n_episodes")
    ]
    lines = []
    for e in sorted(rows, key=lambda e: e["azimuth_deg"]):
        succ = e.get("n_success", round(e.get("success_rate", 0) * e["n_episodes"]))
        lines.append(
            f"| {e['azimuth_deg']:g} | {100 * succ / e['n_episodes']:.0f}% ({succ}/{e['n_episodes']}) |"
        )
    return lines


def model_card(
    label: str, summary: dict, chain: dict[str, dict], sweep: dict, ship_command: str, image_size: int = 96
) -> str:
    """README.md of one shipped policy (no number that the run's own outputs did not produce); its ``Use:``
    command evaluates at the run's ``image_size`` (named when it is not the envs' default, 96)."""
    code = summary.get("code", {})
    lines = [
        "---",
        "library_name: lerobot",
        "license: apache-2.0",
        "pipeline_tag: robotics",
        "tags: [robotics, lerobot, lpaf, multi-view, viewpoint-robust]",
        "---",
        "",
        f"# `{label}` on {summary['task']} (lerobot-lpaf)",
        "",
        f"Trained by `{summary['command']}` and shipped by `{ship_command}` "
        f"(commit {code.get('commit', 'unknown')}, dirty={code.get('dirty')}, LeRobot {code.get('lerobot', '?')}).",
        "",
        "Training runs of this policy (their commit and dirty flag when they finished):",
        "",
        "| run | commit | dirty | LeRobot |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {name} | {c.get('commit', 'unrecorded')} | {c.get('dirty')} | {c.get('lerobot', '?')} |"
        for name, c in chain.items()
    ]
    rows = _results_rows(sweep, label)
    if rows:
        lines += [
            "",
            "Closed-loop success per global-camera azimuth, measured by the same command's sweep "
            f"({summary['budget_settings']['sweep_episodes']} episodes per azimuth):",
            "",
            "| azimuth (deg) | success |",
            "|---|---|",
            *rows,
        ]
    lines += [
        "",
        "Use:",
        "",
        "```bash",
        "lerobot-eval --policy.path=<this folder> "
        + " ".join(scene_flags(summary["task"], trained_landmark(summary), image_size))
        + " --env.camera_azimuth=45 --eval.n_episodes=10",
        "```",
        "",
        f"`{SAMPLE_FILE}` holds one observation and the action chunk this checkpoint predicted for it when shipped "
        "(checked by `tests/test_shipped_checkpoints.py`). When the model code changes in a way that breaks it, "
        "regenerate the checkpoints with the commands above; never edit them by hand.",
    ]
    return "\n".join(lines) + "\n"


def ship(
    out: Path,
    dest: Path,
    labels: list[str],
    checkpoints: dict[str, Path],
    chains: dict[str, list[str]],
    ship_command: str,
    image_size: int = 96,
) -> list[Path]:
    """Copy each labelled policy's checkpoint to ``dest/<label>`` with its card and regression sample."""
    summary = json.loads((out / "summary.json").read_text())
    sweep = summary.get("sweep", {})
    sample = render_sample(summary["task"], trained_landmark(summary), image_size)
    shipped = []
    for label in labels:
        src, target = checkpoints[label], dest / label
        if target.exists():
            shutil.rmtree(target)
        target.mkdir(parents=True)
        for pattern in CHECKPOINT_GLOBS:
            for f in src.glob(pattern):
                copy_portable(f, target / f.name, out)
        save_sample(target / SAMPLE_FILE, sample, predict_sample(target, sample))
        chain = {name: summary.get("runs", {}).get(f"train/{name}", {}) for name in chains[label]}
        card = model_card(label, summary, chain, sweep, ship_command, image_size)
        (target / "README.md").write_text(portable_text(card, out))
        shipped.append(target)
    return shipped

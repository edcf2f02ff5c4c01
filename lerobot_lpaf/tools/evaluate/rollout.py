"""Policies and rollouts for the evaluation tools, through lerobot-eval's own code path.

The env is built by ``lerobot.envs.factory.make_env`` from an env config, the policy by
``lerobot.policies.make_policy`` and its *saved* processors by ``make_pre_post_processors`` with the same
device / rename overrides lerobot-eval passes, env processors by ``make_env_pre_post_processors``, and the
rollouts by ``lerobot.scripts.lerobot_eval.eval_policy`` with ``start_seed=seed``, so episode ``i`` starts
from the initial state of seed ``seed + i`` whatever the policy. Also: policy labels and identities, and env
configs built from ``--env.<field>=<value>`` overrides with draccus.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import sys
from collections.abc import Iterable, Sequence
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def split_paths(values: Iterable[str]) -> list[str]:
    """Flatten repeated ``--policy.path`` options, each possibly a comma list."""
    paths = [p.strip() for v in values for p in v.split(",") if p.strip()]
    return paths


def derive_label(path: str) -> str:
    """A readable label for a checkpoint path or Hub id.

    ``outputs/train/act_run/checkpoints/005000/pretrained_model`` -> ``act_run@005000``;
    ``user/model`` -> ``user/model``.
    """
    p = Path(path)
    parts = [x for x in p.parts if x not in ("", "/")]
    if parts and parts[-1] == "pretrained_model":
        parts = parts[:-1]
    if len(parts) >= 3 and parts[-2] == "checkpoints":
        return f"{parts[-3]}@{parts[-1]}"
    if not p.exists():  # Hub id
        return path
    return parts[-1] if parts else path


def make_labels(paths: Sequence[str], labels: str | None) -> list[str]:
    if labels:
        out = [x.strip() for x in labels.split(",")]
        if len(out) != len(paths) or any(not x for x in out):
            raise ValueError(
                f"--labels: expected {len(paths)} non-empty labels (one per policy), found {out}"
            )
    else:
        out = [derive_label(p) for p in paths]
    if len(set(out)) != len(out):
        # Disambiguate identical derived labels with their position.
        out = [f"{lab}#{i}" for i, lab in enumerate(out)]
    return out


def policy_identity(path: str) -> dict[str, Any]:
    """What identifies a policy in the resume key: absolute local path (+ weights digest) or Hub id."""
    p = Path(path)
    if p.is_dir():
        weights = p / "model.safetensors"
        digest = None
        if weights.is_file():
            h = hashlib.sha256()
            with open(weights, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
            digest = h.hexdigest()[:16]
        return {"path": str(p.resolve()), "weights_sha256": digest}
    return {"path": path, "weights_sha256": None}


def make_base_env_config(env_type: str, overrides: Sequence[str]) -> Any:
    """Build the registered env config ``env_type`` from ``--env.<field>=<value>`` overrides via draccus,
    the parser lerobot-eval uses, so values mean exactly what they mean there."""
    import draccus
    from lerobot.envs.configs import EnvConfig

    try:
        cls = EnvConfig.get_choice_class(env_type)
    except KeyError:
        raise ValueError(
            f"--env.type: expected one of {sorted(EnvConfig.get_known_choices())}, found {env_type!r}"
        ) from None
    args = []
    for o in overrides:
        if not o.startswith("--env."):
            raise ValueError(
                f"unrecognized argument {o!r} (env settings are passed as --env.<field>=<value>)"
            )
        args.append("--" + o[len("--env.") :])
    return draccus.parse(config_class=cls, args=args)


@dataclass
class LoadedPolicy:
    label: str
    path: str
    identity: dict
    policy: Any
    preprocessor: Any
    postprocessor: Any


def load_policy_config(path: str, device: str | None) -> Any:
    """The policy's saved config, as lerobot-eval reads it (``PreTrainedConfig.from_pretrained``)."""
    from lerobot.configs.policies import PreTrainedConfig

    local = Path(path)
    if local.exists() and not (local / "config.json").is_file():
        raise ValueError(
            f"--policy.path: expected a pretrained_model directory with config.json, model.safetensors and "
            f"processor files, found a {'directory' if local.is_dir() else 'file'} without config.json: {path}"
        )
    try:
        cfg = PreTrainedConfig.from_pretrained(path)
    except Exception as err:  # noqa: BLE001 - re-raised with the path and what is expected
        raise ValueError(
            f"--policy.path: expected a pretrained_model directory (config.json, model.safetensors, processor "
            f"files) or a Hub id in the local HF cache, could not load {path!r}: {err}"
        ) from err
    if device:
        cfg.device = device
    cfg.pretrained_path = local if local.exists() else path
    return cfg


def scene_warnings(labels: Sequence[str], policy_cfgs: Sequence[Any], env_cfg: Any) -> list[str]:
    """Log (as warnings of ``lpaf-sweep``) and return one message per policy trained on another scene of the
    lerobot_lpaf envs than ``env_cfg`` shows (its ``landmark``), as far as the checkpoint tells (see
    :func:`lerobot_lpaf.policy.modeling_lpaf.training_scene`); none for an env without the field."""
    import logging

    from lerobot_lpaf.policy.modeling_lpaf import scene_mismatch_message

    landmark = getattr(env_cfg, "landmark", None)
    if not isinstance(landmark, bool):
        return []
    messages = [
        m
        for label, cfg in zip(labels, policy_cfgs, strict=True)
        if (m := scene_mismatch_message(cfg, landmark, label)) is not None
    ]
    for m in messages:
        logging.getLogger("lpaf-sweep").warning(m)
    return messages


def load_policy_for_env(path: str, label: str, cfg: Any, env_cfg: Any, rename_map: dict) -> LoadedPolicy:
    """Load a policy for rollouts in an env like lerobot-eval does: ``make_policy`` with the env config, then
    the saved processors with the device / rename overrides lerobot-eval passes.

    (For a policy and its processors from a checkpoint alone, without an env, see
    :func:`lerobot_lpaf.tools.common.loading.load_policy`.)"""
    from lerobot.policies import make_policy, make_pre_post_processors

    policy = make_policy(cfg=cfg, env_cfg=env_cfg, rename_map=rename_map)
    policy.eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=cfg,
        pretrained_path=str(cfg.pretrained_path),
        preprocessor_overrides={
            "device_processor": {"device": str(policy.config.device)},
            "rename_observations_processor": {"rename_map": rename_map},
        },
    )
    return LoadedPolicy(label, path, policy_identity(path), policy, preprocessor, postprocessor)


def set_oracle(
    lp: LoadedPolicy, reference_env_cfg: Any, env_cfg: Any | None, poses: Sequence[Any] | None = None
) -> None:
    """Make a ``rectify`` policy rectify with the exact table-plane homography from the evaluated camera pose to
    ``reference_env_cfg``'s (the camera the policy was trained on), instead of predicting it: the oracle, an upper
    bound that is given the calibration. The evaluated pose is ``env_cfg``'s fixed one, or with ``poses`` one
    pose per row of the batch (a :class:`~lerobot_lpaf.envs.camera.CameraPose`, or a dict of its fields as
    :func:`lerobot_lpaf.tools.evaluate.remount.remount_poses` lists them): row ``i`` of every model call is
    rectified with pose ``i``'s homography, as for a batch of envs with one camera each. ``env_cfg`` None: back
    to the prediction.

    Raises:
        ValueError: the policy has no rectify fusion.
    """
    import numpy as np
    import torch

    from lerobot_lpaf.envs.camera import CameraPose, table_plane_corners
    from lerobot_lpaf.policy.fusion import RectifyFusion
    from lerobot_lpaf.tools.evaluate.grid import pose_of

    fusion = getattr(lp.policy, "fusion", None)
    if not isinstance(fusion, RectifyFusion):
        raise ValueError(
            f"the oracle of {lp.label!r} needs an lpaf policy with fusion_type='rectify', found "
            f"{type(lp.policy).__name__} with {type(fusion).__name__}: evaluate it without the oracle"
        )
    if env_cfg is None:
        fusion.fixed_corners = None
        return

    def as_pose(fields: Any) -> CameraPose:
        if isinstance(fields, CameraPose):
            return fields
        return CameraPose(
            fields["azimuth_deg"],
            fields["elevation_deg"],
            fields["distance_m"],
            fields["fovy_deg"],
            tuple(fields["target_offset_m"] or (0.0, 0.0)),
            fields["roll_deg"] or 0.0,
        )

    reference, size = as_pose(pose_of(reference_env_cfg)), int(env_cfg.image_size)
    plane_z = float(getattr(env_cfg, "table_plane_z_m", 0.0))  # the table top in the rig's frame
    if poses is None:
        corners = table_plane_corners(reference, as_pose(pose_of(env_cfg)), size, plane_z)  # (4, 2)
        fusion.fixed_corners = torch.tensor(corners, dtype=torch.float32)
        return
    rows = [table_plane_corners(reference, as_pose(p), size, plane_z) for p in poses]
    fusion.fixed_corners = torch.tensor(np.stack(rows), dtype=torch.float32)  # (B, 4, 2)


def evaluate_cell(
    lp: LoadedPolicy,
    env_cfg: Any,
    n_episodes: int,
    seed: int,
    batch_size: int,
    use_async_envs: bool,
    max_videos: int,
    videos_dir: Path | None,
    rollout_progress: bool = False,
) -> dict:
    """Run ``n_episodes`` rollouts of one policy in one env config with lerobot-eval's ``eval_policy``."""
    import torch
    from lerobot.envs import close_envs, make_env, make_env_pre_post_processors
    from lerobot.scripts import lerobot_eval
    from lerobot.utils.random_utils import set_seed

    set_seed(seed)
    envs = make_env(env_cfg, n_envs=min(batch_size, n_episodes), use_async_envs=use_async_envs)
    try:
        vec_envs = [v for suite in envs.values() for v in suite.values()]
        if len(vec_envs) != 1:
            raise ValueError(f"env {env_cfg.type!r} made {len(vec_envs)} tasks; lpaf-sweep expects one task")
        env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=lp.policy.config)
        device_type = torch.device(str(lp.policy.config.device)).type
        amp = torch.autocast(device_type=device_type) if lp.policy.config.use_amp else nullcontext()
        # lerobot-eval's per-rollout bars (written to sys.stderr) go to a buffer unless asked for; logging keeps
        # its own stream, and the buffer is shown if the rollouts fail.
        captured = io.StringIO()
        quiet = nullcontext() if rollout_progress else contextlib.redirect_stderr(captured)
        try:
            with torch.no_grad(), amp, quiet:
                info = lerobot_eval.eval_policy(
                    env=vec_envs[0],
                    policy=lp.policy,
                    env_preprocessor=env_pre,
                    env_postprocessor=env_post,
                    preprocessor=lp.preprocessor,
                    postprocessor=lp.postprocessor,
                    n_episodes=n_episodes,
                    max_episodes_rendered=max_videos,
                    videos_dir=videos_dir if max_videos > 0 else None,
                    start_seed=seed,
                )
        except BaseException:
            sys.stderr.write(captured.getvalue())
            raise
    finally:
        close_envs(envs)
    return info


def evaluate_oracle_remounts(
    lp: LoadedPolicy,
    reference_env_cfg: Any,
    env_cfg: Any,
    poses: Sequence[dict],
    seed: int,
    batch_size: int,
    use_async_envs: bool,
    max_videos: int,
    videos_dir: Path | None,
    rollout_progress: bool = False,
) -> dict:
    """The oracle (:func:`set_oracle`) on the episodes of seeds ``seed .. seed + len(poses) - 1`` of a
    remount env config, whose camera pose is drawn per episode: ``poses[i]`` is episode ``seed + i``'s. The
    episodes run in batches of ``batch_size`` envs, each batch with its own rows' homographies (lerobot-eval seeds
    env ``j`` of a batch starting at ``s`` with ``s + j``); the same episodes as :func:`evaluate_cell` on the same
    config. Returns ``evaluate_cell``'s ``per_episode`` (``episode_ix`` counted over all batches) and
    ``video_paths``."""
    per_episode: list[dict] = []
    video_paths: list[str] = []
    for start in range(0, len(poses), batch_size):
        group = poses[start : start + batch_size]
        set_oracle(lp, reference_env_cfg, env_cfg, group)
        info = evaluate_cell(
            lp,
            env_cfg,
            len(group),
            seed + start,
            len(group),
            use_async_envs,
            max(0, max_videos - len(video_paths)),
            videos_dir,
            rollout_progress,
        )
        per_episode += [{**e, "episode_ix": start + e["episode_ix"]} for e in info["per_episode"]]
        video_paths += info.get("video_paths", [])
    set_oracle(lp, reference_env_cfg, None)
    return {"per_episode": per_episode, "video_paths": video_paths}

"""Loading a saved policy the way lerobot-eval does, for the tools that run it outside lerobot's scripts."""

from __future__ import annotations

from typing import Any

from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

from lerobot_lpaf.paths import require_checkpoint_dir


def load_policy(
    path: str, device: str = "cpu", required_type: str | None = None, tool: str = "this tool"
) -> tuple[Any, Any, Any]:
    """(policy in eval mode, preprocessor, postprocessor) from a ``pretrained_model`` dir or a Hub id.

    The one loader of a checkpoint for the tools that run a policy on dataset frames (``lpaf-offline-error``,
    ``lpaf-heatmap``, the shipping regression check, the probes under ``examples/``); the sweep's rollouts
    build the policy for an env config instead (:func:`lerobot_lpaf.tools.evaluate.rollout.load_policy_for_env`).

    Raises:
        ValueError: ``required_type`` is given and the checkpoint holds another policy type.
        FileNotFoundError: ``path`` looks like a local directory (not a Hub id) and does not exist.
    """
    require_checkpoint_dir(path)
    cfg = PreTrainedConfig.from_pretrained(path)
    if required_type is not None and cfg.type != required_type:
        raise ValueError(
            f"--policy.path={path} holds a {cfg.type!r} policy; {tool} needs an {required_type!r} policy."
        )
    cfg.pretrained_path = path
    cfg.device = device
    policy = get_policy_class(cfg.type).from_pretrained(path, config=cfg)
    policy.to(device).eval()
    pre, post = make_pre_post_processors(
        cfg, pretrained_path=path, preprocessor_overrides={"device_processor": {"device": device}}
    )
    return policy, pre, post

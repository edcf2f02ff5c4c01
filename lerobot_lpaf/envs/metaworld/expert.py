"""MetaWorld's scripted policy of a ``metaworld_mv`` task as one of our experts (``reset(env)`` after
``env.reset``, then ``act(env)``: the next action, float32 (4,) in [-1, 1]); ``make_expert(env)`` in
:mod:`lerobot_lpaf.envs.experts` returns it for a :class:`~lerobot_lpaf.envs.metaworld.env.MetaWorldMVEnv`.

It reads the env's full MetaWorld observation (``env.unwrapped.raw_observation``: object and goal positions),
not the images: a privileged expert, as our other experts are."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np

from lerobot_lpaf.envs.metaworld.tasks import require_metaworld


class MetaWorldExpert:
    """``metaworld.policies.ENV_POLICY_MAP[task]`` (e.g. ``SawyerPushV3Policy``), stateless per step."""

    def __init__(self) -> None:
        self._policy = None
        self._task: str | None = None

    def reset(self, env: gym.Env) -> None:
        base = env.unwrapped
        if self._task != base.task_name:
            require_metaworld()
            from metaworld.policies import ENV_POLICY_MAP

            if base.task_name not in ENV_POLICY_MAP:
                raise ValueError(f"metaworld has no scripted policy for {base.task_name!r}")
            self._policy = ENV_POLICY_MAP[base.task_name]()
            self._task = base.task_name

    def act(self, env: gym.Env) -> np.ndarray:
        if self._policy is None or self._task != env.unwrapped.task_name:
            self.reset(env)
        with warnings.catch_warnings():
            # metaworld's policies warn on every step whose raw response leaves [-1, 1]; the env clips it
            # (as below), so the warning says nothing a recording needs to show.
            warnings.filterwarnings("ignore", message=r"Constant\(s\) may be too high")
            action = self._policy.get_action(env.unwrapped.raw_observation)
        return np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)

"""lerobot-lpaf: VLA-LPAF (Lightweight Perspective-Adaptive Fusion) as a LeRobot plugin.

Importing this package registers, with lerobot's registries:
- the policy type ``lpaf`` and its processor steps (:mod:`lerobot_lpaf.policy`),
- the policy type ``lpaf_adapter``, a fusion module inside an existing ACT / Diffusion / SmolVLA / pi0 / pi0.5
  checkpoint (:mod:`lerobot_lpaf.adapter`),
- the multiview view selection and curriculum the policy applies per training stage (:mod:`lerobot_lpaf.multiview`),
- the env types ``pusht3d`` and ``buttons3d`` and their gymnasium ids (:mod:`lerobot_lpaf.envs`).

It changes nothing else: no attribute of a LeRobot module is replaced, no environment variable is set, and
mujoco is not imported until one of our envs is created.
"""

from lerobot_lpaf import adapter, envs, multiview, policy  # noqa: F401  (imports register the plugin)

__version__ = "0.1.0"

"""lerobot-lpaf: VLA-LPAF (Lightweight Perspective-Adaptive Fusion) as a LeRobot plugin.

Importing this package registers, with lerobot's registries:
- the policy type ``lpaf`` (:mod:`lerobot_lpaf.policy`) and its processor steps,
- the multiview processor step (:mod:`lerobot_lpaf.multiview`),
- the env types ``pusht3d`` and ``buttons3d`` and their gymnasium ids (:mod:`lerobot_lpaf.envs`).
"""

from lerobot_lpaf import envs, multiview, policy  # noqa: F401  (imports register the plugin)

__version__ = "0.1.0"

"""lerobot-lpaf: VLA-LPAF (Lightweight Perspective-Adaptive Fusion) as a LeRobot plugin.

Importing this package registers, with lerobot's registries:
- the policy type ``lpaf`` and its processor steps (:mod:`lerobot_lpaf.policy`),
- the multiview view selection and curriculum the policy applies per training stage (:mod:`lerobot_lpaf.multiview`),
- the env types ``pusht3d`` and ``buttons3d`` and their gymnasium ids (:mod:`lerobot_lpaf.envs`),
and installs a speed fix for lerobot 0.6.1's image-dataset frame queries (:mod:`lerobot_lpaf.patches`).
"""

from lerobot_lpaf import envs, multiview, patches, policy  # noqa: F401  (imports register the plugin)

patches.apply()

__version__ = "0.1.0"

"""Moved-camera MuJoCo tasks for LeRobot: PushT-3D, Buttons-3D and MetaWorld v3.

Importing this package (``import lerobot_lpaf`` does it) registers:
- the gymnasium ids ``lerobot_lpaf/PushT3D-v0``, ``lerobot_lpaf/Buttons3D-v0`` and ``lerobot_lpaf/MetaWorldMV-v0``,
- the LeRobot env types ``pusht3d`` and ``buttons3d`` (``lerobot_lpaf.envs.configs``) and ``metaworld_mv``
  (``lerobot_lpaf.envs.metaworld.config``).

Nothing here imports mujoco or metaworld: the env modules choose MuJoCo's OpenGL backend when an env is created
(:mod:`lerobot_lpaf.envs._gl`), and metaworld (an optional dependency) is imported when a MetaWorld env is.
"""

from gymnasium.envs.registration import register, registry

PUSHT3D_ID = "lerobot_lpaf/PushT3D-v0"
BUTTONS3D_ID = "lerobot_lpaf/Buttons3D-v0"
METAWORLD_MV_ID = "lerobot_lpaf/MetaWorldMV-v0"

# The envs enforce their time limit themselves (``episode_length``) and skip gymnasium's order-enforcing
# wrapper, so ``gym.make`` returns the env itself: LeRobot's vector env reads the per-episode instruction
# (``task_description``) from it, which gymnasium wrappers no longer forward.
for _id, _entry in (
    (PUSHT3D_ID, "lerobot_lpaf.envs.pusht3d:PushT3DEnv"),
    (BUTTONS3D_ID, "lerobot_lpaf.envs.buttons3d:Buttons3DEnv"),
    (METAWORLD_MV_ID, "lerobot_lpaf.envs.metaworld.env:MetaWorldMVEnv"),
):
    if _id not in registry:
        register(id=_id, entry_point=_entry, order_enforce=False, disable_env_checker=True)

from lerobot_lpaf.envs import configs  # noqa: E402, F401  (registers the LeRobot env types)
from lerobot_lpaf.envs.camera import CameraPose  # noqa: E402
from lerobot_lpaf.envs.metaworld import config as metaworld_config  # noqa: E402, F401  (metaworld_mv)

__all__ = ["BUTTONS3D_ID", "METAWORLD_MV_ID", "PUSHT3D_ID", "CameraPose"]

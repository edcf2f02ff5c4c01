"""Moved-camera MuJoCo table tasks for LeRobot: PushT-3D and Buttons-3D.

Importing this package (``import lerobot_lpaf`` does it) registers:
- the gymnasium ids ``lerobot_lpaf/PushT3D-v0`` and ``lerobot_lpaf/Buttons3D-v0``,
- the LeRobot env types ``pusht3d`` and ``buttons3d`` (``lerobot_lpaf.envs.configs``).

The first import below picks a headless OpenGL backend (``MUJOCO_GL``) before anything imports mujoco.
"""

from lerobot_lpaf.envs import _gl  # noqa: I001, F401  (must run before mujoco is imported)

from gymnasium.envs.registration import register, registry

PUSHT3D_ID = "lerobot_lpaf/PushT3D-v0"
BUTTONS3D_ID = "lerobot_lpaf/Buttons3D-v0"

if PUSHT3D_ID not in registry:
    register(id=PUSHT3D_ID, entry_point="lerobot_lpaf.envs.pusht3d:PushT3DEnv", max_episode_steps=300)
if BUTTONS3D_ID not in registry:
    register(id=BUTTONS3D_ID, entry_point="lerobot_lpaf.envs.buttons3d:Buttons3DEnv", max_episode_steps=60)

from lerobot_lpaf.envs import configs  # noqa: E402, F401  (registers the LeRobot env types)
from lerobot_lpaf.envs.camera import CameraPose  # noqa: E402

__all__ = ["BUTTONS3D_ID", "PUSHT3D_ID", "CameraPose"]

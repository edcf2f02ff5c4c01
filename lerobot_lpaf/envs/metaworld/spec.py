"""The fixed conventions of the ``metaworld_mv`` env, shared by the env and its LeRobot config (no mujoco or
metaworld import): the global camera's look-at point and default pose, the state and action components, the
control rate. :mod:`.env` says why the look-at point and azimuth 0 are where they are."""

from __future__ import annotations

import numpy as np

# The global camera's look-at point at zero offset, MetaWorld world metres: the robot's midline (x 0), the middle
# of the objects' and goals' draws (y 0.7), 10 cm over the table top (z 0.1).
LOOKAT_M = np.array([0.0, 0.7, 0.1])
# The rig's frame -> MetaWorld's world frame: a half turn about z, so azimuth 0 faces the robot.
RIG_TO_WORLD = np.diag([-1.0, -1.0, 1.0])
# Default global pose: the table from its front edge to the robot's base, gripper and objects in the middle.
DEFAULT_ELEVATION_DEG = 40.0
DEFAULT_DISTANCE_M = 0.9
DEFAULT_FOVY_DEG = 45.0
# observation.state, float32 (4,): the hand position (world metres) and the gripper opening in [0, 1].
STATE_NAMES = ("hand_x", "hand_y", "hand_z", "gripper_opening")
# Bounds of the state: MetaWorld's hand space (``SawyerXYZEnv._HAND_SPACE``), then the gripper opening.
STATE_LOW = np.array([-0.525, 0.348, -0.0525, 0.0], dtype=np.float32)
STATE_HIGH = np.array([0.525, 1.025, 0.7, 1.0], dtype=np.float32)
# action, float32 (4,) in [-1, 1]: hand displacement (x 1 cm per step) and gripper effort (-1 open, +1 close).
ACTION_NAMES = ("hand_dx", "hand_dy", "hand_dz", "gripper_effort")
# One MetaWorld step = 5 physics steps of 2.5 ms.
CONTROL_HZ = 80
# MetaWorld's horizon (``SawyerXYZEnv.max_path_length``): its step() raises past it.
MAX_PATH_LENGTH = 500

"""LeRobot env config ``metaworld_mv`` (``--env.type=metaworld_mv``): a MetaWorld v3 task with our moved global
camera, built as ``gym.make("lerobot_lpaf/MetaWorldMV-v0", **gym_kwargs)`` through LeRobot's ``make_env``, e.g.::

    lerobot-eval --env.type=metaworld_mv --env.task=push-v3 --env.camera_azimuth=30 \
        --env.camera_azimuth_range=[-45,45] --env.camera_drift.azimuth=0.2 --policy.path=... --eval.n_episodes=20
    lerobot-eval --env.type=metaworld_mv --env.task=drawer-open-v3+plate-slide-v3 ...   # seeds alternate tasks

LeRobot maps ``pixels/global`` -> ``observation.images.global``, ``pixels/wrist`` -> ``observation.images.wrist``,
``agent_pos`` -> ``observation.state`` (4: hand x, y, z in metres, gripper opening in [0, 1]); the action is
MetaWorld's (4: hand dx, dy, dz, gripper effort, each in [-1, 1]). The env's instruction (LeRobot's MetaWorld
prompt of the task, e.g. "Push the puck to a goal") is its ``task_description``, which lerobot-eval gives the
policy. Every field is validated when the config is built, with a message naming the ``--env`` field, the
expected range and the value found.

Named ``metaworld_mv``, not ``metaworld`` (LeRobot's own, which builds metaworld's classes through
``metaworld.MT1`` and fails on MuJoCo >= 3.17). This module imports neither metaworld nor mujoco: installing the
plugin without metaworld changes nothing, and the missing package is named when an env is built.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

from lerobot.configs import PolicyFeature
from lerobot.envs.configs import EnvConfig

from lerobot_lpaf.envs import METAWORLD_MV_ID  # defined before the package imports this module
from lerobot_lpaf.envs.camera_rig import GlobalCameraFields
from lerobot_lpaf.envs.configs import observation_features
from lerobot_lpaf.envs.metaworld.spec import (
    ACTION_NAMES,
    CONTROL_HZ,
    DEFAULT_DISTANCE_M,
    DEFAULT_ELEVATION_DEG,
    DEFAULT_FOVY_DEG,
    LOOKAT_M,
    MAX_PATH_LENGTH,
    STATE_NAMES,
)
from lerobot_lpaf.envs.metaworld.tasks import check_task


@EnvConfig.register_subclass("metaworld_mv")
@dataclass
class MetaWorldMVEnvConfig(GlobalCameraFields, EnvConfig):
    """MetaWorld v3 (Sawyer arm, 50 tasks) with our moved global camera; 500 steps at 80 Hz.

    The global camera (``camera_*``, :class:`~lerobot_lpaf.envs.camera_rig.GlobalCameraFields`): azimuth 0
    faces the robot from across the table (the robot at the far side of the picture; 180 = behind the robot);
    the look-at point is ``camera_target_offset`` metres from (0, 0.7, 0.1), the middle of the Sawyer's
    workspace in MetaWorld's world frame (10 cm over the table top), x to the right of the azimuth-0 picture
    (world -x) and y away from its camera (world -y, towards the robot); elevation is above the horizontal
    plane through the look-at point, and roll 0 keeps the horizon level. The default pose is :mod:`.spec`'s:
    ``camera_elevation``, ``camera_distance`` and ``camera_fovy`` are redeclared below with its defaults.
    """

    # MetaWorld v3 task name (push-v3, reach-v3, pick-place-v3, door-open-v3, ...), or several joined by + for
    # one multi-task env: episode seed s runs task s % n of the list (lerobot-eval's consecutive seeds cycle
    # through the tasks), and the policy gets that episode's instruction.
    task: str | None = "push-v3"
    # Control rate (Hz): one env step = MetaWorld's 5 physics steps of 2.5 ms.
    fps: int = CONTROL_HZ
    # Time limit in env steps, in [1, 500] (500 = MetaWorld's horizon, its step() raises past it). The episode
    # also ends at the task's success.
    episode_length: int = MAX_PATH_LENGTH
    # Side of the square observation images (global and wrist), pixels.
    image_size: int = 96
    # Side of ``render()`` frames (videos written by lerobot-eval), pixels.
    render_size: int = 256
    # Global camera elevation above the horizontal plane through its look-at point, degrees, in (0, 90).
    camera_elevation: float = DEFAULT_ELEVATION_DEG
    # Distance of the global camera from its look-at point, metres, in (0.4, 5].
    camera_distance: float = DEFAULT_DISTANCE_M
    # Vertical field of view of the global camera, degrees, in (5, 150).
    camera_fovy: float = DEFAULT_FOVY_DEG
    # Render the wrist camera (``observation.images.wrist``: MetaWorld's gripperPOV, not moved).
    wrist_enabled: bool = True
    # Render without shadows, multisampling and reflections (about 10x faster on a CPU); false: MetaWorld's
    # scene as shipped (4096 px shadow maps, 4x multisampling).
    fast_render: bool = True
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)
    # The table top is LOOKAT_M's height below the look-at point (the rectify oracle's plane).
    table_plane_z_m: ClassVar[float] = -float(LOOKAT_M[2])
    # The components of observation.state and action (4 each; named in sim_settings and by lpaf-record).
    state_names: ClassVar[tuple[str, ...]] = STATE_NAMES
    action_names: ClassVar[tuple[str, ...]] = ACTION_NAMES

    def __post_init__(self) -> None:
        self.task = check_task("--env.task", self.task)
        for name, lo, hi in (("image_size", 16, 1024), ("render_size", 16, 1024), ("episode_length", 1, 500)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"--env.{name} must be an int in [{lo}, {hi}], found {value!r}")
        self.check_global_camera()

        self.features, self.features_map = observation_features(
            self.image_size, self.wrist_enabled, len(self.action_names), len(self.state_names)
        )

    @property
    def package_name(self) -> str:
        return "lerobot_lpaf.envs"

    @property
    def gym_id(self) -> str:
        return METAWORLD_MV_ID

    @property
    def gym_kwargs(self) -> dict[str, Any]:
        return {
            "task": self.task,
            "image_size": self.image_size,
            "render_size": self.render_size,
            **self.global_camera_kwargs(),
            "wrist_enabled": self.wrist_enabled,
            "fast_render": self.fast_render,
            "episode_length": self.episode_length,
        }

    def sim_settings(self) -> dict[str, Any]:
        """LeRobot's gym settings (``gym.make(gym_id, **gym_kwargs)``, delta actions: MetaWorld's are hand
        displacements) with the state and action components named."""
        settings = super().sim_settings()
        settings.update(state_names=self.state_names, action_names=self.action_names)
        return settings

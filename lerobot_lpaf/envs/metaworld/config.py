"""LeRobot env config ``metaworld_mv`` (``--env.type=metaworld_mv``): a MetaWorld v3 task with our moved global
camera, built as ``gym.make("lerobot_lpaf/MetaWorldMV-v0", **gym_kwargs)`` through LeRobot's ``make_env``, e.g.::

    lerobot-eval --env.type=metaworld_mv --env.task=push-v3 --env.camera_azimuth=30 \
        --env.camera_azimuth_range=[-45,45] --env.camera_drift.azimuth=0.2 --policy.path=... --eval.n_episodes=20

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
from typing import Any

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_lpaf.envs.camera import (
    CameraDrift,
    CameraPose,
    PoseRanges,
    check_camera_drift,
    check_camera_range,
    check_camera_value,
    check_target_offset,
    check_target_offset_radius,
)
from lerobot_lpaf.envs.metaworld.spec import (
    ACTION_NAMES,
    CONTROL_HZ,
    DEFAULT_DISTANCE_M,
    DEFAULT_ELEVATION_DEG,
    DEFAULT_FOVY_DEG,
    MAX_PATH_LENGTH,
    STATE_NAMES,
)
from lerobot_lpaf.envs.metaworld.tasks import check_task

METAWORLD_MV_ID = "lerobot_lpaf/MetaWorldMV-v0"
GLOBAL_PIXELS = "pixels/global"
WRIST_PIXELS = "pixels/wrist"


@EnvConfig.register_subclass("metaworld_mv")
@dataclass
class MetaWorldMVEnvConfig(EnvConfig):
    """MetaWorld v3 (Sawyer arm, 50 tasks) with our moved global camera; 500 steps at 80 Hz."""

    # MetaWorld v3 task name (push-v3, reach-v3, pick-place-v3, door-open-v3, ...; one per env).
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
    # Global camera azimuth around its look-at point, degrees in [-360, 360]; 0 = facing the robot from across
    # the table (the robot at the far side of the picture), positive = counter-clockwise seen from above, 180 =
    # behind the robot.
    camera_azimuth: float = 0.0
    # Global camera elevation above the horizontal plane of the look-at point, degrees, in (0, 90).
    camera_elevation: float = DEFAULT_ELEVATION_DEG
    # Distance of the global camera from its look-at point, metres, in (0.4, 5].
    camera_distance: float = DEFAULT_DISTANCE_M
    # Vertical field of view of the global camera, degrees, in (5, 150).
    camera_fovy: float = DEFAULT_FOVY_DEG
    # Look-at point [x, y] in metres from (0, 0.7, 0.1), the middle of the Sawyer's workspace in MetaWorld's
    # world frame, each in [-0.25, 0.25]: x to the right of the azimuth-0 picture (world -x), y away from its
    # camera (world -y, towards the robot). The camera orbits this point; an offset moves the whole rig.
    camera_target_offset: tuple[float, float] = (0.0, 0.0)
    # Roll of the global camera about its line of sight, degrees in [-180, 180]; 0 = horizon level, positive
    # turns the camera counter-clockwise as seen from behind it (the picture turns clockwise).
    camera_roll: float = 0.0
    # Per-episode azimuth randomisation [lo, hi] in degrees, drawn uniformly from the episode seed; None = fixed.
    camera_azimuth_range: tuple[float, float] | None = None
    # Per-episode elevation randomisation [lo, hi] in degrees; None = fixed.
    camera_elevation_range: tuple[float, float] | None = None
    # Per-episode distance randomisation [lo, hi] in metres; None = fixed.
    camera_distance_range: tuple[float, float] | None = None
    # Per-episode fovy randomisation [lo, hi] in degrees; None = fixed.
    camera_fovy_range: tuple[float, float] | None = None
    # Per-episode look-at randomisation: a radius in metres; the look-at point is drawn uniformly over the disc
    # of that radius around camera_target_offset (which must stay within +-0.25 m); None = fixed.
    camera_target_offset_range: float | None = None
    # Per-episode roll randomisation [lo, hi] in degrees; None = fixed.
    camera_roll_range: tuple[float, float] | None = None
    # Drift of the global camera during an episode (all zero = none), as for our table tasks: after every env
    # step each pose parameter moves by camera_drift.<parameter>, a Gaussian random walk with that standard
    # deviation per step (kind=random_walk, deterministic given the episode seed) or a steady change
    # (kind=linear). E.g. --env.camera_drift.azimuth=0.3.
    camera_drift: CameraDrift = field(default_factory=CameraDrift)
    # Render the wrist camera (``observation.images.wrist``: MetaWorld's gripperPOV, not moved).
    wrist_enabled: bool = True
    # Render without shadows, multisampling and reflections (about 10x faster on a CPU); false: MetaWorld's
    # scene as shipped (4096 px shadow maps, 4x multisampling).
    fast_render: bool = True
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.task = check_task("--env.task", self.task)
        for name, lo, hi in (("image_size", 16, 1024), ("render_size", 16, 1024), ("episode_length", 1, 500)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"--env.{name} must be an int in [{lo}, {hi}], found {value!r}")
        for name, kind in (
            ("camera_azimuth", "azimuth_deg"),
            ("camera_elevation", "elevation_deg"),
            ("camera_distance", "distance_m"),
            ("camera_fovy", "fovy_deg"),
            ("camera_roll", "roll_deg"),
        ):
            check_camera_value(f"--env.{name}", kind, getattr(self, name))
            setattr(
                self,
                f"{name}_range",
                check_camera_range(f"--env.{name}_range", kind, getattr(self, f"{name}_range")),
            )
        self.camera_target_offset = check_target_offset(
            "--env.camera_target_offset", self.camera_target_offset
        )
        self.camera_target_offset_range = check_target_offset_radius(
            "--env.camera_target_offset_range", self.camera_target_offset_range, self.camera_target_offset
        )
        self.camera_drift = check_camera_drift("--env.camera_drift", self.camera_drift)

        image_shape = (self.image_size, self.image_size, 3)
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(len(ACTION_NAMES),)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(len(STATE_NAMES),)),
            GLOBAL_PIXELS: PolicyFeature(type=FeatureType.VISUAL, shape=image_shape),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE, GLOBAL_PIXELS: f"{OBS_IMAGES}.global"}
        if self.wrist_enabled:
            self.features[WRIST_PIXELS] = PolicyFeature(type=FeatureType.VISUAL, shape=image_shape)
            self.features_map[WRIST_PIXELS] = f"{OBS_IMAGES}.wrist"

    @property
    def camera_pose(self) -> CameraPose:
        """The (fixed part of the) global camera pose this config asks for."""
        return CameraPose(
            self.camera_azimuth,
            self.camera_elevation,
            self.camera_distance,
            self.camera_fovy,
            target_offset_m=self.camera_target_offset,
            roll_deg=self.camera_roll,
        )

    @property
    def camera_ranges(self) -> PoseRanges:
        """The per-episode randomisation this config asks for."""
        return PoseRanges(
            azimuth_deg=self.camera_azimuth_range,
            elevation_deg=self.camera_elevation_range,
            distance_m=self.camera_distance_range,
            fovy_deg=self.camera_fovy_range,
            roll_deg=self.camera_roll_range,
            target_offset_radius_m=self.camera_target_offset_range,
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
            "camera_azimuth": self.camera_azimuth,
            "camera_elevation": self.camera_elevation,
            "camera_distance": self.camera_distance,
            "camera_fovy": self.camera_fovy,
            "camera_target_offset": self.camera_target_offset,
            "camera_roll": self.camera_roll,
            "camera_azimuth_range": self.camera_azimuth_range,
            "camera_elevation_range": self.camera_elevation_range,
            "camera_distance_range": self.camera_distance_range,
            "camera_fovy_range": self.camera_fovy_range,
            "camera_target_offset_range": self.camera_target_offset_range,
            "camera_roll_range": self.camera_roll_range,
            "camera_drift": self.camera_drift,
            "wrist_enabled": self.wrist_enabled,
            "fast_render": self.fast_render,
            "episode_length": self.episode_length,
        }

    def sim_settings(self) -> dict[str, Any]:
        """LeRobot's gym settings (``gym.make(gym_id, **gym_kwargs)``, delta actions: MetaWorld's are hand
        displacements) with the state and action components named."""
        settings = super().sim_settings()
        settings.update(state_names=STATE_NAMES, action_names=ACTION_NAMES)
        return settings

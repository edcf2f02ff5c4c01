"""LeRobot env configs ``pusht3d`` and ``buttons3d`` (``--env.type=pusht3d`` in lerobot-eval / lerobot-train).

Both build ``gym.make("lerobot_lpaf/<task>", **gym_kwargs)`` through lerobot's ``make_env`` (sync or async
vector env). lerobot maps the observation ``pixels/global`` -> ``observation.images.global``,
``pixels/wrist`` -> ``observation.images.wrist``, ``agent_pos`` -> ``observation.state``.
The scene has the landmark behind the far wall by default (``--env.landmark=false``: the 4-fold-symmetric
table without it). Camera parameters are validated when the config is built, so a bad
``--env.camera_elevation=95`` fails at parse time with a message naming the field, the expected range and the
value found.

The global camera (see :mod:`lerobot_lpaf.envs.camera`): a fixed pose (``camera_azimuth``, ``_elevation``,
``_distance``, ``_fovy``, ``_target_offset``, ``_roll``), optional per-episode randomisation of each of them
(``camera_*_range``, drawn from the episode seed) and an optional drift during the episode
(``camera_drift.*``), e.g.::

    lerobot-eval --env.type=buttons3d --env.camera_azimuth=180 --env.camera_target_offset=[0.05,0] \
        --env.camera_roll=10 --env.camera_roll_range=[-15,15] --env.camera_target_offset_range=0.04 \
        --env.camera_drift.kind=random_walk --env.camera_drift.azimuth=0.3 ...

The appearance (see :mod:`lerobot_lpaf.envs.appearance`): lights, table / floor / wall colours and distractor
objects, fixed (``appearance.*``), drawn per episode from the episode seed (``appearance_ranges.*``, the same
field names, each a range ``[lo, hi]``; a colour's as ``[[r, g, b], [r, g, b]]``) and, for the lights,
drifting within the episode (``light_drift.*``), e.g.::

    lerobot-eval --env.type=pusht3d --env.appearance.light_intensity=0.6 --env.appearance.table_rgb=[0.8,0.7,0.6] \
        --env.appearance_ranges.light_azimuth_deg=[-90,90] --env.appearance_ranges.n_distractors=[0,4] \
        --env.appearance_ranges.table_rgb=[[0.5,0.5,0.5],[1,1,1]] --env.light_drift.light_intensity=0.02 ...

At their defaults the scene is today's, byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_lpaf.envs.appearance import (
    Appearance,
    AppearanceRanges,
    LightDrift,
    check_appearance,
    check_appearance_ranges,
    check_light_drift,
)
from lerobot_lpaf.envs.camera import (
    DEFAULT_DISTANCE_M,
    DEFAULT_ELEVATION_DEG,
    DEFAULT_FOVY_DEG,
    DEFAULT_WRIST_FOVY_DEG,
    CameraDrift,
    CameraPose,
    PoseRanges,
    check_camera_drift,
    check_camera_range,
    check_camera_value,
    check_target_offset,
    check_target_offset_radius,
)

# The appearance fields of the env configs at the value that is the scene from before they existed (their
# defaults): tools that key stored results or recordings on the env config's fields can leave them out there.
APPEARANCE_NEUTRAL_ENV_VALUES = {
    "appearance": Appearance(),
    "appearance_ranges": AppearanceRanges(),
    "light_drift": LightDrift(),
}

GLOBAL_PIXELS = "pixels/global"
WRIST_PIXELS = "pixels/wrist"


@dataclass
class TableTopEnvConfig(EnvConfig):
    """Fields shared by the lerobot-lpaf table tasks (not registered itself)."""

    # Gymnasium task name under the ``lerobot_lpaf/`` namespace.
    task: str | None = None
    # Control rate (Hz): one env step = 20 physics steps of 5 ms.
    fps: int = 10
    # Time limit in env steps (gymnasium TimeLimit, ``max_episode_steps``).
    episode_length: int = 300
    # Side of the square observation images (global and wrist), pixels.
    image_size: int = 96
    # Side of ``render()`` frames (videos written by lerobot-eval), pixels.
    render_size: int = 256
    # Global camera azimuth around its look-at point, degrees in [-360, 360] (the full circle either way);
    # 0 = reference view (camera in front of the table), positive = counter-clockwise seen from above,
    # 180 = behind the table.
    camera_azimuth: float = 0.0
    # Global camera elevation above the table plane, degrees, in (0, 90).
    camera_elevation: float = DEFAULT_ELEVATION_DEG
    # Distance of the global camera from its look-at point, metres, in (0.4, 5].
    camera_distance: float = DEFAULT_DISTANCE_M
    # Vertical field of view of the global camera, degrees, in (5, 150).
    camera_fovy: float = DEFAULT_FOVY_DEG
    # Look-at point of the global camera on the table, [x, y] metres from the table centre (x to the right of
    # the reference view, y away from it), each in [-0.25, 0.25]. The camera orbits this point as it orbits
    # the centre at [0, 0] (MuJoCo's free-camera convention): an offset moves the whole rig, so the table
    # shifts in the image.
    camera_target_offset: tuple[float, float] = (0.0, 0.0)
    # Roll of the global camera about its line of sight, degrees in [-180, 180]; 0 = image x axis horizontal,
    # positive turns the camera counter-clockwise as seen from behind it (the picture turns clockwise).
    camera_roll: float = 0.0
    # Vertical field of view of the wrist camera (rides on the pusher, looks ahead and down), degrees.
    wrist_fovy: float = DEFAULT_WRIST_FOVY_DEG
    # Render the wrist camera (``observation.images.wrist``).
    wrist_enabled: bool = True
    # Give the far wall another colour and put a block behind it (where a robot's base would stand) so that the
    # global camera's azimuth can be told from its image: the default, the scene of the headline results.
    # false: the 4-fold-symmetric table (four equal walls), which looks the same from azimuths 90 degrees apart
    # (measured by examples/probe_view_symmetry.py; the default before the landmark became it).
    landmark: bool = True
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
    # Drift of the global camera during an episode (all zero = none): after every env step each pose
    # parameter moves by camera_drift.<parameter>, a Gaussian random walk with that standard deviation per
    # step (kind=random_walk, deterministic given the episode seed) or a steady change (kind=linear). E.g.
    # --env.camera_drift.azimuth=0.3 drifts the azimuth by about 0.3 * sqrt(steps) degrees.
    camera_drift: CameraDrift = field(default_factory=CameraDrift)
    # Appearance of the scene (lerobot_lpaf.envs.appearance.Appearance): headlight and directional light
    # (intensity factor, colour, direction), table / floor / wall colours, number of distractor objects.
    # E.g. --env.appearance.light_intensity=0.5 --env.appearance.wall_rgb=[0.2,0.3,0.6]
    # --env.appearance.n_distractors=3. Default: today's scene.
    appearance: Appearance = field(default_factory=Appearance)
    # Per-episode ranges of the appearance fields, drawn from the episode seed (independently of the task and the
    # camera), e.g. --env.appearance_ranges.light_intensity=[0.4,1.5]
    # --env.appearance_ranges.floor_rgb=[[0,0,0],[1,1,1]] --env.appearance_ranges.n_distractors=[0,5].
    appearance_ranges: AppearanceRanges = field(default_factory=AppearanceRanges)
    # Change of the lights during an episode (all zero = none), like camera_drift: a Gaussian random walk per
    # step (kind=random_walk) or a steady change (kind=linear), e.g. --env.light_drift.light_intensity=0.02
    # --env.light_drift.light_azimuth_deg=1.
    light_drift: LightDrift = field(default_factory=LightDrift)
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if (
            isinstance(self.image_size, bool)
            or not isinstance(self.image_size, int)
            or not (16 <= self.image_size <= 1024)
        ):
            raise ValueError(
                f"--env.image_size must be an int in [16, 1024] pixels, found {self.image_size!r}"
            )
        if (
            isinstance(self.episode_length, bool)
            or not isinstance(self.episode_length, int)
            or self.episode_length < 1
        ):
            raise ValueError(f"--env.episode_length must be a positive int, found {self.episode_length!r}")
        # The same checks (and ranges) as CameraPose, with messages naming the --env field.
        for name, kind in (
            ("camera_azimuth", "azimuth_deg"),
            ("camera_elevation", "elevation_deg"),
            ("camera_distance", "distance_m"),
            ("camera_fovy", "fovy_deg"),
            ("camera_roll", "roll_deg"),
        ):
            check_camera_value(f"--env.{name}", kind, getattr(self, name))
            bounds = check_camera_range(f"--env.{name}_range", kind, getattr(self, f"{name}_range"))
            setattr(self, f"{name}_range", bounds)
        self.camera_target_offset = check_target_offset(
            "--env.camera_target_offset", self.camera_target_offset
        )
        self.camera_target_offset_range = check_target_offset_radius(
            "--env.camera_target_offset_range", self.camera_target_offset_range, self.camera_target_offset
        )
        self.camera_drift = check_camera_drift("--env.camera_drift", self.camera_drift)
        check_camera_value("--env.wrist_fovy", "fovy_deg", self.wrist_fovy)
        self.appearance = check_appearance("--env.appearance", self.appearance)
        self.appearance_ranges = check_appearance_ranges("--env.appearance_ranges", self.appearance_ranges)
        self.light_drift = check_light_drift("--env.light_drift", self.light_drift)

        image_shape = (self.image_size, self.image_size, 3)
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(2,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(2,)),
            GLOBAL_PIXELS: PolicyFeature(type=FeatureType.VISUAL, shape=image_shape),
        }
        self.features_map = {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            GLOBAL_PIXELS: f"{OBS_IMAGES}.global",
        }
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
        """The per-episode randomisation this config asks for (``PoseRanges.sample(camera_pose, seed)`` is the
        pose of the episode of seed ``seed``)."""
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
        return f"lerobot_lpaf/{self.task}"

    @property
    def gym_kwargs(self) -> dict:
        return {
            "image_size": self.image_size,
            "render_size": self.render_size,
            "camera_azimuth": self.camera_azimuth,
            "camera_elevation": self.camera_elevation,
            "camera_distance": self.camera_distance,
            "camera_fovy": self.camera_fovy,
            "wrist_fovy": self.wrist_fovy,
            "wrist_enabled": self.wrist_enabled,
            "landmark": self.landmark,
            "camera_azimuth_range": self.camera_azimuth_range,
            "camera_elevation_range": self.camera_elevation_range,
            "camera_distance_range": self.camera_distance_range,
            "camera_fovy_range": self.camera_fovy_range,
            "camera_target_offset": self.camera_target_offset,
            "camera_roll": self.camera_roll,
            "camera_target_offset_range": self.camera_target_offset_range,
            "camera_roll_range": self.camera_roll_range,
            "camera_drift": self.camera_drift,
            "appearance": self.appearance,
            "appearance_ranges": self.appearance_ranges,
            "light_drift": self.light_drift,
            "episode_length": self.episode_length,
        }


@EnvConfig.register_subclass("pusht3d")
@dataclass
class PushT3DEnvConfig(TableTopEnvConfig):
    """PushT-3D (gym-pusht in MuJoCo): push the T block onto the goal; 300 steps at 10 Hz."""

    task: str | None = "PushT3D-v0"
    episode_length: int = 300


@EnvConfig.register_subclass("buttons3d")
@dataclass
class Buttons3DEnvConfig(TableTopEnvConfig):
    """Buttons-3D: press the coloured button named in the instruction; 60 steps at 10 Hz."""

    task: str | None = "Buttons3D-v0"
    episode_length: int = 60
    # Number of coloured buttons on the table each episode (2..6).
    n_buttons: int = 3
    # None: each episode names a random one of its buttons. A colour (red, green, blue or yellow): that button is
    # on the table and named in every episode, the task for policies without an instruction input (ACT,
    # Diffusion Policy); record their data with lpaf-record --target-color.
    target_color: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if (
            isinstance(self.n_buttons, bool)
            or not isinstance(self.n_buttons, int)
            or not 2 <= self.n_buttons <= 6
        ):
            raise ValueError(
                f"--env (buttons3d) n_buttons must be an int in [2, 6], found {self.n_buttons!r}"
            )
        from lerobot_lpaf.envs.buttons3d import DEFAULT_COLORS  # the sim (and MuJoCo) only when one is built

        if self.target_color is not None and self.target_color not in DEFAULT_COLORS:
            raise ValueError(
                f"--env (buttons3d) target_color must be one of {list(DEFAULT_COLORS)} (or unset: a random "
                f"button each episode), found {self.target_color!r}"
            )

    @property
    def gym_kwargs(self) -> dict:
        kwargs = {**super().gym_kwargs, "n_buttons": self.n_buttons}
        if self.target_color is not None:
            kwargs["target_color"] = self.target_color
        return kwargs


def _first_line(text: str | None) -> str:
    return (text or "").strip().splitlines()[0] if (text or "").strip() else ""


# The env types of lerobot_lpaf (``--env.type``, ``lpaf-record --task``, ``lpaf-reproduce --task``) -> what each
# task is: the first line of its config's docstring, so that a task registered above is listed with it.
TASKS: dict[str, str] = {
    name: _first_line(cls.__doc__)
    for name, cls in EnvConfig.get_known_choices().items()
    if issubclass(cls, TableTopEnvConfig)
}

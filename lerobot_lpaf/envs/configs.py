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
from typing import ClassVar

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
from lerobot_lpaf.envs.camera import DEFAULT_WRIST_FOVY_DEG, check_camera_value
from lerobot_lpaf.envs.camera_rig import GlobalCameraFields

# The appearance fields of the env configs at the value that is the scene from before they existed (their
# defaults): tools that key stored results or recordings on the env config's fields can leave them out there.
APPEARANCE_NEUTRAL_ENV_VALUES = {
    "appearance": Appearance(),
    "appearance_ranges": AppearanceRanges(),
    "light_drift": LightDrift(),
}

GLOBAL_PIXELS = "pixels/global"
# observation.state and action of the table tasks (2 each): the pusher position and its absolute target, gym-pusht
# pixels.
TABLE_STATE_NAMES = ("x", "y")
TABLE_ACTION_NAMES = ("x", "y")
WRIST_PIXELS = "pixels/wrist"


def observation_features(
    image_size: int, wrist_enabled: bool, action_dim: int, state_dim: int
) -> tuple[dict[str, PolicyFeature], dict[str, str]]:
    """An env config's ``features`` and ``features_map`` (what LeRobot's ``make_env`` and processors read): the
    action (``action_dim``), the state ``agent_pos`` (``state_dim``, -> ``observation.state``), the global
    camera's pixels and, with ``wrist_enabled``, the wrist camera's (square images of side ``image_size``, ->
    ``observation.images.global`` / ``.wrist``)."""
    shape = (image_size, image_size, 3)
    features = {
        ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,)),
        "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(state_dim,)),
        GLOBAL_PIXELS: PolicyFeature(type=FeatureType.VISUAL, shape=shape),
    }
    features_map = {ACTION: ACTION, "agent_pos": OBS_STATE, GLOBAL_PIXELS: f"{OBS_IMAGES}.global"}
    if wrist_enabled:
        features[WRIST_PIXELS] = PolicyFeature(type=FeatureType.VISUAL, shape=shape)
        features_map[WRIST_PIXELS] = f"{OBS_IMAGES}.wrist"
    return features, features_map


@dataclass
class TableTopEnvConfig(GlobalCameraFields, EnvConfig):
    """Fields shared by the lerobot-lpaf table tasks (not registered itself).

    The global camera (``camera_*``, :class:`~lerobot_lpaf.envs.camera_rig.GlobalCameraFields`): azimuth 0 is
    the reference view, the camera in front of the table (180 = behind it); the look-at point is on the table,
    ``camera_target_offset`` metres from the table centre (x to the right of the reference view, y away from
    it); elevation is above the table plane.
    """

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
    # Vertical field of view of the wrist camera (rides on the pusher, looks ahead and down), degrees.
    wrist_fovy: float = DEFAULT_WRIST_FOVY_DEG
    # Render the wrist camera (``observation.images.wrist``).
    wrist_enabled: bool = True
    # Give the far wall another colour and put a block behind it (where a robot's base would stand) so that the
    # global camera's azimuth can be told from its image: the default, the scene of the headline results.
    # false: the 4-fold-symmetric table (four equal walls), which looks the same from azimuths 90 degrees apart
    # (measured by examples/probe_view_symmetry.py; the default before the landmark became it).
    landmark: bool = True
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
    # The components of observation.state and action (their sizes are the features'; lpaf-record names them).
    state_names: ClassVar[tuple[str, ...]] = TABLE_STATE_NAMES
    action_names: ClassVar[tuple[str, ...]] = TABLE_ACTION_NAMES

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
        self.check_global_camera()
        check_camera_value("--env.wrist_fovy", "fovy_deg", self.wrist_fovy)
        self.appearance = check_appearance("--env.appearance", self.appearance)
        self.appearance_ranges = check_appearance_ranges("--env.appearance_ranges", self.appearance_ranges)
        self.light_drift = check_light_drift("--env.light_drift", self.light_drift)

        self.features, self.features_map = observation_features(
            self.image_size, self.wrist_enabled, len(self.action_names), len(self.state_names)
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
            **self.global_camera_kwargs(),
            "wrist_fovy": self.wrist_fovy,
            "wrist_enabled": self.wrist_enabled,
            "landmark": self.landmark,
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


def first_doc_line(cls: type) -> str:
    """What an env config is: the first line of its docstring ("" without one)."""
    text = (cls.__doc__ or "").strip()
    return text.splitlines()[0] if text else ""


# The env types of lerobot_lpaf (``--env.type``, ``lpaf-record --task``, ``lpaf-reproduce --task``) -> what each
# task is: the first line of its config's docstring, so that a task registered above is listed with it.
TASKS: dict[str, str] = {
    name: first_doc_line(cls)
    for name, cls in EnvConfig.get_known_choices().items()
    if issubclass(cls, TableTopEnvConfig)
}

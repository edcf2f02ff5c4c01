"""What shapes the data ``lpaf-record`` records: the tasks it records, stream names, the recording settings, the
env built from them, the LeRobot features and the camera metadata of every stream."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from lerobot_lpaf.envs.appearance import Appearance, AppearanceSpec
from lerobot_lpaf.multiview.camera_meta import CameraStreamMeta

if TYPE_CHECKING:
    from lerobot.envs.configs import EnvConfig

    from lerobot_lpaf.envs.camera import CameraPose, PoseSpace

REFERENCE_KEY = "observation.images.global"
WRIST_KEY = "observation.images.wrist"


@functools.cache
def record_tasks() -> dict[str, str]:
    """The env types ``lpaf-record --task`` records, those with a scripted expert
    (:data:`lerobot_lpaf.envs.experts.EXPERTS`: pusht3d, buttons3d, metaworld_mv) -> what each is (the first
    line of its env config's docstring). Imports the experts (and mujoco), not metaworld."""
    from lerobot.envs.configs import EnvConfig

    from lerobot_lpaf.envs.configs import first_doc_line
    from lerobot_lpaf.envs.experts import EXPERTS

    return {name: first_doc_line(EnvConfig.get_choice_class(name)) for name in EXPERTS}


# The env config fields lpaf-record's options set -> the option (what --help, --append and errors name; the
# other fields of a config are its own settings, compared on --append as "env ... (not a flag)"). ``task`` is
# fixed by --task for the table tasks (their env type is their task), chosen with --metaworld-task for MetaWorld.
ENV_FIELD_OPTIONS: dict[str, str] = {
    "type": "--task",
    "task": "--metaworld-task",
    "image_size": "--image-size",
    "camera_azimuth": "--reference-azimuth",
    "camera_elevation": "--elevation",
    "camera_distance": "--distance",
    "camera_fovy": "--fovy",
    "wrist_enabled": "--no-wrist",
    "wrist_fovy": "--wrist-fovy",
    "landmark": "--landmark / --no-landmark",
    "episode_length": "--max-steps",
    "target_color": "--target-color",
    "appearance": "--appearance",
    "appearance_ranges": "--appearance",
    "light_drift": "--appearance",
}


def env_config_class(task: str) -> type[EnvConfig]:
    """The LeRobot env config class of env type ``task`` (its fields' defaults are the env's)."""
    from lerobot.envs.configs import EnvConfig

    import lerobot_lpaf.envs  # noqa: F401  (registers the env configs and gym ids)

    return EnvConfig.get_choice_class(task)


def env_config_fields(task: str) -> set[str]:
    """The field names of env type ``task``'s config."""
    import dataclasses

    return {f.name for f in dataclasses.fields(env_config_class(task))}


def aux_stream_key(azimuth_deg: float) -> str:
    """Feature key of an auxiliary global camera: ``observation.images.global_{p|m}{abs(angle):g}`` with any
    ``.`` replaced by ``_`` (45 -> ``global_p45``, -90 -> ``global_m90``, 22.5 -> ``global_p22_5``)."""
    sign = "m" if azimuth_deg < 0 else "p"
    return f"{REFERENCE_KEY}_{sign}" + f"{abs(azimuth_deg):g}".replace(".", "_")


@dataclass
class RecordSettings:
    """Everything that shapes the recorded data (stored in ``meta/lpaf_record.json``)."""

    task: str
    image_size: tuple[int, int]
    reference_azimuth_deg: float
    aux_azimuths_deg: list[float]
    elevation_deg: float
    distance_m: float
    fovy_deg: float
    wrist: bool
    wrist_fovy_deg: float | None
    max_steps: int | None
    # The scene with the landmark behind the far wall (the default); False: the 4-fold-symmetric table; None: a
    # task without one (metaworld_mv).
    landmark: bool | None = True
    # Auxiliary cameras at any pose (--aux-camera): stream key -> its pose, fixed or with ranges drawn per episode.
    aux_cameras: dict[str, PoseSpace] = field(default_factory=dict)
    # buttons3d: the colour named in every episode (--target-color), for policies without an instruction input;
    # None: a random button of each episode.
    target_color: str | None = None
    # The scene's appearance (--appearance): fixed, drawn per episode from ranges, drifting; default: today's.
    appearance: AppearanceSpec = field(default_factory=AppearanceSpec)
    # Settings of the scripted expert (--expert-option NAME=VALUE): name -> value; default: the expert's own.
    expert_options: dict[str, float] = field(default_factory=dict)
    # metaworld_mv: the MetaWorld v3 task (--metaworld-task, the env config's task field, e.g. push-v3); None for
    # the table tasks, whose env type is their task.
    metaworld_task: str | None = None

    def episode_appearance(self, episode_seed: int) -> Appearance | None:
        """The appearance episode ``episode_seed`` starts with when it is drawn per episode (``--appearance``
        with ranges; what the env draws at reset); None when every episode has the same."""
        spec = self.appearance
        return spec.ranges.sample(spec.appearance, episode_seed) if spec.ranges.any else None

    def fixed_aux_poses(self) -> dict[str, CameraPose]:
        """The auxiliary cameras whose pose is the same in every episode (``--aux-azimuths`` at the reference
        camera's elevation, distance and fovy; ``--aux-camera`` without ranges): stream key -> pose."""
        from lerobot_lpaf.envs.camera import CameraPose

        poses = {
            aux_stream_key(a): CameraPose(a, self.elevation_deg, self.distance_m, self.fovy_deg)
            for a in self.aux_azimuths_deg
        }
        poses.update({k: space.pose() for k, space in self.aux_cameras.items() if space.fixed})
        return poses

    def episode_aux_poses(self, episode_seed: int) -> dict[str, CameraPose]:
        """The auxiliary cameras whose pose is drawn per episode: stream key -> its pose in episode
        ``episode_seed`` (:meth:`~lerobot_lpaf.envs.camera.PoseSpace.draw`)."""
        return {k: space.draw(episode_seed, k) for k, space in self.aux_cameras.items() if not space.fixed}


def make_env_config(settings: RecordSettings) -> EnvConfig:
    """The task's LeRobot env config with the fields the recorder's options set (validated by the config:
    ValueError naming the ``--env`` field, its range and the value found)."""
    return env_config_class(settings.task)(**env_config_kwargs(settings))


def make_env(settings: RecordSettings):
    """Build the task's gymnasium env through its LeRobot env config (same kwargs as lerobot-eval); returns
    (env, env config)."""
    import gymnasium as gym

    cfg = make_env_config(settings)
    env = gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)
    return env, cfg


def env_config_kwargs(settings: RecordSettings) -> dict[str, Any]:
    """The env config fields the recorder's options set (those of every task, then the ones a setting that is
    not None sets: the table tasks' landmark, wrist field of view, target colour and appearance, metaworld_mv's
    task; ``lpaf-record`` refuses the options a task does not take, :data:`~.args.TASK_OPTIONS`)."""
    kwargs: dict[str, Any] = {
        "image_size": settings.image_size[0],
        "camera_azimuth": settings.reference_azimuth_deg,
        "camera_elevation": settings.elevation_deg,
        "camera_distance": settings.distance_m,
        "camera_fovy": settings.fovy_deg,
        "wrist_enabled": settings.wrist,
    }
    if settings.metaworld_task is not None:
        kwargs["task"] = settings.metaworld_task
    if settings.landmark is not None:
        kwargs["landmark"] = settings.landmark
    if settings.wrist_fovy_deg is not None:
        kwargs["wrist_fovy"] = settings.wrist_fovy_deg
    if settings.max_steps is not None:
        kwargs["episode_length"] = settings.max_steps
    if settings.target_color is not None:
        kwargs["target_color"] = settings.target_color
    if not settings.appearance.is_default:
        kwargs.update(settings.appearance.env_config_kwargs())
    return kwargs


def build_features(settings: RecordSettings, env_cfg: EnvConfig, use_videos: bool = False) -> dict[str, dict]:
    """LeRobotDataset feature spec: camera streams (H, W, 3) as ``image`` or ``video``, then state and action
    with the sizes of the env config's features (``agent_pos``, ``action``) and the names of its
    ``state_names`` / ``action_names`` (the table tasks' x, y; MetaWorld's hand x, y, z and gripper)."""
    from lerobot.utils.constants import ACTION

    h, w = settings.image_size
    image = {
        "dtype": "video" if use_videos else "image",
        "shape": (h, w, 3),
        "names": ["height", "width", "channels"],
    }
    features: dict[str, dict] = {REFERENCE_KEY: dict(image)}
    for key in [*(aux_stream_key(a) for a in settings.aux_azimuths_deg), *settings.aux_cameras]:
        features[key] = dict(image)
    if settings.wrist:
        features[WRIST_KEY] = dict(image)
    for key, env_key, names in (
        ("observation.state", "agent_pos", env_cfg.state_names),
        ("action", ACTION, env_cfg.action_names),
    ):
        shape = tuple(env_cfg.features[env_key].shape)
        if shape != (len(names),):  # a config whose names and features disagree is a bug in the config
            raise ValueError(
                f"env config {env_cfg.type}: expected {len(names)} components of {env_key} (its names {names}), "
                f"found the feature shape {shape}"
            )
        features[key] = {"dtype": "float32", "shape": shape, "names": list(names)}
    return features


def aux_camera_meta(space: PoseSpace) -> CameraStreamMeta:
    """The ``lpaf_cameras.json`` entry of an ``--aux-camera`` stream: its whole pose when fixed; else its fixed
    parameters, None for the ranged ones, whose ranges are in ``ranges`` (``per_episode_pose``)."""
    if space.fixed:
        p = space.pose()
        return CameraStreamMeta(
            role="auxiliary",
            azimuth_deg=p.azimuth_deg,
            elevation_deg=p.elevation_deg,
            distance_m=p.distance_m,
            fovy_deg=p.fovy_deg,
            target_offset_m=p.target_offset_m,
            roll_deg=p.roll_deg,
        )
    ranged = space.ranged

    def fixed(name: str) -> Any:
        return None if name in ranged else getattr(space, name)

    return CameraStreamMeta(
        role="auxiliary",
        azimuth_deg=fixed("azimuth_deg"),
        elevation_deg=fixed("elevation_deg"),
        distance_m=fixed("distance_m"),
        fovy_deg=fixed("fovy_deg"),
        target_offset_m=fixed("target_offset_m"),
        roll_deg=fixed("roll_deg"),
        per_episode_pose=True,
        ranges=space.ranges(),
    )


def camera_streams(settings: RecordSettings, wrist_fovy: float | None) -> dict[str, CameraStreamMeta]:
    """The ``lpaf_cameras.json`` entry of every recorded stream: role and pose."""
    pose = {
        "elevation_deg": settings.elevation_deg,
        "distance_m": settings.distance_m,
        "fovy_deg": settings.fovy_deg,
    }
    out = {
        REFERENCE_KEY: CameraStreamMeta(role="reference", azimuth_deg=settings.reference_azimuth_deg, **pose)
    }
    for a in settings.aux_azimuths_deg:
        out[aux_stream_key(a)] = CameraStreamMeta(role="auxiliary", azimuth_deg=a, **pose)
    for key, space in settings.aux_cameras.items():
        out[key] = aux_camera_meta(space)
    if settings.wrist:
        out[WRIST_KEY] = CameraStreamMeta(role="wrist", fovy_deg=wrist_fovy)
    return out

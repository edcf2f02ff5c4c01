"""What shapes the data ``lpaf-record`` records: stream names, the recording settings, the env built from them,
the LeRobot features and the camera metadata of every stream."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from lerobot_lpaf.envs.appearance import Appearance, AppearanceSpec
from lerobot_lpaf.envs.configs import TASKS  # noqa: F401  (env type -> what the task is; lpaf-record --task)
from lerobot_lpaf.multiview.camera_meta import CameraStreamMeta

if TYPE_CHECKING:
    from lerobot_lpaf.envs.camera import CameraPose, PoseSpace

FPS = 10
REFERENCE_KEY = "observation.images.global"
WRIST_KEY = "observation.images.wrist"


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
    # The scene with the landmark behind the far wall (the default); False: the 4-fold-symmetric table.
    landmark: bool = True
    # Auxiliary cameras at any pose (--aux-camera): stream key -> its pose, fixed or with ranges drawn per episode.
    aux_cameras: dict[str, PoseSpace] = field(default_factory=dict)
    # buttons3d: the colour named in every episode (--target-color), for policies without an instruction input;
    # None: a random button of each episode.
    target_color: str | None = None
    # The scene's appearance (--appearance): fixed, drawn per episode from ranges, drifting; default: today's.
    appearance: AppearanceSpec = field(default_factory=AppearanceSpec)
    # Settings of the scripted expert (--expert-option NAME=VALUE): name -> value; default: the expert's own.
    expert_options: dict[str, float] = field(default_factory=dict)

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


def make_env(settings: RecordSettings):
    """Build the task's gymnasium env through its LeRobot env config (same kwargs as lerobot-eval)."""
    import gymnasium as gym
    from lerobot.envs.configs import EnvConfig

    import lerobot_lpaf.envs  # noqa: F401  (registers the env configs and gym ids)

    cls = EnvConfig.get_choice_class(settings.task)
    cfg = cls(**env_config_kwargs(settings))
    env = gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)
    return env, cfg


def env_config_kwargs(settings: RecordSettings) -> dict[str, Any]:
    """The env config fields (``lerobot_lpaf.envs.configs.TableTopEnvConfig``) the recorder's options set."""
    kwargs: dict[str, Any] = {
        "image_size": settings.image_size[0],
        "camera_azimuth": settings.reference_azimuth_deg,
        "camera_elevation": settings.elevation_deg,
        "camera_distance": settings.distance_m,
        "camera_fovy": settings.fovy_deg,
        "wrist_enabled": settings.wrist,
        "landmark": settings.landmark,
    }
    if settings.wrist_fovy_deg is not None:
        kwargs["wrist_fovy"] = settings.wrist_fovy_deg
    if settings.max_steps is not None:
        kwargs["episode_length"] = settings.max_steps
    if settings.target_color is not None:
        kwargs["target_color"] = settings.target_color
    if not settings.appearance.is_default:
        kwargs.update(settings.appearance.env_config_kwargs())
    return kwargs


def build_features(
    settings: RecordSettings, use_videos: bool = False, state_dim: int = 2, action_dim: int = 2
) -> dict[str, dict]:
    """LeRobotDataset feature spec: camera streams (H, W, 3) as ``image`` or ``video``, state and action."""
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
    features["observation.state"] = {"dtype": "float32", "shape": (state_dim,), "names": ["x", "y"]}
    features["action"] = {"dtype": "float32", "shape": (action_dim,), "names": ["x", "y"]}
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

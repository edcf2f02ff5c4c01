"""Common gymnasium behaviour of the moved-camera table tasks (PushT-3D, Buttons-3D).

Observation (BRIEF contract)::

    {"pixels": {"global": uint8 (H, W, 3), "wrist": uint8 (H, W, 3)},   # "wrist" absent if disabled
     "agent_pos": float32 (2,)}                                          # pusher centre, gym-pusht px

Action: float32 (2,), the pusher's absolute target position in gym-pusht pixels (0..512). ``info`` always has
``is_success`` (bool) and ``task`` (the instruction, also ``env.unwrapped.task_description``).

Determinism: every episode has an integer ``episode_seed`` (the ``seed`` given to ``reset``, or one drawn from
the env's generator otherwise); the initial state, the per-episode camera sample, the camera's drift during the
episode, the per-episode appearance, its distractors and the light drift derive only from it (each from its own
generator), so the same seed gives the same episode and the same frames.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_lpaf.envs._gl import mujoco
from lerobot_lpaf.envs.appearance import (
    Appearance,
    AppearanceRanges,
    AppearanceRig,
    Distractor,
    LightDrift,
    check_appearance,
    check_appearance_ranges,
    check_light_drift,
    distractor_slots,
    drift_appearance,
    light_drift_rng,
    place_distractors,
)
from lerobot_lpaf.envs.camera import (
    DEFAULT_DISTANCE_M,
    DEFAULT_ELEVATION_DEG,
    DEFAULT_FOVY_DEG,
    CameraDrift,
    CameraPose,
    check_camera_value,
)
from lerobot_lpaf.envs.camera_rig import GlobalCameraRig, render_pose_views
from lerobot_lpaf.envs.scene import (
    CONTROL_HZ,
    DEFAULT_WRIST_FOVY_DEG,
    GLOBAL_CAMERA,
    LANDMARK_RGBA,
    PUSHER_RADIUS_M,
    PUSHER_RGBA,
    PX_PER_M,
    WORKSPACE_PX,
    WRIST_CAMERA,
    TableScene,
    WristCameraSpec,
)

OBS_TYPES = ("pixels_agent_pos", "pixels", "state")


class TableTopEnv(gym.Env):
    """Base class: scene, cameras, observation/action spaces, seeding, rendering.

    Subclasses define ``_objects_xml()``, ``_reset_task(episode_seed)``, ``_evaluate()`` and
    ``task_description``.

    Args:
        image_size: side of the square observation images, pixels (default 96).
        camera_azimuth, camera_elevation, camera_distance, camera_fovy, camera_roll: global camera pose
            (see :class:`~lerobot_lpaf.envs.camera.CameraPose`); degrees / metres.
        camera_target_offset: the camera's look-at point ``(x, y)`` on the table, metres from its centre.
        wrist_fovy: vertical field of view of the wrist camera, degrees.
        wrist_enabled: include the wrist camera (``pixels["wrist"]``).
        landmark: give the far wall another colour and put a block behind it (where a robot's base would
            stand), so that the global camera's azimuth can be told from its image (the default); False: the
            4-fold-symmetric table, which looks the same from azimuths 90 degrees apart.
        camera_azimuth_range, camera_elevation_range, camera_distance_range, camera_fovy_range,
            camera_roll_range: optional ``(lo, hi)``; when given, that parameter is drawn uniformly per episode
            from the episode seed (augmentation baselines, random remounts) instead of the fixed value.
        camera_target_offset_range: optional radius in metres; when given, the look-at point is drawn per
            episode uniformly over the disc of that radius around ``camera_target_offset``
            (see :class:`~lerobot_lpaf.envs.camera.PoseRanges`).
        camera_drift: optional :class:`~lerobot_lpaf.envs.camera.CameraDrift` (or a dict of its fields): the
            pose moves after every step, deterministically given the episode seed. None / all zero: fixed.
        appearance: optional :class:`~lerobot_lpaf.envs.appearance.Appearance` (or a dict of its fields): lights,
            table / floor / wall colours and the number of distractor objects; None: today's scene.
        appearance_ranges: optional :class:`~lerobot_lpaf.envs.appearance.AppearanceRanges` (or a dict): fields
            drawn per episode from the episode seed instead of the fixed appearance.
        light_drift: optional :class:`~lerobot_lpaf.envs.appearance.LightDrift` (or a dict): the lights change
            after every step, deterministically given the episode seed. None / all zero: fixed lights.
            With the default appearance, no ranges and no drift the env never writes the scene's lights or
            colours and has no distractor geoms: it renders exactly as before the appearance axis existed.
        render_size: side of the ``render()`` image (global camera), pixels; default max(256, image_size).
        render_mode: only "rgb_array".
        episode_length: time limit in steps (the episode is truncated after it); default the task's
            ``default_episode_length``. The env enforces it itself, so ``gym.make`` returns the env unwrapped
            and LeRobot's vector env can read ``task_description`` from it.
        obs_type: ``pixels_agent_pos`` (default: images and pusher position), ``pixels`` (images only) or
            ``state`` (pusher position only), as in gym-pusht.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}
    default_episode_length: int = 300
    pusher_rgba: tuple[float, float, float, float] = PUSHER_RGBA
    # Colour of the landmark (far wall and the block behind it): one no object of the task has.
    landmark_rgba: tuple[float, float, float, float] = LANDMARK_RGBA

    def __init__(
        self,
        image_size: int = 96,
        camera_azimuth: float = 0.0,
        camera_elevation: float = DEFAULT_ELEVATION_DEG,
        camera_distance: float = DEFAULT_DISTANCE_M,
        camera_fovy: float = DEFAULT_FOVY_DEG,
        wrist_fovy: float = DEFAULT_WRIST_FOVY_DEG,
        wrist_enabled: bool = True,
        landmark: bool = True,
        camera_azimuth_range: tuple[float, float] | None = None,
        camera_elevation_range: tuple[float, float] | None = None,
        camera_distance_range: tuple[float, float] | None = None,
        camera_fovy_range: tuple[float, float] | None = None,
        camera_target_offset: tuple[float, float] = (0.0, 0.0),
        camera_roll: float = 0.0,
        camera_target_offset_range: float | None = None,
        camera_roll_range: tuple[float, float] | None = None,
        camera_drift: CameraDrift | dict | None = None,
        appearance: Appearance | dict | None = None,
        appearance_ranges: AppearanceRanges | dict | None = None,
        light_drift: LightDrift | dict | None = None,
        render_size: int | None = None,
        render_mode: str | None = "rgb_array",
        episode_length: int | None = None,
        obs_type: str = "pixels_agent_pos",
    ) -> None:
        super().__init__()
        name = type(self).__name__
        if (
            isinstance(image_size, bool)
            or not isinstance(image_size, (int, np.integer))
            or not (16 <= image_size <= 1024)
        ):
            raise ValueError(f"{name}.image_size must be an int in [16, 1024] pixels, found {image_size!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"{name}.render_mode must be 'rgb_array' or None, found {render_mode!r}")
        if obs_type not in OBS_TYPES:
            raise ValueError(f"{name}.obs_type must be one of {list(OBS_TYPES)}, found {obs_type!r}")
        episode_length = self.default_episode_length if episode_length is None else episode_length
        if (
            isinstance(episode_length, bool)
            or not isinstance(episode_length, (int, np.integer))
            or episode_length < 1
        ):
            raise ValueError(f"{name}.episode_length must be a positive int, found {episode_length!r}")
        self._max_episode_steps = int(episode_length)  # read by LeRobot's vector env
        self._elapsed_steps = 0
        self.obs_type = obs_type
        self.image_size = int(image_size)
        self.render_size = int(render_size) if render_size is not None else max(256, self.image_size)
        self.render_mode = render_mode
        # The camera_* arguments, validated (ValueError naming the argument, the range and the value found).
        self.camera_rig = GlobalCameraRig(name, locals())
        self.camera_drift = self.camera_rig.drift
        self._base_appearance = check_appearance(f"{name}.appearance", appearance)
        self._appearance_ranges = check_appearance_ranges(f"{name}.appearance_ranges", appearance_ranges)
        self.light_drift = check_light_drift(f"{name}.light_drift", light_drift)
        self._light_drift_rng: np.random.Generator | None = None
        slots = distractor_slots(self._base_appearance, self._appearance_ranges)
        self.wrist_enabled = bool(wrist_enabled)
        self.sim = TableScene(
            self._objects_xml(),
            self.camera_rig.base_pose,
            WristCameraSpec(
                fovy_deg=check_camera_value(f"{name}.wrist_fovy", "fovy_deg", wrist_fovy),
                enabled=self.wrist_enabled,
            ),
            max_render_size=max(self.image_size, self.render_size),
            pusher_rgba=self.pusher_rgba,
            landmark=bool(landmark),
            landmark_rgba=self.landmark_rgba,
            distractor_slots=slots,
        )
        self.landmark = bool(landmark)
        # Only an env that changes the appearance writes it (the default one renders exactly as before).
        changes_appearance = (
            self._base_appearance != Appearance() or self._appearance_ranges.any or self.light_drift.active
        )
        self._appearance_rig = AppearanceRig(self.sim.model, slots) if changes_appearance else None
        self.appearance = self._base_appearance  # the current one (per-episode draw, then drift)
        self.distractors: list[Distractor] = []
        image_space = spaces.Box(0, 255, (self.image_size, self.image_size, 3), dtype=np.uint8)
        pixels = {GLOBAL_CAMERA: image_space}
        if self.wrist_enabled:
            pixels[WRIST_CAMERA] = image_space
        obs_spaces: dict[str, spaces.Space] = {}
        if obs_type != "state":
            obs_spaces["pixels"] = spaces.Dict(pixels)
        if obs_type != "pixels":
            obs_spaces["agent_pos"] = spaces.Box(0.0, WORKSPACE_PX, (2,), dtype=np.float32)
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Box(0.0, WORKSPACE_PX, (2,), dtype=np.float32)
        self.episode_seed: int | None = None
        self.task_description = ""

    # --- to be defined by tasks ---------------------------------------------------------------------------
    def _objects_xml(self) -> str:
        raise NotImplementedError

    def _reset_task(self, episode_seed: int, options: dict) -> None:
        """Place the task's objects and the pusher for a new episode (write ``self.sim.data``)."""
        raise NotImplementedError

    def _evaluate(self) -> tuple[float, bool, dict[str, Any]]:
        """(reward, terminated, task-specific info) for the current state; called after each step."""
        raise NotImplementedError

    # --- gymnasium API ------------------------------------------------------------------------------------
    @property
    def task(self) -> str:
        """Alias of ``task_description`` (lerobot checks for both attributes)."""
        return self.task_description

    @property
    def camera_pose(self) -> CameraPose:
        """The current global camera pose."""
        return self.sim.global_pose

    @property
    def wrist_fovy(self) -> float:
        """Vertical field of view of the wrist camera, degrees (``wrist_fovy``; recorded in lpaf_cameras.json)."""
        return float(self.sim.wrist.fovy_deg)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.episode_seed = episode_seed
        self._elapsed_steps = 0
        self.sim.set_global_pose(self.camera_rig.episode_pose(episode_seed))
        self._reset_task(episode_seed, options or {})
        self._reset_appearance(episode_seed)
        mujoco.mj_forward(self.sim.model, self.sim.data)
        _, _, task_info = self._evaluate()
        return self._get_obs(), self._info(False, task_info)

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (2,) or not np.all(np.isfinite(action)):
            raise ValueError(
                f"action must be 2 finite numbers (pusher target x, y in px, 0..512), found {action!r}"
            )
        self.sim.control_step(action)
        self._elapsed_steps += 1
        pose = self.camera_rig.drifted(self.sim.global_pose)
        if pose is not None:  # the camera moves; physics, body frames and rewards are not touched
            self.sim.set_global_pose(pose, kinematics=False)
        if self.light_drift.active:  # the lights change; physics, body frames and rewards are not touched
            self.appearance = drift_appearance(self.appearance, self.light_drift, self._light_drift_rng)
            self._appearance_rig.apply(self.appearance)
            mujoco.mj_camlight(self.sim.model, self.sim.data)
        reward, terminated, task_info = self._evaluate()
        return (
            self._get_obs(),
            float(reward),
            bool(terminated),
            self._elapsed_steps >= self._max_episode_steps,
            self._info(bool(task_info.pop("is_success")), task_info),
        )

    def render(self) -> np.ndarray:
        """RGB uint8 (render_size, render_size, 3) image of the global camera."""
        return self.sim.render(GLOBAL_CAMERA, self.render_size)

    def render_global_views(
        self, poses: Mapping[str, CameraPose], size: int | None = None
    ) -> dict[str, np.ndarray]:
        """The current state seen from extra global camera poses at this instant.

        Args:
            poses: name -> CameraPose.
            size: image side in pixels (default: the observation ``image_size``).
        Returns:
            name -> RGB uint8 (size, size, 3). The env's own camera pose is restored afterwards.
        """
        size = self.image_size if size is None else int(size)
        return render_pose_views(
            poses,
            self.sim.global_pose,
            self.sim.set_global_pose,
            lambda: self.sim.render(GLOBAL_CAMERA, size),
        )

    def close(self) -> None:
        self.sim.close()

    # --- helpers ------------------------------------------------------------------------------------------
    def _reset_appearance(self, episode_seed: int) -> None:
        """Draw and write the episode's appearance and distractors (after the task is placed: the distractors
        keep clear of it)."""
        self._light_drift_rng = light_drift_rng(episode_seed) if self.light_drift.active else None
        if self._appearance_rig is None:
            return
        self.appearance = self._appearance_ranges.sample(self._base_appearance, episode_seed)
        self._appearance_rig.apply(self.appearance)
        if self._appearance_rig.slots:
            avoid = [*self._distractor_avoid_rgb(), self.appearance.table_rgb]
            self.distractors = place_distractors(
                self.appearance.n_distractors, episode_seed, self._distractor_keep_out(), avoid
            )
            self._appearance_rig.show_distractors(self.distractors)

    def _distractor_keep_out(self) -> list[Any]:
        """Shapely geometries (gym-pusht px) distractors keep clear of at the start of an episode: the pusher;
        tasks add their objects."""
        from shapely.geometry import Point

        return [Point(self.sim.pusher_px()).buffer(PUSHER_RADIUS_M * PX_PER_M)]

    def _distractor_avoid_rgb(self) -> list[tuple[float, ...]]:
        """Colours distractors must not be mistaken for: the pusher and the landmark; tasks add theirs."""
        return [tuple(self.pusher_rgba[:3]), tuple(self.landmark_rgba[:3])]

    def _get_obs(self) -> dict[str, Any]:
        obs: dict[str, Any] = {}
        if self.obs_type != "state":
            pixels = {GLOBAL_CAMERA: self.sim.render(GLOBAL_CAMERA, self.image_size)}
            if self.wrist_enabled:
                pixels[WRIST_CAMERA] = self.sim.render(WRIST_CAMERA, self.image_size)
            obs["pixels"] = pixels
        if self.obs_type != "pixels":
            obs["agent_pos"] = self.sim.pusher_px().astype(np.float32)
        return obs

    def _info(self, is_success: bool, task_info: dict[str, Any]) -> dict[str, Any]:
        info = {k: v for k, v in task_info.items() if k != "is_success"}
        info["is_success"] = bool(is_success)
        info["task"] = self.task_description
        return info

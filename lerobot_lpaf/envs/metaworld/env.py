"""The MetaWorld v3 task env with a moved global camera (gymnasium id ``lerobot_lpaf/MetaWorldMV-v0``).

Observation (the same contract as our table tasks; LeRobot maps the keys)::

    {"pixels": {"global": uint8 (H, W, 3),    # -> observation.images.global: our camera rig (below)
                "wrist": uint8 (H, W, 3)},    # -> observation.images.wrist: MetaWorld's gripperPOV, unchanged
     "agent_pos": float32 (4,)}               # -> observation.state

``agent_pos`` = the first 4 entries of MetaWorld's observation: the hand position ``(x, y, z)`` in world metres
(MetaWorld's frame: the robot's base at the origin, y the direction it reaches in, z up; the table top is the
plane z = 0) and the gripper opening in [0, 1] (finger distance / 0.1 m; 1 = open).

Action: float32 (4,) in [-1, 1], MetaWorld's: the hand's displacement ``(dx, dy, dz)`` in cm per step (its
``action_scale`` 0.01 m) and the gripper effort (-1 open, +1 close). ``info`` has ``is_success`` (MetaWorld's
``success``; the episode terminates on it, as in LeRobot's MetaWorld env), ``task`` (the instruction, also
``env.task_description``) and MetaWorld's reward terms. One step is MetaWorld's (5 physics steps of 2.5 ms:
80 Hz).

The global camera is our :class:`~lerobot_lpaf.envs.camera.CameraPose` rig around a look-at point over the
Sawyer's workspace, :data:`LOOKAT_M` = (0, 0.7, 0.1) in world metres: x = 0 is the robot's midline; y = 0.7 the
middle of where the tasks draw their objects (y 0.6-0.7) and goals (y 0.8-0.9; the table spans y 0.2-1.0);
z = 0.1, 10 cm over the table top, between the objects (z ~0.02) and the hand's working heights (up to 0.3), so
that a raised gripper stays in frame. Azimuth 0 looks at the robot from across the table (camera on the +y side
looking towards -y): the robot stands at the far side and nothing of it is between the camera and the objects;
the picture's right is the robot's left (-x). The rig's own frame is MuJoCo-free-camera-like (see camera.py): its
"x to the right of the reference view, y away from it" are world -x and -y here, so ``camera_target_offset``
= (0.1, 0) moves the look-at point 0.1 m to the picture's right (world x -0.1). Positive azimuth turns the
camera counter-clockwise seen from above; images are upright (roll 0 keeps the horizon level).

The camera is MetaWorld's world camera ``corner``, moved to the pose (``model.cam_pos`` / ``cam_quat`` /
``cam_fovy``, then ``mj_camlight``): no recompilation, the physics is not touched. Frames are rendered with
``mujoco.Renderer``; by default with shadows, multisampling and reflections off (``fast_render``), about 10x
cheaper on a CPU (measured in examples/docs/metaworld_feasibility.md).

Determinism: every episode has an integer ``episode_seed`` (the ``seed`` given to ``reset``, else one drawn from
the env's generator); the task of a multi-task env (``task`` several joined by ``+``: seed ``s`` runs task
``s % n``), its initial positions (``metaworld_env.seed(episode_seed)``), the per-episode camera sample and the
camera drift derive only from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_lpaf.envs._gl import mujoco, renderer_error_hint
from lerobot_lpaf.envs.camera import CameraDrift, CameraPose, apply_camera_pose, camera_frame
from lerobot_lpaf.envs.camera_rig import GlobalCameraRig, render_pose_views
from lerobot_lpaf.envs.metaworld.spec import (
    CONTROL_HZ,
    DEFAULT_DISTANCE_M,
    DEFAULT_ELEVATION_DEG,
    DEFAULT_FOVY_DEG,
    LOOKAT_M,
    MAX_PATH_LENGTH,
    RIG_TO_WORLD,
    STATE_HIGH,
    STATE_LOW,
)
from lerobot_lpaf.envs.metaworld.tasks import (
    build_task_env,
    check_task,
    episode_task,
    task_instructions,
    task_list,
)

# MetaWorld's cameras: the world camera we move, and the one on the gripper (mode "track").
GLOBAL_CAMERA_NAME = "corner"
WRIST_CAMERA_NAME = "gripperPOV"
OBS_TYPES = ("pixels_agent_pos", "pixels", "state")
# The rig's frame in MetaWorld's world (see camera.camera_frame): its look-at point at LOOKAT_M, turned a half
# turn about z so that azimuth 0 faces the robot.
RIG_FRAME = (LOOKAT_M, RIG_TO_WORLD)


def world_camera_frame(pose: CameraPose) -> tuple[np.ndarray, np.ndarray]:
    """Where ``pose`` puts the global camera in MetaWorld's world: position (3,) and MuJoCo quaternion
    (w, x, y, z) (4,). The rig's frame (look-at at its origin) is turned a half turn about z and moved to
    :data:`LOOKAT_M`."""
    return camera_frame(pose, RIG_FRAME)


class MetaWorldMVEnv(gym.Env):
    """A MetaWorld v3 task with our global camera (module docstring).

    Args:
        task: MetaWorld v3 task name, e.g. ``push-v3``, ``reach-v3``, ``pick-place-v3``, ``door-open-v3``; or several
            joined by ``+``: a multi-task env whose episode seed ``s`` runs task ``s % n`` of the list
            (:func:`~lerobot_lpaf.envs.metaworld.tasks.episode_task`), each task's scene built at its first
            episode. ``task_name`` and ``task_description`` are those of the current episode.
        image_size: side of the square observation images, pixels (default 96).
        render_size: side of the ``render()`` image (global camera), pixels; default max(256, image_size).
        camera_azimuth, camera_elevation, camera_distance, camera_fovy, camera_roll: global camera pose around
            :data:`LOOKAT_M` (see :class:`~lerobot_lpaf.envs.camera.CameraPose`; azimuth 0 faces the robot);
            degrees / metres.
        camera_target_offset: the look-at point ``(x, y)`` in the rig's frame, metres from :data:`LOOKAT_M`
            (x to the picture's right, y away from the camera at azimuth 0), each in [-0.25, 0.25].
        camera_*_range, camera_target_offset_range, camera_drift: per-episode randomisation and drift, as in
            :class:`~lerobot_lpaf.envs.base.TableTopEnv`.
        wrist_enabled: include the wrist camera (``pixels["wrist"]``, MetaWorld's ``gripperPOV``).
        fast_render: render without shadows, multisampling and reflections (about 10x faster on a CPU);
            False: MetaWorld's scene as shipped.
        episode_length: time limit in steps (truncated after it), in [1, 500] (MetaWorld's horizon).
        obs_type: ``pixels_agent_pos`` (default), ``pixels`` or ``state``.
        render_mode: only "rgb_array".
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": CONTROL_HZ}

    def __init__(
        self,
        task: str = "push-v3",
        image_size: int = 96,
        render_size: int | None = None,
        camera_azimuth: float = 0.0,
        camera_elevation: float = DEFAULT_ELEVATION_DEG,
        camera_distance: float = DEFAULT_DISTANCE_M,
        camera_fovy: float = DEFAULT_FOVY_DEG,
        camera_target_offset: tuple[float, float] = (0.0, 0.0),
        camera_roll: float = 0.0,
        camera_azimuth_range: tuple[float, float] | None = None,
        camera_elevation_range: tuple[float, float] | None = None,
        camera_distance_range: tuple[float, float] | None = None,
        camera_fovy_range: tuple[float, float] | None = None,
        camera_target_offset_range: float | None = None,
        camera_roll_range: tuple[float, float] | None = None,
        camera_drift: CameraDrift | dict | None = None,
        wrist_enabled: bool = True,
        fast_render: bool = True,
        episode_length: int = MAX_PATH_LENGTH,
        obs_type: str = "pixels_agent_pos",
        render_mode: str | None = "rgb_array",
    ) -> None:
        super().__init__()
        name = type(self).__name__
        self.tasks = task_list(check_task(f"{name}.task", task))
        for label, value, lo, hi in (
            ("image_size", image_size, 16, 1024),
            ("episode_length", episode_length, 1, MAX_PATH_LENGTH),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not lo <= value <= hi:
                raise ValueError(f"{name}.{label} must be an int in [{lo}, {hi}], found {value!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"{name}.render_mode must be 'rgb_array' or None, found {render_mode!r}")
        if obs_type not in OBS_TYPES:
            raise ValueError(f"{name}.obs_type must be one of {list(OBS_TYPES)}, found {obs_type!r}")
        self.image_size = int(image_size)
        self.render_size = int(render_size) if render_size is not None else max(256, self.image_size)
        self.render_mode = render_mode
        self.obs_type = obs_type
        self._max_episode_steps = int(episode_length)  # read by LeRobot's vector env
        self._elapsed_steps = 0
        # The camera_* arguments, validated (ValueError naming the argument, the range and the value found).
        self.camera_rig = GlobalCameraRig(name, locals())
        self.camera_drift = self.camera_rig.drift
        self.wrist_enabled = bool(wrist_enabled)
        self.fast_render = bool(fast_render)
        # Per task: its raw MetaWorld env (weld-fix subclass) and renderers, built at its first episode.
        self._scenes: dict[str, dict[str, Any]] = {}
        self._renderers: dict[int, Any] = {}
        self._raw_obs: np.ndarray | None = None
        self.camera_pose = self.camera_rig.base_pose
        self._use_task(self.tasks[0])
        self.episode_seed: int | None = None

        image_space = spaces.Box(0, 255, (self.image_size, self.image_size, 3), dtype=np.uint8)
        pixels = {"global": image_space}
        if self.wrist_enabled:
            pixels["wrist"] = image_space
        obs_spaces: dict[str, spaces.Space] = {}
        if obs_type != "state":
            obs_spaces["pixels"] = spaces.Dict(pixels)
        if obs_type != "pixels":
            obs_spaces["agent_pos"] = spaces.Box(STATE_LOW, STATE_HIGH, dtype=np.float32)
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Box(-1.0, 1.0, (4,), dtype=np.float32)

    # --- gymnasium API ------------------------------------------------------------------------------------
    @property
    def task(self) -> str:
        """Alias of ``task_description`` (lerobot checks for both attributes)."""
        return self.task_description

    @property
    def wrist_fovy(self) -> float:
        """Vertical field of view of the wrist camera (MetaWorld's ``gripperPOV``, as compiled), degrees."""
        return float(self.metaworld_env.model.cam_fovy[self.wrist_cam_id])

    @property
    def raw_observation(self) -> np.ndarray:
        """MetaWorld's own observation of the current step, float64 (39,): hand xyz, gripper opening, object
        positions and quaternions (14), the same 18 of the previous step, the goal (3). What its scripted
        policies read."""
        if self._raw_obs is None:
            raise RuntimeError("call reset() first")
        return self._raw_obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        self.episode_seed = episode_seed
        self._elapsed_steps = 0
        self._use_task(episode_task(self.tasks, episode_seed))
        self.metaworld_env.seed(episode_seed)
        self._raw_obs, _ = self.metaworld_env.reset()
        self._set_camera(self.camera_rig.episode_pose(episode_seed))
        return self._get_obs(), {"is_success": False, "task": self.task_description}

    def step(self, action: np.ndarray):
        action = np.asarray(action, dtype=np.float32).reshape(-1)
        if action.shape != (4,) or not np.all(np.isfinite(action)):
            raise ValueError(
                f"action must be 4 finite numbers in [-1, 1] (hand dx, dy, dz, gripper effort), found {action!r}"
            )
        if self._raw_obs is None:
            raise RuntimeError("call reset() before step()")
        self._raw_obs, reward, _, _, mw_info = self.metaworld_env.step(np.clip(action, -1.0, 1.0))
        self._elapsed_steps += 1
        pose = self.camera_rig.drifted(self.camera_pose)
        if pose is not None:  # the camera moves; the physics is not touched
            self._set_camera(pose)
        success = bool(mw_info.get("success", 0.0))
        info = {k: float(v) for k, v in mw_info.items() if k != "success"}
        info.update(is_success=success, task=self.task_description)
        truncated = self._elapsed_steps >= self._max_episode_steps
        return self._get_obs(), float(reward), success, truncated, info

    def render(self) -> np.ndarray:
        """RGB uint8 (render_size, render_size, 3) image of the global camera."""
        return self._render(self.global_cam_id, self.render_size)

    def render_global_views(
        self, poses: Mapping[str, CameraPose], size: int | None = None
    ) -> dict[str, np.ndarray]:
        """The current state seen from extra global camera poses (name -> RGB uint8 (size, size, 3); size
        defaults to ``image_size``). The env's own camera pose is restored afterwards."""
        size = self.image_size if size is None else int(size)
        return render_pose_views(
            poses, self.camera_pose, self._set_camera, lambda: self._render(self.global_cam_id, size)
        )

    def close(self) -> None:
        for scene in self._scenes.values():
            for renderer in scene["renderers"].values():
                renderer.close()
            scene["env"].close()
        self._scenes.clear()
        self._renderers = {}

    # --- helpers ------------------------------------------------------------------------------------------
    def _use_task(self, task: str) -> None:
        """Make ``task`` the current one (its scene built on first use); the camera is placed by the caller."""
        if task not in self._scenes:
            self._scenes[task] = self._build_scene(task)
        scene = self._scenes[task]
        self.task_name, self.task_description = task, task_instructions()[task]
        self.metaworld_env, self._renderers = scene["env"], scene["renderers"]
        self.global_cam_id, self.wrist_cam_id = scene["global_cam_id"], scene["wrist_cam_id"]
        self._raw_obs = None

    def _build_scene(self, task: str) -> dict[str, Any]:
        """The raw MetaWorld env of ``task`` set up for our rendering: its camera ids checked, shadows,
        multisampling and reflections off with ``fast_render``, an offscreen buffer for our image sizes."""
        env = build_task_env(task)
        model = env.model
        ids = {}
        for key, camera in (("global_cam_id", GLOBAL_CAMERA_NAME), ("wrist_cam_id", WRIST_CAMERA_NAME)):
            ids[key] = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera))
            if ids[key] < 0:
                raise RuntimeError(f"MetaWorld's scene of {task} has no camera {camera!r}")
        cam = ids["global_cam_id"]
        if model.cam_bodyid[cam] != 0 or model.cam_mode[cam] != 0:
            raise RuntimeError(
                f"MetaWorld's {GLOBAL_CAMERA_NAME!r} camera must be a fixed camera of the world body to be "
                f"moved, found body {model.cam_bodyid[cam]}, mode {model.cam_mode[cam]} in {task}'s scene"
            )
        if self.fast_render:
            model.vis.quality.shadowsize = 0
            model.vis.quality.offsamples = 0
            model.light_castshadow[:] = 0
            model.mat_reflectance[:] = 0
        largest = max(self.image_size, self.render_size)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), largest)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), largest)
        return {"env": env, "renderers": {}, **ids}

    def _set_camera(self, pose: CameraPose) -> None:
        """Move the global camera to ``pose`` (world camera: ``mj_camlight`` recomputes its frame)."""
        model, data = self.metaworld_env.model, self.metaworld_env.data
        apply_camera_pose(model, data, self.global_cam_id, pose, kinematics=False, frame=RIG_FRAME)
        self.camera_pose = pose

    def _render(self, cam_id: int, size: int) -> np.ndarray:
        if size not in self._renderers:
            try:
                self._renderers[size] = mujoco.Renderer(self.metaworld_env.model, height=size, width=size)
            except Exception as err:  # MuJoCo raises several types when no GL context can be made
                raise RuntimeError(renderer_error_hint()) from err
        renderer = self._renderers[size]
        renderer.update_scene(self.metaworld_env.data, camera=cam_id)
        return renderer.render()

    def _get_obs(self) -> dict[str, Any]:
        obs: dict[str, Any] = {}
        if self.obs_type != "state":
            pixels = {"global": self._render(self.global_cam_id, self.image_size)}
            if self.wrist_enabled:
                pixels["wrist"] = self._render(self.wrist_cam_id, self.image_size)
            obs["pixels"] = pixels
        if self.obs_type != "pixels":
            obs["agent_pos"] = self.raw_observation[:4].astype(np.float32)
        return obs

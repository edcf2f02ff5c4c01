"""The shared MuJoCo table scene: table, walls, a position-servoed pusher, a global and a wrist camera.

Units: gym-pusht's 512 x 512 pixel workspace at 1 px = 1 mm, centred on the world origin. A gym-pusht point
``(x, y)`` in pixels (x to the right, y down in gym-pusht's drawing) is the world point
``((x - 256) / 1000, (256 - y) / 1000, 0)`` in metres (see :func:`px_to_world`); the reference camera
(azimuth 0) looks from the -y side, so its image shows the workspace the way gym-pusht draws it.

The pusher is a cylinder (radius 15 mm) on two slide joints whose qpos are ``(x - 256) / 1000`` and
``(y - 256) / 1000`` (the y joint's axis points to -y), driven by position servos (kp 400, critically damped,
force limit 30 N). Each task adds its own bodies/geoms through ``objects_xml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lerobot_lpaf.envs._gl import mujoco, renderer_error_hint
from lerobot_lpaf.envs.appearance import distractors_xml
from lerobot_lpaf.envs.camera import DEFAULT_WRIST_FOVY_DEG, CameraPose, apply_camera_pose, check_camera_value

WORKSPACE_PX = 512.0  # gym-pusht window size
CENTRE_PX = 256.0
PX_PER_M = 1000.0
WALL_CENTRE_M = 0.251  # gym-pusht walls: segments at 5 px / 506 px
WALL_INNER_M = 0.249  # inner face of the walls (gym-pusht segment radius 2 px)
WALL_HALF_THICKNESS_M = 0.006
WALL_HALF_HEIGHT_M = 0.008
PUSHER_RADIUS_M = 0.015
PUSHER_HALF_HEIGHT_M = 0.015
PUSHER_MASS_KG = 1.0
PUSHER_KP = 400.0  # N/m
PUSHER_KV = 2.0 * math.sqrt(PUSHER_KP * PUSHER_MASS_KG)  # critically damped
PUSHER_FORCE_LIMIT_N = 30.0
TIMESTEP_S = 0.005
SUBSTEPS = 20  # 20 x 5 ms = one 10 Hz control step
CONTROL_HZ = 10
PUSHER_RGBA = (0.25, 0.41, 0.88, 1.0)  # gym-pusht RoyalBlue
CONTACT_SOLREF = "0.01 1"
CONTACT_SOLIMP = "0.95 0.99 0.001"
FLOAT_GAP_M = 0.001  # moving bodies float this far above the table (no contact with it)

# Wrist camera: rides on the pusher (translates with it, never rotates), looks forward (+y, away from the
# reference camera) and down at the area around and ahead of the pusher.
WRIST_HEIGHT_M = 0.12  # above the table top
WRIST_BACK_M = 0.0  # behind the pusher centre
WRIST_PITCH_DEG = 30.0  # tilt of the line of sight from straight down towards +y

# Landmark: the far (+y) wall in another colour with a block behind it, where a robot's base would stand.
# Without it the square table with four equal walls looks the same from azimuths 90 deg apart
# (examples/probe_view_symmetry.py), so the camera's azimuth cannot be told from the global image alone.
LANDMARK_HALF_SIZE_M = (0.09, 0.03, 0.025)
LANDMARK_GAP_M = 0.0  # between the wall's outer face and the block
# buttons3d's: blue-grey, unlike the buttons, the dark pusher and the brown walls (pusht3d has its own, since its
# T block is slate grey: PushT3DEnv.landmark_rgba).
LANDMARK_RGBA = (0.55, 0.58, 0.66, 1.0)

GLOBAL_CAMERA = "global"
WRIST_CAMERA = "wrist"


def px_to_world(xy_px: np.ndarray) -> np.ndarray:
    """gym-pusht pixels (..., 2) -> world metres (..., 2) on the table plane."""
    xy_px = np.asarray(xy_px, dtype=np.float64)
    return np.stack([(xy_px[..., 0] - CENTRE_PX) / PX_PER_M, (CENTRE_PX - xy_px[..., 1]) / PX_PER_M], axis=-1)


def rotate_px(xy_px: np.ndarray, deg: float) -> np.ndarray:
    """Rotate gym-pusht pixel points (..., 2) about the table centre by ``deg``, counter-clockwise seen from
    above (the direction of the camera azimuth)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    xy_px = np.asarray(xy_px, dtype=np.float64)
    dx, dy = xy_px[..., 0] - CENTRE_PX, CENTRE_PX - xy_px[..., 1]  # world axes (y up), in px
    return np.stack([CENTRE_PX + dx * c - dy * s, CENTRE_PX - (dx * s + dy * c)], axis=-1)


def px_to_qpos(xy_px: np.ndarray) -> np.ndarray:
    """gym-pusht pixels (..., 2) -> slide-joint qpos (..., 2) of the pusher (both axes: (v - 256) / 1000)."""
    return (np.asarray(xy_px, dtype=np.float64) - CENTRE_PX) / PX_PER_M


def qpos_to_px(qpos: np.ndarray) -> np.ndarray:
    """Inverse of :func:`px_to_qpos`."""
    return np.asarray(qpos, dtype=np.float64) * PX_PER_M + CENTRE_PX


def _fmt(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


@dataclass(frozen=True)
class WristCameraSpec:
    """The wrist camera. ``fovy_deg`` in (5, 150); ``enabled=False`` leaves it out of the scene."""

    fovy_deg: float = DEFAULT_WRIST_FOVY_DEG
    enabled: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "fovy_deg", check_camera_value("wrist_fovy", "fovy_deg", self.fovy_deg))


def build_scene_xml(
    objects_xml: str,
    global_pose: CameraPose,
    wrist: WristCameraSpec,
    offscreen_size: int,
    model_name: str = "lpaf_table",
    pusher_rgba: tuple[float, float, float, float] = PUSHER_RGBA,
    landmark: bool = True,
    landmark_rgba: tuple[float, float, float, float] = LANDMARK_RGBA,
    distractor_slots: int = 0,
) -> str:
    """MJCF of the table scene with the task's bodies/geoms (``objects_xml``, world-body children) added, and
    with ``landmark`` (the default) the far wall coloured and the block behind it (no collisions); without it the
    four walls are equal. ``distractor_slots`` > 0 adds that many hidden distractor slots after the task's
    objects (:func:`~lerobot_lpaf.envs.appearance.distractors_xml`); with 0, the default, the XML is the one from
    before distractors existed.

    The light ``top``, the headlight and the materials ``table``, ``floor`` and ``wall`` are today's appearance
    (:class:`~lerobot_lpaf.envs.appearance.Appearance` defaults); the env changes them in the compiled model."""
    if distractor_slots:
        objects_xml = f"{objects_xml}\n{distractors_xml(distractor_slots)}"
    w = WALL_INNER_M + WALL_HALF_THICKNESS_M  # wall box centre
    half_len = WALL_INNER_M + 2 * WALL_HALF_THICKNESS_M
    walls = [
        ("wall_px", (w, 0.0), (WALL_HALF_THICKNESS_M, half_len)),
        ("wall_nx", (-w, 0.0), (WALL_HALF_THICKNESS_M, half_len)),
        ("wall_py", (0.0, w), (half_len, WALL_HALF_THICKNESS_M)),
        ("wall_ny", (0.0, -w), (half_len, WALL_HALF_THICKNESS_M)),
    ]
    wall_xml = "\n".join(
        f'    <geom name="{name}" type="box" pos="{_fmt((*pos, WALL_HALF_HEIGHT_M))}" '
        f'size="{_fmt((*size, WALL_HALF_HEIGHT_M))}" '
        + (f'rgba="{_fmt(landmark_rgba)}"' if landmark and name == "wall_py" else 'material="wall"')
        + ' contype="1" conaffinity="1"/>'
        for name, pos, size in walls
    )
    if landmark:
        ly = WALL_INNER_M + 2 * WALL_HALF_THICKNESS_M + LANDMARK_GAP_M + LANDMARK_HALF_SIZE_M[1]
        wall_xml += (
            f'\n    <geom name="landmark" type="box" pos="{_fmt((0.0, ly, LANDMARK_HALF_SIZE_M[2]))}" '
            f'size="{_fmt(LANDMARK_HALF_SIZE_M)}" rgba="{_fmt(landmark_rgba)}" contype="0" conaffinity="0"/>'
        )
    pitch = math.radians(WRIST_PITCH_DEG)
    pusher_z = FLOAT_GAP_M + PUSHER_HALF_HEIGHT_M
    wrist_xml = (
        f'      <camera name="{WRIST_CAMERA}" mode="fixed" '
        f'pos="{_fmt((0.0, -WRIST_BACK_M, WRIST_HEIGHT_M - pusher_z))}" '
        f'xyaxes="1 0 0 0 {math.cos(pitch):.6g} {math.sin(pitch):.6g}" fovy="{wrist.fovy_deg:.6g}"/>'
        if wrist.enabled
        else ""
    )
    limit = WALL_INNER_M  # joint range only as a safety net; the walls stop the pusher first
    return f"""<mujoco model="{model_name}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP_S}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual>
    <global offwidth="{offscreen_size}" offheight="{offscreen_size}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <map znear="0.02" zfar="20"/>
  </visual>
  <asset>
    <material name="floor" rgba="0.30 0.32 0.36 1" specular="0" shininess="0"/>
    <material name="table" rgba="0.93 0.93 0.90 1" specular="0" shininess="0"/>
    <material name="wall" rgba="0.45 0.30 0.20 1" specular="0" shininess="0"/>
    <material name="pusher" rgba="{_fmt(pusher_rgba)}" specular="0.1"/>
  </asset>
  <default>
    <!-- Stiff contacts (timeconst = 2 x timestep): < 1 mm penetration under the full 30 N servo force. -->
    <geom solref="{CONTACT_SOLREF}" solimp="{CONTACT_SOLIMP}"/>
  </default>
  <worldbody>
    <light name="top" directional="true" pos="0 0 2" dir="0 0 -1" castshadow="false" diffuse="0.35 0.35 0.35"
           specular="0 0 0"/>
    <geom name="floor" type="plane" pos="0 0 -0.03" size="3 3 0.1" material="floor" contype="0" conaffinity="0"/>
    <geom name="table" type="box" pos="0 0 -0.015" size="{_fmt((half_len + 0.02, half_len + 0.02, 0.015))}"
          material="table" contype="0" conaffinity="0"/>
{wall_xml}
    <camera name="{GLOBAL_CAMERA}" mode="fixed" pos="{_fmt(global_pose.position())}"
            quat="{_fmt(global_pose.quaternion())}" fovy="{global_pose.fovy_deg:.6g}"/>
{objects_xml}
    <body name="pusher" pos="0 0 {pusher_z:.6g}">
      <joint name="pusher_x" type="slide" axis="1 0 0" range="{-limit} {limit}"/>
      <joint name="pusher_y" type="slide" axis="0 -1 0" range="{-limit} {limit}"/>
      <geom name="pusher" type="cylinder" size="{PUSHER_RADIUS_M} {PUSHER_HALF_HEIGHT_M}" mass="{PUSHER_MASS_KG}"
            material="pusher" friction="1 0.005 0.0001" contype="1" conaffinity="1"/>
{wrist_xml}
    </body>
  </worldbody>
  <actuator>
    <position name="pusher_x" joint="pusher_x" kp="{PUSHER_KP}" kv="{PUSHER_KV:.6g}"
              forcerange="{-PUSHER_FORCE_LIMIT_N} {PUSHER_FORCE_LIMIT_N}"/>
    <position name="pusher_y" joint="pusher_y" kp="{PUSHER_KP}" kv="{PUSHER_KV:.6g}"
              forcerange="{-PUSHER_FORCE_LIMIT_N} {PUSHER_FORCE_LIMIT_N}"/>
  </actuator>
</mujoco>
"""


class TableScene:
    """A compiled table scene: model, data, pusher helpers and one reused renderer per image size.

    Args:
        objects_xml: the task's MJCF (world-body children).
        global_pose: initial global camera pose.
        wrist: the wrist camera spec.
        max_render_size: largest image side that will be rendered (sizes the offscreen buffer).
        pusher_rgba: colour of the pusher.
        landmark: colour the far wall and add the block behind it (see ``LANDMARK_HALF_SIZE_M``; the default);
            False: four equal walls.
        landmark_rgba: colour of the far wall and the block.
        distractor_slots: hidden distractor objects to pre-allocate (see :func:`build_scene_xml`).
    """

    def __init__(
        self,
        objects_xml: str,
        global_pose: CameraPose,
        wrist: WristCameraSpec,
        max_render_size: int,
        pusher_rgba: tuple[float, float, float, float] = PUSHER_RGBA,
        landmark: bool = True,
        landmark_rgba: tuple[float, float, float, float] = LANDMARK_RGBA,
        distractor_slots: int = 0,
    ) -> None:
        self.xml = build_scene_xml(
            objects_xml,
            global_pose,
            wrist,
            offscreen_size=max_render_size,
            pusher_rgba=pusher_rgba,
            landmark=landmark,
            landmark_rgba=landmark_rgba,
            distractor_slots=distractor_slots,
        )
        self.distractor_slots = int(distractor_slots)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.wrist = wrist
        self.global_cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, GLOBAL_CAMERA)
        self.wrist_cam_id = (
            mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, WRIST_CAMERA) if wrist.enabled else -1
        )
        jx = self.model.joint("pusher_x")
        jy = self.model.joint("pusher_y")
        self.pusher_qpos_adr = np.array([jx.qposadr[0], jy.qposadr[0]])
        self.pusher_dof_adr = np.array([jx.dofadr[0], jy.dofadr[0]])
        self.global_pose = global_pose
        self._renderers: dict[int, mujoco.Renderer] = {}
        self._max_render_size = max_render_size

    # --- pusher -------------------------------------------------------------------------------------------
    def pusher_px(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """Pusher centre in gym-pusht pixels, (2,) float64."""
        data = self.data if data is None else data
        return qpos_to_px(data.qpos[self.pusher_qpos_adr])

    def set_pusher_px(self, xy_px: np.ndarray, data: mujoco.MjData | None = None) -> None:
        """Teleport the pusher (zero velocity) and set its servo target to the same place."""
        data = self.data if data is None else data
        q = px_to_qpos(xy_px)
        data.qpos[self.pusher_qpos_adr] = q
        data.qvel[self.pusher_dof_adr] = 0.0
        data.ctrl[:2] = q

    def control_step(self, target_px: np.ndarray, data: mujoco.MjData | None = None) -> None:
        """One 10 Hz control step: servo target = ``target_px`` (clipped to 0..512), 20 x 5 ms physics."""
        data = self.data if data is None else data
        data.ctrl[:2] = px_to_qpos(np.clip(target_px, 0.0, WORKSPACE_PX))
        mujoco.mj_step(self.model, data, nstep=SUBSTEPS)

    # --- cameras ------------------------------------------------------------------------------------------
    def set_global_pose(self, pose: CameraPose, kinematics: bool = True) -> None:
        """Move the global camera (see :func:`~lerobot_lpaf.envs.camera.apply_camera_pose`)."""
        apply_camera_pose(self.model, self.data, self.global_cam_id, pose, kinematics=kinematics)
        self.global_pose = pose

    def renderer(self, size: int) -> mujoco.Renderer:
        """The renderer for ``size`` x ``size`` images (created once, then reused)."""
        if size > self._max_render_size:
            raise ValueError(
                f"render size must be <= {self._max_render_size} px for this scene, found {size}"
            )
        if size not in self._renderers:
            try:
                self._renderers[size] = mujoco.Renderer(self.model, height=size, width=size)
            except Exception as err:  # MuJoCo raises several types when no GL context can be made
                raise RuntimeError(renderer_error_hint()) from err
        return self._renderers[size]

    def render(self, camera: str, size: int) -> np.ndarray:
        """RGB uint8 (size, size, 3) image of the current state from camera ``camera``."""
        if camera == WRIST_CAMERA and not self.wrist.enabled:
            raise ValueError("the wrist camera is disabled in this scene (wrist_enabled=False)")
        cam_id = self.global_cam_id if camera == GLOBAL_CAMERA else self.wrist_cam_id
        renderer = self.renderer(size)
        renderer.update_scene(self.data, camera=cam_id)
        return renderer.render()

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

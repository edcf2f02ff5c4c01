"""PushT-3D: gym-pusht's task in MuJoCo, seen by a movable global camera and a wrist camera.

Same task as gym-pusht 0.1.8 (units: px = mm, 0..512): push the T block (120 x 30 bar + 30 x 90 stem) onto the
goal T at (256, 256, pi/4). Success when the goal coverage (area of block ∩ goal / goal area, shapely) exceeds
0.95; reward ``clip(coverage / 0.95, 0, 1)``; the episode terminates on success (lerobot's EnvConfig adds the
300-step time limit). Initial state as gym-pusht: ``RandomState(seed)`` draws the pusher in [50, 450)^2, the
block origin in [100, 400)^2 and its angle ``randn() * 2 pi - pi``; when that draw puts the pusher inside the
block, the block is moved the shortest way out of it (what gym-pusht's first physics step does; see
:func:`separate_block`).

Physics: the block moves on planar joints (x, y slides + yaw hinge through its centre of gravity, gym-pusht's
(0, 45) px in block coordinates) floating 1 mm above the table. Floor friction is emulated by joint damping
proportional to the block's mass matrix (so a push moves it as pymunk's zero-damping space does: only while
pushed, quasi-statically) plus a small Coulomb frictionloss that keeps it still when nothing touches it.

Block pose convention (as gym-pusht): ``(x, y, angle)`` of the block's vertex origin (the middle of the bar's
top edge) in gym-pusht pixels; a block point with local coordinates ``v`` is at ``(x, y) + R(angle) v``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.ops import nearest_points

from lerobot_lpaf.envs._gl import mujoco
from lerobot_lpaf.envs.base import TableTopEnv
from lerobot_lpaf.envs.scene import FLOAT_GAP_M, PUSHER_RADIUS_M, PX_PER_M, px_to_world

# T geometry in gym-pusht block coordinates (px): bar and stem as (centre, half extents).
T_SHAPES_PX = (((0.0, 15.0), (60.0, 15.0)), ((0.0, 75.0), (15.0, 45.0)))
T_COG_PX = np.array([0.0, 45.0])  # gym-pusht: mean of the two shapes' centroids
BLOCK_HALF_HEIGHT_M = 0.01
BLOCK_MASS_KG = 0.1
BLOCK_INERTIA = BLOCK_MASS_KG * 2.025e-3  # kg m^2: gym-pusht's inertia / mass ratio (2025 px^2)
BLOCK_DAMPING_PER_S = 100.0  # damping = 100/s * mass matrix: velocity decays in ~10 ms (quasi-static)
BLOCK_FRICTIONLOSS_N = 0.3
GOAL_POSE = np.array([256.0, 256.0, math.pi / 4])
SUCCESS_COVERAGE = 0.95
BLOCK_RGBA = "0.47 0.53 0.60 1"  # gym-pusht LightSlateGray
GOAL_RGBA = "0.56 0.93 0.56 1"  # gym-pusht LightGreen
TASK_DESCRIPTION = "Push the T-shaped block onto the target."


def rotation_px(angle: float) -> np.ndarray:
    """2x2 rotation in gym-pusht pixel coordinates."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def t_polygons(pose: np.ndarray) -> list[np.ndarray]:
    """The T's two rectangles at block pose (x, y, angle) as (4, 2) vertex arrays in px."""
    rot = rotation_px(pose[2])
    polys = []
    for (cx, cy), (hx, hy) in T_SHAPES_PX:
        local = np.array([[cx - hx, cy - hy], [cx + hx, cy - hy], [cx + hx, cy + hy], [cx - hx, cy + hy]])
        polys.append(local @ rot.T + pose[:2])
    return polys


def t_geometry(pose: np.ndarray) -> shapely.Geometry:
    """The T at block pose (x, y, angle) as one shapely geometry (px)."""
    return shapely.union_all([Polygon(p) for p in t_polygons(pose)])


def goal_coverage(block_pose: np.ndarray, goal_geometry: shapely.Geometry) -> float:
    """Area of (block ∩ goal) / goal area."""
    return float(t_geometry(block_pose).intersection(goal_geometry).area / goal_geometry.area)


def separate_block(agent_px: np.ndarray, block_pose: np.ndarray, clearance_px: float = 0.5) -> np.ndarray:
    """Block pose moved the shortest way out of the pusher when gym-pusht's draw makes them overlap.

    gym-pusht samples pusher and block independently, so ~8% of its initial states overlap; pymunk's kinematic
    agent then shoves the block out during the first step. A MuJoCo cylinder started inside a box can instead
    stay interlocked with it, so the same resolution is applied here at reset: the block is translated (angle
    unchanged) until the pusher disc is ``clearance_px`` clear of it. Non-overlapping states are unchanged.
    """
    pose = np.array(block_pose, dtype=np.float64)
    agent = Point(agent_px)
    radius = PUSHER_RADIUS_M * PX_PER_M + clearance_px
    for _ in range(4):  # the T is concave: re-check after each move
        block = t_geometry(pose)
        dist = block.distance(agent)
        if dist >= radius - 1e-9:
            break
        if block.contains(agent):
            nearest = np.array(nearest_points(block.boundary, agent)[0].coords[0])
            offset = np.asarray(agent_px) - nearest
            move = offset / max(np.linalg.norm(offset), 1e-9) * (np.linalg.norm(offset) + radius)
        else:
            nearest = np.array(nearest_points(block, agent)[0].coords[0])
            offset = nearest - np.asarray(agent_px)
            move = offset / max(np.linalg.norm(offset), 1e-9) * (radius - dist)
        pose[:2] += move
    return pose


def _yaw_quat(world_yaw: float) -> str:
    return f"{math.cos(world_yaw / 2):.6g} 0 0 {math.sin(world_yaw / 2):.6g}"


def _t_visual_xml(pose: np.ndarray, prefix: str, rgba: str, z: float, half_height: float) -> str:
    """Static (non-colliding) geoms drawing the T at a pose; gym-pusht angle a is world yaw -a."""
    rot = rotation_px(pose[2])
    out = []
    for i, ((cx, cy), (hx, hy)) in enumerate(T_SHAPES_PX):
        centre = px_to_world(pose[:2] + rot @ np.array([cx, cy]))
        out.append(
            f'    <geom name="{prefix}{i}" type="box" pos="{centre[0]:.6g} {centre[1]:.6g} {z:.6g}" '
            f'quat="{_yaw_quat(-pose[2])}" size="{hx / PX_PER_M:.6g} {hy / PX_PER_M:.6g} {half_height:.6g}" '
            f'rgba="{rgba}" contype="0" conaffinity="0"/>'
        )
    return "\n".join(out)


def pusht_objects_xml() -> str:
    """MJCF of the goal marker and the T block (body frame at the block's centre of gravity)."""
    damping_lin = BLOCK_DAMPING_PER_S * BLOCK_MASS_KG
    damping_rot = BLOCK_DAMPING_PER_S * BLOCK_INERTIA
    friction_rot = BLOCK_FRICTIONLOSS_N * math.sqrt(BLOCK_INERTIA / BLOCK_MASS_KG)
    geoms = []
    for i, ((cx, cy), (hx, hy)) in enumerate(T_SHAPES_PX):
        # Block coordinates relative to the CoG, y flipped into the world frame.
        lx, ly = (cx - T_COG_PX[0]) / PX_PER_M, -(cy - T_COG_PX[1]) / PX_PER_M
        geoms.append(
            f'      <geom name="block{i}" type="box" pos="{lx:.6g} {ly:.6g} 0" '
            f'size="{hx / PX_PER_M:.6g} {hy / PX_PER_M:.6g} {BLOCK_HALF_HEIGHT_M}" rgba="{BLOCK_RGBA}" '
            f'friction="1 0.005 0.0001" contype="1" conaffinity="1"/>'
        )
    geoms_xml = "\n".join(geoms)
    return f"""{_t_visual_xml(GOAL_POSE, "goal", GOAL_RGBA, 0.0004, 0.0004)}
    <body name="block" pos="0 0 {FLOAT_GAP_M + BLOCK_HALF_HEIGHT_M:.6g}">
      <inertial pos="0 0 0" mass="{BLOCK_MASS_KG}" diaginertia="{BLOCK_INERTIA:.6g} {BLOCK_INERTIA:.6g} {BLOCK_INERTIA:.6g}"/>
      <joint name="block_x" type="slide" axis="1 0 0" damping="{damping_lin:.6g}" frictionloss="{BLOCK_FRICTIONLOSS_N}"/>
      <joint name="block_y" type="slide" axis="0 -1 0" damping="{damping_lin:.6g}" frictionloss="{BLOCK_FRICTIONLOSS_N}"/>
      <joint name="block_yaw" type="hinge" axis="0 0 -1" damping="{damping_rot:.6g}" frictionloss="{friction_rot:.6g}"/>
{geoms_xml}
    </body>"""


def initial_state(episode_seed: int) -> np.ndarray:
    """The seeded start of an episode, gym-pusht's draw: [agent_x, agent_y, block_x, block_y, angle] (5,)."""
    rs = np.random.RandomState(seed=episode_seed)  # gym-pusht's legacy generator and ranges
    return np.array(
        [
            rs.randint(50, 450),
            rs.randint(50, 450),
            rs.randint(100, 400),
            rs.randint(100, 400),
            rs.randn() * 2 * np.pi - np.pi,
        ],
        dtype=np.float64,
    )


def initial_coverage(episode_seed: int) -> float:
    """Goal coverage of the block where episode ``episode_seed`` starts it: what a policy that never touches the
    block keeps as its highest coverage (no simulation needed)."""
    state = initial_state(episode_seed)
    return goal_coverage(separate_block(state[:2], state[2:]), t_geometry(GOAL_POSE))


class PushT3DEnv(TableTopEnv):
    """gym-pusht in 3D. See :class:`~lerobot_lpaf.envs.base.TableTopEnv` for the camera/image arguments.

    ``reset(options={"reset_to_state": [agent_x, agent_y, block_x, block_y, block_angle]})`` starts from a
    given gym-pusht state instead of the seeded draw.
    """

    # Magenta: the scene's landmark colour (buttons3d's blue-grey) is nearly the T block's LightSlateGray.
    landmark_rgba = (0.75, 0.25, 0.65, 1.0)

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.task_description = TASK_DESCRIPTION
        self.goal_pose = GOAL_POSE.copy()
        self.goal_geometry = t_geometry(self.goal_pose)
        model = self.sim.model
        self._block_qpos_adr = np.array(
            [model.joint(n).qposadr[0] for n in ("block_x", "block_y", "block_yaw")]
        )
        self._block_dof_adr = np.array(
            [model.joint(n).dofadr[0] for n in ("block_x", "block_y", "block_yaw")]
        )

    def _objects_xml(self) -> str:
        return pusht_objects_xml()

    # --- block pose <-> joints ----------------------------------------------------------------------------
    def block_pose(self, data: mujoco.MjData | None = None) -> np.ndarray:
        """gym-pusht block pose (x, y, angle) of the vertex origin, px / rad, (3,)."""
        data = self.sim.data if data is None else data
        q = data.qpos[self._block_qpos_adr]
        angle = float(q[2])
        cog = q[:2] * PX_PER_M + 256.0
        return np.array([*(cog - rotation_px(angle) @ T_COG_PX), angle])

    def set_block_pose(self, pose: np.ndarray, data: mujoco.MjData | None = None) -> None:
        """Teleport the block (zero velocity) to gym-pusht pose (x, y, angle)."""
        data = self.sim.data if data is None else data
        cog = np.asarray(pose[:2], dtype=np.float64) + rotation_px(float(pose[2])) @ T_COG_PX
        data.qpos[self._block_qpos_adr] = [(cog[0] - 256.0) / PX_PER_M, (cog[1] - 256.0) / PX_PER_M, pose[2]]
        data.qvel[self._block_dof_adr] = 0.0

    def coverage(self, data: mujoco.MjData | None = None) -> float:
        return goal_coverage(self.block_pose(data), self.goal_geometry)

    # --- task hooks ---------------------------------------------------------------------------------------
    def _reset_task(self, episode_seed: int, options: dict) -> None:
        state = options.get("reset_to_state")
        state = initial_state(episode_seed) if state is None else np.asarray(state, dtype=np.float64)
        if state.shape != (5,):
            raise ValueError(
                f"reset_to_state must be [agent_x, agent_y, block_x, block_y, angle], found {state!r}"
            )
        mujoco.mj_resetData(self.sim.model, self.sim.data)
        self.sim.set_pusher_px(state[:2])
        self.set_block_pose(separate_block(state[:2], state[2:]))

    def _distractor_keep_out(self) -> list[Any]:
        return [*super()._distractor_keep_out(), self.goal_geometry, t_geometry(self.block_pose())]

    def _distractor_avoid_rgb(self) -> list[tuple[float, ...]]:
        return [
            *super()._distractor_avoid_rgb(),
            tuple(float(c) for c in BLOCK_RGBA.split()[:3]),
            tuple(float(c) for c in GOAL_RGBA.split()[:3]),
        ]

    def _evaluate(self) -> tuple[float, bool, dict[str, Any]]:
        coverage = self.coverage()
        success = coverage > SUCCESS_COVERAGE
        reward = float(np.clip(coverage / SUCCESS_COVERAGE, 0.0, 1.0))
        return reward, success, {"is_success": success, "coverage": coverage}

"""Scripted experts for PushT-3D and Buttons-3D (they read the simulator through ``env.unwrapped``), and
MetaWorld's scripted policies for ``metaworld_mv`` (:mod:`lerobot_lpaf.envs.metaworld.expert`).

``make_expert(env)`` returns an object with ``reset(env)`` (call after ``env.reset``) and ``act(env)`` (the
next action: float32 (2,), absolute pusher target in gym-pusht pixels, for the table tasks; MetaWorld's (4,)
hand displacement and gripper effort for ``metaworld_mv``).

PushT-3D expert: a greedy push planner. Each plan scores ~200 candidate pushes (a contact point on the T's
outline, a push direction within +-0.4 rad of the inward normal, a push length) by simulating all of them in
one batched ``mujoco.rollout`` call from the current state, keeps the one that brings the T's outline
keypoints closest to the goal, then walks the pusher there around the block (visibility graph over the
buffered T, shapely) and executes the push. It replans after every push. By default the choice is the plain
argmin, which can flip between pushes on opposite sides of the T for nearly identical states (a multimodal
target for a regression policy); ``travel_cost`` and ``switch_margin_px`` make it more consistent (see
:class:`PushTExpert`; measured in examples/docs/pusht3d_diagnosis.md, section 7).

Buttons-3D expert: walks to the named button at a bounded speed, going round the other buttons (tangent
to a safety circle) so it never presses a wrong one.
"""

from __future__ import annotations

import heapq
import inspect
import math
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import nearest_points

from lerobot_lpaf.envs._gl import mujoco, mujoco_rollout
from lerobot_lpaf.envs.buttons3d import BUTTON_RADIUS_PX, Buttons3DEnv
from lerobot_lpaf.envs.metaworld.expert import MetaWorldExpert  # imports no metaworld (only when used)
from lerobot_lpaf.envs.pusht3d import PushT3DEnv, rotation_px
from lerobot_lpaf.envs.scene import PUSHER_RADIUS_M, PX_PER_M, SUBSTEPS, WALL_INNER_M, px_to_qpos

PUSHER_RADIUS_PX = PUSHER_RADIUS_M * PX_PER_M
# Pusher centres reachable inside the walls, with a small margin.
REACH_LO = 256.0 - WALL_INNER_M * PX_PER_M + PUSHER_RADIUS_PX + 2.0
REACH_HI = 256.0 + WALL_INNER_M * PX_PER_M - PUSHER_RADIUS_PX - 2.0


class Expert(Protocol):
    def reset(self, env: gym.Env) -> None: ...

    def act(self, env: gym.Env) -> np.ndarray: ...


def expert_class(env: gym.Env) -> type:
    """The scripted expert's class for ``env`` (a PushT-3D, Buttons-3D or MetaWorld env, wrapped or not)."""
    from lerobot_lpaf.envs.metaworld.env import MetaWorldMVEnv  # metaworld itself only when one is built

    base = env.unwrapped
    if isinstance(base, PushT3DEnv):
        return PushTExpert
    if isinstance(base, Buttons3DEnv):
        return ButtonsExpert
    if isinstance(base, MetaWorldMVEnv):
        return MetaWorldExpert
    raise TypeError(
        f"make_expert expects a PushT3DEnv, Buttons3DEnv or MetaWorldMVEnv, found {type(base).__name__}"
    )


def expert_options(cls: type) -> dict[str, float]:
    """The numeric settings ``cls``'s constructor takes, with their defaults: name -> default."""
    params = inspect.signature(cls.__init__).parameters.values()
    return {
        p.name: p.default
        for p in params
        if isinstance(p.default, int | float) and not isinstance(p.default, bool)
    }


def check_expert_options(cls: type, options: dict[str, Any]) -> dict[str, float]:
    """``options`` (setting name -> value) as floats, checked against ``cls``'s settings.

    Raises:
        ValueError: a setting ``cls`` does not have (the message lists the ones it has) or a value that is not
            a finite number >= 0.
    """
    known = expert_options(cls)
    unknown = sorted(set(options) - set(known))
    if unknown:
        listed = ", ".join(f"{k} (default {v})" for k, v in known.items()) or "none"
        raise ValueError(f"--expert-option: {cls.__name__} has no setting {unknown}; its settings: {listed}")
    checked = {}
    for name, value in options.items():
        try:
            number = float(value)
        except (TypeError, ValueError):
            number = math.nan
        if not math.isfinite(number) or number < 0:
            raise ValueError(
                f"--expert-option {name}: expected a finite number >= 0 (default {known[name]}), found {value!r}"
            )
        checked[name] = number
    return checked


def make_expert(env: gym.Env, options: dict[str, float] | None = None) -> Expert:
    """The scripted expert for ``env`` (a PushT-3D, Buttons-3D or MetaWorld env, wrapped or not), built with ``options``
    (setting name -> value, e.g. ``{"travel_cost": 2.0}`` for pusht3d; :func:`expert_options` lists them;
    checked by :func:`check_expert_options`)."""
    cls = expert_class(env)
    return cls(**check_expert_options(cls, options or {}))


def _steps_towards(start: np.ndarray, goal: np.ndarray, max_step: float) -> list[np.ndarray]:
    """Intermediate targets from ``start`` to ``goal`` (excluded start, included goal), <= max_step apart."""
    dist = float(np.linalg.norm(goal - start))
    n = max(1, math.ceil(dist / max_step))
    return [start + (goal - start) * (k / n) for k in range(1, n + 1)]


# ------------------------------------------------------------------------------------------------------------
# PushT-3D
# ------------------------------------------------------------------------------------------------------------
# The T outline in gym-pusht block coordinates (counter-clockwise in these coordinates).
T_OUTLINE_PX = np.array(
    [[-60, 0], [60, 0], [60, 30], [15, 30], [15, 120], [-15, 120], [-15, 30], [-60, 30]], dtype=np.float64
)


def _t_contacts() -> tuple[np.ndarray, np.ndarray]:
    """Candidate contact points on the T outline and their outward normals (block coordinates)."""
    points, normals = [], []
    n_vertices = len(T_OUTLINE_PX)
    signed_area = 0.5 * sum(
        T_OUTLINE_PX[i, 0] * T_OUTLINE_PX[(i + 1) % n_vertices, 1]
        - T_OUTLINE_PX[(i + 1) % n_vertices, 0] * T_OUTLINE_PX[i, 1]
        for i in range(n_vertices)
    )
    for i in range(n_vertices):
        a, b = T_OUTLINE_PX[i], T_OUTLINE_PX[(i + 1) % n_vertices]
        edge = b - a
        length = float(np.linalg.norm(edge))
        tangent = edge / length
        outward = np.array([tangent[1], -tangent[0]]) * (1.0 if signed_area > 0 else -1.0)
        n_points = max(1, round(length / 15.0))
        for k in range(n_points):
            points.append(a + edge * ((k + 0.5) / n_points))
            normals.append(outward)
    return np.array(points), np.array(normals)


T_CONTACTS_PX, T_NORMALS_PX = _t_contacts()


def t_keypoints(pose: np.ndarray) -> np.ndarray:
    """The T's 8 outline vertices at block pose (x, y, angle), (8, 2) px."""
    return T_OUTLINE_PX @ rotation_px(pose[2]).T + pose[:2]


class PushTExpert:
    """Greedy simulate-and-select push planner for PushT-3D (see module docstring).

    Args:
        directions_rad: push directions relative to the inward normal of the contact point.
        push_step_px: pusher target advance per control step while pushing.
        nav_step_px: pusher target advance per control step while walking around the block.
        approach_gap_px: gap between the pusher surface and the block at the start of a push.
        clearance_px: pusher-surface-to-block clearance kept while walking around the block.
        travel_cost: goal cost (px of mean keypoint distance) charged per px of straight-line distance from the
            pusher to a push's start: a deterministic tie-break towards the pushes nearest the pusher, so
            nearly equal pushes on opposite sides of the T swap less with tiny state changes. 0 (the
            default, the expert of the recorded datasets): the plain argmin over pushes.
        switch_margin_px: commitment (hysteresis). After a push, the planner also considers continuing it from
            where the pusher stands (same direction on the T, no walk); while that continuation lowers the
            cost, any other push must score better by this margin to be chosen. 0 (the default): every plan
            starts afresh (a continuation is then never a candidate).
    """

    def __init__(
        self,
        directions_rad: tuple[float, ...] = (-0.4, 0.0, 0.4),
        push_step_px: float = 12.5,
        nav_step_px: float = 22.0,
        approach_gap_px: float = 4.0,
        clearance_px: float = 10.0,
        travel_cost: float = 0.0,
        switch_margin_px: float = 0.0,
    ) -> None:
        if travel_cost < 0 or switch_margin_px < 0:
            raise ValueError(
                f"travel_cost and switch_margin_px must be >= 0, got {travel_cost}, {switch_margin_px}"
            )
        self.directions_rad = directions_rad
        self.push_step_px = push_step_px
        self.nav_step_px = nav_step_px
        self.approach_gap_px = approach_gap_px
        self.clearance_px = clearance_px
        self.travel_cost = travel_cost
        self.switch_margin_px = switch_margin_px
        self._queue: list[np.ndarray] = []
        self._scratch: mujoco.MjData | None = None
        self._rng = np.random.default_rng(0)
        self._last_dir_block: np.ndarray | None = None  # previous push's direction, block coordinates
        self.n_plans = 0

    def reset(self, env: gym.Env) -> None:
        base: PushT3DEnv = env.unwrapped
        self._queue = []
        self._scratch = mujoco.MjData(base.sim.model)
        self._rng = np.random.default_rng(base.episode_seed)
        self._last_dir_block = None
        self.n_plans = 0

    def act(self, env: gym.Env) -> np.ndarray:
        base: PushT3DEnv = env.unwrapped
        if self._scratch is None:
            self.reset(env)
        if not self._queue:
            self._queue = self._plan(base)
        return np.asarray(self._queue.pop(0), dtype=np.float32)

    # --- planning -----------------------------------------------------------------------------------------
    def _cost(self, poses: np.ndarray, goal_kp: np.ndarray) -> np.ndarray:
        """Mean keypoint distance to the goal for (N, 3) poses -> (N,)."""
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (N, 2, 2)
        kp = np.einsum("nij,kj->nki", rot, T_OUTLINE_PX) + poses[:, None, :2]  # (N, 8, 2)
        return np.linalg.norm(kp - goal_kp[None], axis=-1).mean(axis=-1)

    @staticmethod
    def _push_lengths(cost_now: float) -> tuple[float, float]:
        """Candidate push lengths (px): shorter as the T nears the goal."""
        if cost_now > 40:
            return (30.0, 60.0)
        if cost_now > 12:
            return (14.0, 30.0)
        return (7.0, 14.0)

    def _candidates(self, pose: np.ndarray, cost_now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(starts (N, 2), directions (N, 2), lengths (N,)) of candidate pushes, world px."""
        lengths = self._push_lengths(cost_now)
        rot = rotation_px(pose[2])
        contacts = T_CONTACTS_PX @ rot.T + pose[:2]
        inward = -(T_NORMALS_PX @ rot.T)
        starts, dirs, lens = [], [], []
        for contact, normal in zip(contacts, inward, strict=True):
            for delta in self.directions_rad:
                c, s = math.cos(delta), math.sin(delta)
                direction = np.array([c * normal[0] - s * normal[1], s * normal[0] + c * normal[1]])
                start = contact - direction * (PUSHER_RADIUS_PX + self.approach_gap_px)
                for length in lengths:
                    starts.append(start)
                    dirs.append(direction)
                    lens.append(length)
        return np.array(starts), np.array(dirs), np.array(lens)

    def _simulate(self, base: PushT3DEnv, starts, dirs, lens) -> np.ndarray:
        """Final block poses (N, 3) after each candidate push, simulated from the current state."""
        model, scratch = base.sim.model, self._scratch
        mujoco.mj_copyData(scratch, model, base.sim.data)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        n_state = mujoco.mj_stateSize(model, spec)
        n_push = int(math.ceil(lens.max() / self.push_step_px))
        n_ctrl = n_push + 1  # + one hold step so the block settles
        states = np.empty((len(starts), n_state))
        controls = np.empty((len(starts), n_ctrl * SUBSTEPS, model.nu))
        dof = base._block_dof_adr
        for i, (start, direction, length) in enumerate(zip(starts, dirs, lens, strict=True)):
            base.sim.set_pusher_px(start, scratch)
            scratch.qvel[dof] = 0.0
            mujoco.mj_getState(model, scratch, states[i], spec)
            k = np.minimum(np.arange(1, n_ctrl + 1) * self.push_step_px, length)  # (n_ctrl,)
            targets = px_to_qpos(start[None] + k[:, None] * direction[None])  # (n_ctrl, 2)
            controls[i] = np.repeat(targets, SUBSTEPS, axis=0)
        out, _ = mujoco_rollout.rollout(model, scratch, states, controls)
        final = out[:, -1, :]
        qpos = final[:, 1 : 1 + model.nq]  # FULLPHYSICS = [time, qpos, qvel, ...]
        poses = np.empty((len(starts), 3))
        for i in range(len(starts)):
            scratch.qpos[:] = qpos[i]
            poses[i] = base.block_pose(scratch)
        mujoco.mj_copyData(scratch, model, base.sim.data)
        return poses

    def _plan(self, base: PushT3DEnv) -> list[np.ndarray]:
        """Targets for walking to the best push and executing it."""
        self.n_plans += 1
        pose = base.block_pose()
        pusher = base.sim.pusher_px()
        goal_kp = t_keypoints(base.goal_pose)
        cost_now = float(self._cost(pose[None], goal_kp)[0])
        starts, dirs, lens = self._candidates(pose, cost_now)
        block = Polygon(t_keypoints(pose))
        keep_out = block.buffer(PUSHER_RADIUS_PX + self.clearance_px, quad_segs=2)
        touch = block.buffer(PUSHER_RADIUS_PX + 0.5)
        entries = starts - dirs * (self.clearance_px + 6.0)
        # Feasible: start and entry reachable inside the walls, the entry outside the keep-out zone, and the
        # final straight leg entry -> start touching nothing (vectorised shapely predicates).
        ok = np.all((starts >= REACH_LO) & (starts <= REACH_HI), axis=1)
        ok &= np.all((entries >= REACH_LO) & (entries <= REACH_HI), axis=1)
        ok &= ~shapely.contains_xy(keep_out, entries[:, 0], entries[:, 1])
        legs = shapely.linestrings(np.stack([entries, starts], axis=1))
        ok &= ~shapely.intersects(touch, legs)
        starts, dirs, lens = starts[ok], dirs[ok], lens[ok]
        n_fresh = len(starts)
        cont = self._continuation(pose, pusher, block, cost_now)
        if cont is not None:
            starts, dirs, lens = (
                np.concatenate([a, b]) for a, b in zip((starts, dirs, lens), cont, strict=True)
            )
        if len(starts) == 0:
            return [np.clip(pusher + self._rng.normal(0, 20, 2), REACH_LO, REACH_HI)]
        costs = self._cost(self._simulate(base, starts, dirs, lens), goal_kp)
        is_cont = np.arange(len(starts)) >= n_fresh
        scores = self._scores(costs, cost_now, pusher, starts, is_cont)
        # Slight noise breaks ties and loops at a local minimum.
        order = np.argsort(scores + self._rng.uniform(0, 0.3, len(costs)) * (costs >= cost_now - 0.5))
        rot_inv = rotation_px(pose[2]).T
        for i in order[:40]:
            path = [] if is_cont[i] else self._walk(pusher, starts[i], dirs[i], block, keep_out)
            if path is None:
                continue
            k = np.minimum(
                np.arange(1, math.ceil(lens[i] / self.push_step_px) + 2) * self.push_step_px, lens[i]
            )
            push = [starts[i] + step * dirs[i] for step in k]
            self._last_dir_block = rot_inv @ dirs[i]
            return path + push
        return [np.clip(pusher + self._rng.normal(0, 20, 2), REACH_LO, REACH_HI)]

    def _continuation(
        self, pose: np.ndarray, pusher: np.ndarray, block: Polygon, cost_now: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Candidates (starts, directions, lengths) that continue the previous push from the pusher's place, or
        None: without ``switch_margin_px``, before the first push, or when the pusher is off the block."""
        if self.switch_margin_px <= 0 or self._last_dir_block is None:
            return None
        if block.distance(Point(pusher)) > PUSHER_RADIUS_PX + self.approach_gap_px + 2.0:
            return None
        direction = rotation_px(pose[2]) @ self._last_dir_block
        lengths = np.array(self._push_lengths(cost_now))
        n = len(lengths)
        return np.repeat(pusher[None], n, axis=0), np.repeat(direction[None], n, axis=0), lengths

    def _scores(
        self, costs: np.ndarray, cost_now: float, pusher: np.ndarray, starts: np.ndarray, is_cont: np.ndarray
    ) -> np.ndarray:
        """What the planner minimises over candidates: the simulated cost, plus ``travel_cost`` per px from the
        pusher to the push's start, plus ``switch_margin_px`` for every fresh push while a continuation
        (``is_cont``) lowers the cost. With both options 0 (the default): the cost itself."""
        scores = costs + self.travel_cost * np.linalg.norm(starts - pusher, axis=1)
        if np.any(is_cont & (costs < cost_now - 0.5)):
            scores = scores + self.switch_margin_px * ~is_cont
        return scores

    def _walk(self, pusher: np.ndarray, start: np.ndarray, direction: np.ndarray, block: Polygon, keep_out):
        """Targets that bring the pusher from ``pusher`` to ``start`` without touching the block, or None.

        ``keep_out`` is the block buffered by pusher radius + clearance; the last leg runs along the push
        line from an entry point outside it (checked by the caller)."""
        entry = start - direction * (self.clearance_px + 6.0)
        path: list[np.ndarray] = []
        here = pusher.copy()
        if keep_out.contains(Point(here)):  # first back away from the block (or out of it: gym-pusht's
            # initial states can put the pusher inside the T)
            inside = block.contains(Point(here))
            nearest = np.array(nearest_points(block.exterior, Point(here))[0].coords[0])
            away = (nearest - here) if inside else (here - nearest)
            norm = float(np.linalg.norm(away))
            away = away / norm if norm > 1e-6 else np.array([0.0, -1.0])
            margin = PUSHER_RADIUS_PX + self.clearance_px + 3.0
            gap = norm + margin if inside else margin - norm
            target = np.clip(here + away * gap, REACH_LO, REACH_HI)
            path.extend(_steps_towards(here, target, self.nav_step_px))
            here = target
            if keep_out.contains(Point(here)):
                return None
        waypoints = self._visibility_path(here, entry, keep_out)
        if waypoints is None:
            return None
        previous = here
        for waypoint in waypoints:
            path.extend(_steps_towards(previous, waypoint, self.nav_step_px))
            previous = waypoint
        path.append(start)
        path.append(start)  # let the pusher come to rest before pushing
        return path

    @staticmethod
    def _visibility_path(a: np.ndarray, b: np.ndarray, keep_out: Polygon) -> list[np.ndarray] | None:
        """Shortest path a -> b avoiding the interior of ``keep_out`` (nodes: its slightly inflated vertices)."""
        shapely.prepare(keep_out)
        if LineString([a, b]).intersection(keep_out).length <= 1e-6:
            return [b]
        ring = np.array(keep_out.buffer(2.0, quad_segs=2).exterior.coords[:-1])
        ring = ring[np.all((ring >= REACH_LO) & (ring <= REACH_HI), axis=1)]
        nodes = [a, b, *ring]
        n = len(nodes)

        def free(i: int, j: int) -> bool:
            return LineString([nodes[i], nodes[j]]).intersection(keep_out).length <= 1e-6

        dist = [math.inf] * n
        prev = [-1] * n
        dist[0] = 0.0
        heap = [(0.0, 0)]
        visited = [False] * n
        while heap:
            d, i = heapq.heappop(heap)
            if visited[i]:
                continue
            visited[i] = True
            if i == 1:
                break
            for j in range(n):
                if visited[j]:
                    continue
                step = float(np.linalg.norm(nodes[i] - nodes[j]))
                if d + step < dist[j] and free(i, j):
                    dist[j] = d + step
                    prev[j] = i
                    heapq.heappush(heap, (dist[j], j))
        if not math.isfinite(dist[1]):
            return None
        out, node = [], 1
        while node != 0:
            out.append(nodes[node])
            node = prev[node]
        return out[::-1]


# ------------------------------------------------------------------------------------------------------------
# Buttons-3D
# ------------------------------------------------------------------------------------------------------------
class ButtonsExpert:
    """Walk to the named button, going round the others.

    Args:
        step_px: pusher target advance per control step.
        avoid_margin_px: extra clearance around other buttons (beyond their radius).
    """

    def __init__(self, step_px: float = 28.0, avoid_margin_px: float = 24.0) -> None:
        self.step_px = step_px
        self.avoid_radius = BUTTON_RADIUS_PX + avoid_margin_px

    def reset(self, env: gym.Env) -> None:  # stateless
        pass

    def act(self, env: gym.Env) -> np.ndarray:
        base: Buttons3DEnv = env.unwrapped
        here = base.sim.pusher_px()
        goal = base.target_px
        others = [c for i, c in enumerate(base.button_px) if i != base.target_index]
        aim = goal
        # Nearest blocking button along the straight line, if any: aim at a tangent point of its safety circle.
        blocking = []
        to_goal = goal - here
        dist_goal = float(np.linalg.norm(to_goal))
        for centre in others:
            t = float(np.clip(np.dot(centre - here, to_goal) / max(dist_goal**2, 1e-9), 0.0, 1.0))
            if np.linalg.norm(here + t * to_goal - centre) < self.avoid_radius:
                blocking.append((t, centre))
        if blocking:
            _, centre = min(blocking, key=lambda item: item[0])
            aim = self._tangent_aim(here, centre, goal)
        direction = aim - here
        dist = float(np.linalg.norm(direction))
        if dist <= self.step_px or aim is goal and dist_goal <= self.step_px:
            target = aim
        else:
            target = here + direction / dist * self.step_px
        return np.clip(target, REACH_LO, REACH_HI).astype(np.float32)

    def _tangent_aim(self, here: np.ndarray, centre: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """A point past the tangent of the safety circle round ``centre``, on the side nearer the goal."""
        radius = self.avoid_radius + 4.0
        offset = here - centre
        dist = float(np.linalg.norm(offset))
        if dist <= radius:  # inside the safety circle: step straight out
            return centre + offset / max(dist, 1e-6) * (radius + self.step_px)
        base_angle = math.atan2(offset[1], offset[0])
        half = math.acos(radius / dist)
        best, best_score = None, math.inf
        for sign in (1.0, -1.0):
            angle = base_angle + sign * half
            tangent_point = centre + radius * np.array([math.cos(angle), math.sin(angle)])
            # Continue a little along the tangent so the pusher keeps moving round the circle.
            along = tangent_point - here
            along /= max(float(np.linalg.norm(along)), 1e-6)
            aim = tangent_point + along * self.step_px
            score = float(np.linalg.norm(tangent_point - here) + np.linalg.norm(goal - tangent_point))
            if score < best_score:
                best, best_score = aim, score
        return best


# The scripted expert of each env type: the tasks lpaf-record records (its --task).
EXPERTS: dict[str, type] = {
    "pusht3d": PushTExpert,
    "buttons3d": ButtonsExpert,
    "metaworld_mv": MetaWorldExpert,
}

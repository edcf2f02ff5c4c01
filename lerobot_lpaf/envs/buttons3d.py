"""Buttons-3D: language-conditioned button pressing that needs the global camera.

Each episode puts ``n_buttons`` coloured discs (colours drawn from ``colors``) at random, well-separated places
on the table and the pusher at a random place away from them. The instruction names one colour ("Press the red
button."). The pusher presses a button when its centre enters the button's disc: the named one ends the
episode with success (reward 1), any other ends it as a failure (reward 0). The state is only the pusher
position, and the wrist camera looks at a small area ahead of the pusher, so which colour is where is only
visible to the global camera.

Buttons are flat (8 mm) discs of radius 30 mm that the pusher slides over (no collision); units are gym-pusht
pixels (1 px = 1 mm, 0..512) as in :mod:`lerobot_lpaf.envs.scene`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from lerobot_lpaf.envs._gl import mujoco
from lerobot_lpaf.envs.base import TableTopEnv
from lerobot_lpaf.envs.scene import PX_PER_M, px_to_world

BUTTON_COLORS: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.12, 0.10),
    "green": (0.10, 0.70, 0.15),
    "blue": (0.10, 0.25, 0.95),
    "yellow": (0.95, 0.82, 0.05),
    "purple": (0.60, 0.15, 0.75),
    "orange": (1.00, 0.50, 0.05),
}
DEFAULT_COLORS = ("red", "green", "blue", "yellow")
BUTTON_RADIUS_PX = 30.0
BUTTON_HALF_HEIGHT_M = 0.004
BUTTON_AREA_PX = (70.0, 442.0)  # button centres: inside the walls with a margin
MIN_BUTTON_SPACING_PX = 160.0  # centre-to-centre
PUSHER_AREA_PX = (40.0, 472.0)
MIN_START_CLEARANCE_PX = 70.0  # pusher start to any button centre
HIDDEN_Z_M = -0.5  # unused button geoms are parked under the floor


def instruction(color: str) -> str:
    return f"Press the {color} button."


class Buttons3DEnv(TableTopEnv):
    """Press the named coloured button. See :class:`~lerobot_lpaf.envs.base.TableTopEnv` for the
    camera/image arguments.

    Args:
        n_buttons: buttons on the table per episode (2..6, at most ``len(colors)``).
        colors: palette the episode's button colours are drawn from (names of ``BUTTON_COLORS``).
        target_color: None (a random button of the episode is named), or a palette colour that is on the table
            and named in every episode: the task without language, for policies with no instruction input.
        **kwargs: camera / image arguments of ``TableTopEnv``.
    """

    pusher_rgba = (0.12, 0.12, 0.12, 1.0)  # dark, so it is never confused with a button colour

    default_episode_length = 60

    def __init__(
        self,
        n_buttons: int = 3,
        colors: Sequence[str] = DEFAULT_COLORS,
        target_color: str | None = None,
        **kwargs: Any,
    ) -> None:
        colors = tuple(colors)
        unknown = [c for c in colors if c not in BUTTON_COLORS]
        if unknown or len(set(colors)) != len(colors):
            raise ValueError(
                f"Buttons3DEnv.colors must be distinct names from {sorted(BUTTON_COLORS)}, found {colors!r}"
            )
        if (
            isinstance(n_buttons, bool)
            or not isinstance(n_buttons, (int, np.integer))
            or not (2 <= n_buttons <= len(colors))
        ):
            raise ValueError(
                f"Buttons3DEnv.n_buttons must be an int in [2, {len(colors)}] (the palette size), found {n_buttons!r}"
            )
        if target_color is not None and target_color not in colors:
            raise ValueError(
                f"Buttons3DEnv.target_color must be None or one of the palette's colours {list(colors)}, "
                f"found {target_color!r}"
            )
        self.n_buttons = int(n_buttons)
        self.colors = colors
        self.fixed_target_color = target_color
        super().__init__(**kwargs)
        model = self.sim.model
        self._geom_ids = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"button{i}") for i in range(self.n_buttons)]
        )
        self.button_px = np.zeros((self.n_buttons, 2))  # (n, 2) centres, px
        self.button_colors: list[str] = []
        self.target_index = 0

    def _objects_xml(self) -> str:
        return "\n".join(
            f'    <geom name="button{i}" type="cylinder" pos="0 0 {HIDDEN_Z_M}" '
            f'size="{BUTTON_RADIUS_PX / PX_PER_M:.6g} {BUTTON_HALF_HEIGHT_M}" rgba="1 1 1 1" '
            f'contype="0" conaffinity="0"/>'
            for i in range(self.n_buttons)
        )

    @property
    def target_color(self) -> str:
        return self.button_colors[self.target_index]

    @property
    def target_px(self) -> np.ndarray:
        """Centre of the named button, px (2,)."""
        return self.button_px[self.target_index].copy()

    def _sample_layout(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = BUTTON_AREA_PX
        while True:  # rejection sampling; succeeds within a few tries for up to 6 buttons
            buttons = rng.uniform(lo, hi, size=(self.n_buttons, 2))
            gaps = np.linalg.norm(buttons[:, None] - buttons[None], axis=-1) + np.eye(self.n_buttons) * 1e9
            if gaps.min() >= MIN_BUTTON_SPACING_PX:
                break
        lo, hi = PUSHER_AREA_PX
        while True:
            pusher = rng.uniform(lo, hi, size=2)
            if np.linalg.norm(buttons - pusher, axis=-1).min() >= MIN_START_CLEARANCE_PX:
                return buttons, pusher

    def _reset_task(self, episode_seed: int, options: dict) -> None:
        rng = np.random.default_rng(episode_seed)
        if self.fixed_target_color is None:
            picked = list(rng.choice(len(self.colors), size=self.n_buttons, replace=False))
            self.target_index = int(rng.integers(self.n_buttons))
        else:  # the named colour is always on the table; the others are drawn from the rest of the palette
            target = self.colors.index(self.fixed_target_color)
            rest = [i for i in range(len(self.colors)) if i != target]
            picked = list(rng.choice(rest, size=self.n_buttons - 1, replace=False))
            self.target_index = int(rng.integers(self.n_buttons))
            picked.insert(self.target_index, target)
        self.button_colors = [self.colors[i] for i in picked]
        buttons, pusher = self._sample_layout(rng)
        model = self.sim.model
        for gid, color in zip(self._geom_ids, self.button_colors, strict=True):
            model.geom_rgba[gid] = [*BUTTON_COLORS[color], 1.0]
        mujoco.mj_resetData(model, self.sim.data)
        self._place(buttons, pusher)
        self.task_description = instruction(self.target_color)

    def _place(self, buttons_px: np.ndarray, pusher_px: np.ndarray) -> None:
        """Move the buttons to ``buttons_px`` (n_buttons, 2) and teleport the pusher to ``pusher_px`` (2,)."""
        self.button_px = np.array(buttons_px, dtype=np.float64)
        for gid, centre in zip(self._geom_ids, self.button_px, strict=True):
            self.sim.model.geom_pos[gid] = [*px_to_world(centre), BUTTON_HALF_HEIGHT_M]
        self.sim.set_pusher_px(pusher_px)

    def set_layout(self, buttons_px: np.ndarray, pusher_px: np.ndarray) -> None:
        """Put the episode's buttons (same colours and target) at ``buttons_px`` (n_buttons, 2) and the pusher
        at ``pusher_px`` (2,), gym-pusht pixels, ready to render and step."""
        self._place(buttons_px, pusher_px)
        mujoco.mj_forward(self.sim.model, self.sim.data)

    def _distractor_keep_out(self) -> list[Any]:
        from shapely.geometry import Point

        return [*super()._distractor_keep_out(), *(Point(c).buffer(BUTTON_RADIUS_PX) for c in self.button_px)]

    def _distractor_avoid_rgb(self) -> list[tuple[float, ...]]:
        return [*super()._distractor_avoid_rgb(), *BUTTON_COLORS.values()]

    def pressed_index(self) -> int:
        """Index of the button under the pusher centre, or -1."""
        dist = np.linalg.norm(self.button_px - self.sim.pusher_px(), axis=-1)
        inside = np.flatnonzero(dist < BUTTON_RADIUS_PX)
        return int(inside[np.argmin(dist[inside])]) if inside.size else -1

    def _evaluate(self) -> tuple[float, bool, dict[str, Any]]:
        pressed = self.pressed_index()
        success = pressed == self.target_index
        wrong = pressed >= 0 and not success
        return float(success), success or wrong, {"is_success": success, "pressed_wrong": wrong}

"""The probes' conditions as buttons3d envs: ``remount`` (the evaluation's random remounts), ``appearance`` (its
appearance draws, camera at the reference pose), ``appearance_remount`` (both), ``az<deg>`` (a fixed azimuth,
e.g. ``az-90``); the landmark scene at 96 px. A condition may add ``+<part>``: only the evaluation's appearance
draws of one part (``light``, ``table``, ``floor``, ``wall``, ``distractors``), or one ``--appearance`` entry
(``+floor_rgb=0.7/0.2/0.2``), e.g. ``remount+floor``. Shared by ``probe_estimate.py``, ``probe_rescue.py`` and
``probe_conditions.py``."""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch
from lerobot.envs.configs import EnvConfig

import lerobot_lpaf.envs  # noqa: F401  (registers the env configs)
from lerobot_lpaf.envs.camera import CameraPose, table_plane_corners
from lerobot_lpaf.tools.common.appearance import parse_appearance_option, with_appearance
from lerobot_lpaf.tools.experiments.plan import APPEARANCE_SET, MOVE_SETS


def _bounds(text: str) -> tuple[float, float]:
    lo, hi = (float(x) for x in text.split(","))
    return lo, hi


# The parts of the evaluation's appearance draws (APPEARANCE_SET's entries by the field they set).
APPEARANCE_PARTS = {
    "light": ("headlight_", "light_"),
    "table": ("table_rgb",),
    "floor": ("floor_rgb",),
    "wall": ("wall_rgb",),
    "distractors": ("n_distractors",),
}


def appearance_part(part: str) -> str:
    """The ``--appearance`` option of one part of APPEARANCE_SET (a name of APPEARANCE_PARTS), or ``part``
    itself when it is an entry (``floor_rgb=...``)."""
    if "=" in part:
        return part
    if part not in APPEARANCE_PARTS:
        raise ValueError(
            f"appearance part: expected one of {sorted(APPEARANCE_PARTS)} or field=value, found {part!r}"
        )
    entries = [e for e in APPEARANCE_SET.split(",") if e.startswith(APPEARANCE_PARTS[part])]
    return ",".join(entries)


def condition_env(cond: str) -> gym.Env:
    """The env of condition ``cond`` (see the module docstring); each reset draws the episode's camera and look."""
    cond, _, part = cond.partition("+")
    kw: dict = {"landmark": True, "image_size": 96}
    if cond.startswith("az"):
        kw["camera_azimuth"] = float(cond[2:])
    if "remount" in cond:
        m = MOVE_SETS["remount"]
        kw.update(
            camera_azimuth_range=_bounds(m["azimuth"]),
            camera_elevation_range=_bounds(m["elevation"]),
            camera_distance_range=_bounds(m["distance"]),
            camera_fovy_range=_bounds(m["fovy"]),
            camera_target_offset_range=float(m["target_offset"]),
            camera_roll_range=(-float(m["roll"]), float(m["roll"])),
        )
    cfg = EnvConfig.get_choice_class("buttons3d")(**kw)
    if "appearance" in cond:
        cfg = with_appearance(cfg, parse_appearance_option([APPEARANCE_SET]))
    elif part:
        cfg = with_appearance(cfg, parse_appearance_option([appearance_part(part)]))
    return gym.make(cfg.gym_id, disable_env_checker=True, **cfg.gym_kwargs)


def image_tensor(image: np.ndarray) -> torch.Tensor:
    """An env image (H, W, 3) uint8 as a (1, 3, H, W) float tensor in [0, 1]."""
    return torch.from_numpy(image.copy()).permute(2, 0, 1).float().div(255)[None]


def first_frame(env: gym.Env, seed: int, pre) -> tuple[torch.Tensor, torch.Tensor]:
    """Episode ``seed``'s first frame: its global image through the checkpoint's preprocessor ``pre`` (1, 3, H, W)
    and the exact table-plane corners (4, 2) that map it onto the reference camera's view."""
    obs, _ = env.reset(seed=seed)
    truth = table_plane_corners(CameraPose(0.0), env.unwrapped.camera_pose, 96)
    batch = {
        "observation.images.global": image_tensor(obs["pixels"]["global"]),
        "observation.images.wrist": image_tensor(obs["pixels"]["wrist"]),
        "observation.state": torch.from_numpy(obs["agent_pos"].copy())[None],
        "task": [env.unwrapped.task],
    }
    return pre(batch)["observation.images.global"], torch.tensor(truth, dtype=torch.float32)


def corner_error_px(corners: torch.Tensor, truth: torch.Tensor) -> float:
    """Mean corner distance of ``corners`` (4, 2 or 1, 4, 2) from ``truth`` (4, 2), in pixels of a 96 px image."""
    return float((corners.reshape(4, 2) - truth).norm(dim=-1).mean() * 48)


def probe_parser(doc: str, conds: str, n: int) -> argparse.ArgumentParser:
    """The probes' shared options: ``--checkpoint`` (a rectify checkpoint), ``--conds`` (comma-separated
    conditions, default ``conds``), ``--n`` first frames per condition (default ``n``) from episode ``--seed``
    (5000000: seeds no evaluation uses); the description is ``doc``'s first paragraph."""
    p = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, help="an lpaf checkpoint with fusion_type=rectify")
    p.add_argument("--conds", default=conds, help="comma-separated conditions (conditions.py)")
    p.add_argument("--n", type=int, default=n, help="episodes (first frames) per condition")
    p.add_argument("--seed", type=int, default=5000000, help="first episode seed")
    return p

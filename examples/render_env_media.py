"""Render the README pictures of the envs into examples/media/ (global views at 5 azimuths, wrist views).

python examples/render_env_media.py --out examples/media

Each sim on its default scene, with the landmark behind the far wall (``<sim>_landmark_*``), and on the
4-fold-symmetric table (``landmark=False``, ``<sim>_symmetric_*``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image

from lerobot_lpaf.envs.buttons3d import Buttons3DEnv
from lerobot_lpaf.envs.camera import CameraPose
from lerobot_lpaf.envs.experts import make_expert
from lerobot_lpaf.envs.pusht3d import PushT3DEnv

AZIMUTHS = (-90.0, -45.0, 0.0, 45.0, 90.0)


def _mid_episode(env, seed: int, steps: int):
    """Run the expert a few steps so the picture shows a typical mid-episode state."""
    obs, _ = env.reset(seed=seed)
    expert = make_expert(env)
    expert.reset(env)
    for _ in range(steps):
        obs, _, terminated, _, _ = env.step(expert.act(env))
        if terminated:
            break
    return obs


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", type=Path, default=Path("examples/media"))
    parser.add_argument("--size", type=int, default=160, help="side of each global view, px")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name, env, seed, steps in (
        ("pusht3d_landmark", PushT3DEnv(image_size=96, render_size=args.size, landmark=True), 1, 25),
        ("pusht3d_symmetric", PushT3DEnv(image_size=96, render_size=args.size, landmark=False), 1, 25),
        ("buttons3d_landmark", Buttons3DEnv(image_size=96, render_size=args.size, landmark=True), 3, 4),
        ("buttons3d_symmetric", Buttons3DEnv(image_size=96, render_size=args.size, landmark=False), 3, 4),
    ):
        obs = _mid_episode(env, seed, steps)
        views = env.render_global_views({f"{a:g}": CameraPose(a) for a in AZIMUTHS}, size=args.size)
        gap = np.full((args.size, 4, 3), 255, dtype=np.uint8)
        strip = np.concatenate([x for v in views.values() for x in (v, gap)][:-1], axis=1)
        Image.fromarray(strip).save(args.out / f"{name}_global_azimuths.png", optimize=True)
        # The policy's actual 96x96 inputs: global (azimuth 0) and wrist, shown 2x.
        pair = np.concatenate(
            [obs["pixels"]["global"], np.full((96, 2, 3), 255, np.uint8), obs["pixels"]["wrist"]], 1
        )
        Image.fromarray(pair).resize((pair.shape[1] * 2, 192), Image.NEAREST).save(
            args.out / f"{name}_obs_global_wrist_96px.png", optimize=True
        )
        print(name, env.task_description, "->", args.out)
        env.close()


if __name__ == "__main__":
    main()

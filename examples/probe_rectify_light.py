"""How far a rectify checkpoint's homography estimate lands from the exact table-plane homography when the light
changes (issue 21): buttons3d frames rendered at ``--azimuths``, the model's lights (directional diffuse and the
headlight's diffuse and ambient) scaled by x0.6 and x1.4, and two random distractor rectangles at the training
light; mean corner error in pixels of the 96 px image over ``--seeds`` scenes, at an episode's first call and at
its second (the same frame again: the tracked corners re-fitted). Usage::

    python examples/probe_rectify_light.py [--checkpoint examples/checkpoints/buttons3d_appearance_3seeds/seed0/lpaf_rect]
        [--azimuths 0,45] [--seeds 6]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def distract(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Two rectangles of random colour (6-12 px) pasted on the table area of a 96 px image."""
    image = image.copy()
    for _ in range(2):
        x, y = rng.integers(15, 75, 2)
        w, h = rng.integers(6, 12, 2)
        image[y : y + h, x : x + w] = rng.integers(0, 255, 3)
    return image


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--checkpoint", default=str(ROOT / "examples/checkpoints/buttons3d_appearance_3seeds/seed0/lpaf_rect")
    )
    parser.add_argument("--azimuths", default="0,45")
    parser.add_argument("--seeds", type=int, default=6)
    args = parser.parse_args()
    print("command:", " ".join(["python", *sys.argv]))

    import gymnasium as gym

    from lerobot_lpaf.envs import BUTTONS3D_ID
    from lerobot_lpaf.envs.camera import CameraPose, table_plane_corners
    from lerobot_lpaf.tools.common.loading import load_policy

    policy, pre, _ = load_policy(args.checkpoint, "cpu", required_type="lpaf", tool="the probe")

    def tensor(image: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(image.copy()).permute(2, 0, 1).float().div(255)[None]

    for azimuth in (float(a) for a in args.azimuths.split(",")):
        env = gym.make(
            BUTTONS3D_ID, disable_env_checker=True, landmark=True, image_size=96, camera_azimuth=azimuth
        )
        model = env.unwrapped.sim.model
        base = (
            model.light_diffuse.copy(),
            model.vis.headlight.diffuse.copy(),
            model.vis.headlight.ambient.copy(),
        )
        truth = torch.tensor(
            table_plane_corners(CameraPose(0.0), CameraPose(azimuth), 96), dtype=torch.float32
        )
        for scale, distractors in ((1.0, False), (0.6, False), (1.4, False), (1.0, True)):
            model.light_diffuse[:] = base[0] * scale
            model.vis.headlight.diffuse[:] = base[1] * scale
            model.vis.headlight.ambient[:] = base[2] * scale
            errors: list[tuple[float, float]] = []
            for seed in range(args.seeds):
                obs, _ = env.reset(seed=seed)
                image = obs["pixels"]["global"]
                if distractors:
                    image = distract(image, np.random.default_rng(seed))
                batch = {
                    "observation.images.global": tensor(image),
                    "observation.images.wrist": tensor(obs["pixels"]["wrist"]),
                    "observation.state": torch.from_numpy(obs["agent_pos"].copy())[None],
                    "task": [env.unwrapped.task_description],
                }
                global_image = pre(batch)["observation.images.global"]
                policy.reset()
                with torch.inference_mode():
                    first = policy.fusion.predict_corners(global_image)
                    second = policy.fusion.predict_corners(global_image)
                errors.append(tuple((c - truth).norm(dim=-1).mean().item() * 48 for c in (first, second)))
            first_px, second_px = np.array(errors).T
            label = f"light x{scale:.1f}" + (" + 2 distractors" if distractors else "")
            print(
                f"azimuth {azimuth:4.0f}  {label:25s} first call {first_px.mean():6.2f} px (max "
                f"{first_px.max():6.2f})  second call {second_px.mean():6.2f} px (max {second_px.max():6.2f})"
            )
        env.close()


if __name__ == "__main__":
    main()

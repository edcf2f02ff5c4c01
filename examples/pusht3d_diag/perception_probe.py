"""Can a small CNN read the T's pose from the global image, and at which resolution? (pusht3d diagnosis)

Renders the global camera (azimuth 0) at the states of collect_state.py's frames, trains a CNN (lpaf's conv
stem: 4x4 patchify, 3x3 stride-2 convs, then a spatial softmax over the feature map -> keypoints -> MLP) to
regress the block pose (x, y, cos, sin), and reports the held-out error (episodes >= --test-from) in px / deg.

    python examples/pusht3d_diag/perception_probe.py --data runs/pusht3d_diag/expert300.npz --size 64
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import lerobot_lpaf  # noqa: F401
from lerobot_lpaf.envs import PUSHT3D_ID
from lerobot_lpaf.envs._gl import mujoco


def render(data, idx, size):
    env = gym.make(PUSHT3D_ID, image_size=size, wrist_enabled=False, obs_type="pixels")
    base = env.unwrapped
    env.reset(seed=0)
    out = np.empty((len(idx), size, size, 3), np.uint8)
    for n, i in enumerate(idx):
        base.sim.set_pusher_px(data["frame_agent"][i].astype(np.float64))
        base.set_block_pose(data["frame_block"][i])
        mujoco.mj_forward(base.sim.model, base.sim.data)
        out[n] = base.sim.render("global", size)
    env.close()
    return out


class SpatialSoftmaxCNN(nn.Module):
    def __init__(self, width: int = 64) -> None:
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(3, width // 2, 4, stride=4), nn.GELU(),
            nn.Conv2d(width // 2, width, 3, padding=1), nn.GELU(),
            nn.Conv2d(width, width, 3, padding=1), nn.GELU(),
        )  # fmt: skip
        self.head = nn.Sequential(nn.Linear(2 * width, 256), nn.GELU(), nn.Linear(256, 4))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.conv(x)  # (B, C, h, w)
        b, c, h, w = f.shape
        attn = f.flatten(2).softmax(-1)  # (B, C, h*w)
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
        kp = torch.stack([(attn * xs.flatten()).sum(-1), (attn * ys.flatten()).sum(-1)], -1)  # (B, C, 2)
        return self.head(kp.flatten(1))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--frames", type=int, default=4000)
    p.add_argument("--test-from", type=int, default=250)
    p.add_argument("--steps", type=int, default=1500)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    d = dict(np.load(args.data))
    rng = np.random.default_rng(0)
    train_pool = np.flatnonzero(d["frame_episode"] < args.test_from)
    test_pool = np.flatnonzero(d["frame_episode"] >= args.test_from)
    tr = rng.choice(train_pool, args.frames, replace=False)
    te = rng.choice(test_pool, 500, replace=False)
    t0 = time.perf_counter()
    xtr, xte = (torch.from_numpy(render(d, i, args.size)).permute(0, 3, 1, 2).float() / 255 for i in (tr, te))
    t_render = time.perf_counter() - t0

    def target(i):
        b = d["frame_block"][i]
        return torch.from_numpy(
            np.stack([(b[:, 0] - 256) / 256, (b[:, 1] - 256) / 256, np.cos(b[:, 2]), np.sin(b[:, 2])], 1)
        ).float()

    ytr, yte = target(tr), target(te)
    model = SpatialSoftmaxCNN()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
    curve = []
    t0 = time.perf_counter()
    for step in range(1, args.steps + 1):
        j = torch.randint(0, len(xtr), (64,))
        loss = (model(xtr[j]) - ytr[j]).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 500 == 0 or step == args.steps:
            with torch.no_grad():
                pr = model(xte)
            pos = (pr[:, :2] - yte[:, :2]).norm(dim=1).mean().item() * 256
            ang = torch.atan2(pr[:, 3], pr[:, 2]) - torch.atan2(yte[:, 3], yte[:, 2])
            ang = torch.rad2deg(torch.atan2(ang.sin(), ang.cos()).abs()).median().item()
            curve.append({"step": step, "pos_err_px": pos, "median_angle_err_deg": ang})
            print(json.dumps({"size": args.size, **curve[-1]}), flush=True)
    res = {"size": args.size, "frames": args.frames, "render_s": t_render, "train_s": time.perf_counter() - t0,
           "curve": curve}  # fmt: skip
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()

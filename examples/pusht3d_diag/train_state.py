"""State-only pusht3d policy (no perception): a small MLP fed the T's pose + the pusher position predicts a chunk
of expert actions; trained on collect_state.py's frames, evaluated closed loop in the sim (pusht3d diagnosis).

    python examples/pusht3d_diag/train_state.py --data runs/pusht3d_diag/expert300.npz --action delta \
        --chunk 10 --exec 10 --steps 3000 --out runs/pusht3d_diag/state_delta_c10

--action abs: the absolute pusher target (normalised by the data's mean/std, like the lpaf policy);
--action delta: the target minus the pusher position at the chunk's first frame.
--no-block: agent position only (what the lpaf policy gets as state; a floor for "ignores the image").
--head l1: the MLP regresses the chunk with an L1 loss (lpaf's loss); --head flow: a conditional flow-matching
head (rectified flow: the MLP is fed the state, a noisy chunk and the time and predicts the velocity; inference
integrates --flow-steps Euler steps from Gaussian noise), which samples one mode of a multimodal expert instead
of averaging them.
Writes metrics.json (training loss, evaluation per --eval-every) to --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import lerobot_lpaf  # noqa: F401
from lerobot_lpaf.envs import PUSHT3D_ID


def features(agent: np.ndarray, block: np.ndarray, use_block: bool) -> np.ndarray:
    """(N, 2) agent px, (N, 3) block pose -> (N, 6) or (N, 2) inputs scaled to ~[-1, 1]."""
    parts = [(agent - 256.0) / 256.0]
    if use_block:
        parts += [(block[:, :2] - 256.0) / 256.0, np.cos(block[:, 2:3]), np.sin(block[:, 2:3])]
    return np.concatenate(parts, axis=1).astype(np.float32)


def chunks(actions: np.ndarray, episodes: np.ndarray, horizon: int) -> np.ndarray:
    """(N, horizon, 2): the next `horizon` actions of each frame's episode, the last one repeated at the end."""
    out = np.empty((len(actions), horizon, 2), dtype=np.float32)
    for e in np.unique(episodes):
        idx = np.flatnonzero(episodes == e)
        for k in range(horizon):
            out[idx, k] = actions[idx[np.minimum(np.arange(len(idx)) + k, len(idx) - 1)]]
    return out


class MLP(nn.Module):
    def __init__(self, n_in: int, n_out: int, width: int, depth: int) -> None:
        super().__init__()
        layers, d = [], n_in
        for _ in range(depth):
            layers += [nn.Linear(d, width), nn.GELU()]
            d = width
        layers.append(nn.Linear(d, n_out))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def time_embedding(t: torch.Tensor, dim: int = 16) -> torch.Tensor:
    """(B,) flow times in [0, 1] -> (B, dim) sinusoidal features."""
    freqs = torch.exp(torch.linspace(0.0, np.log(100.0), dim // 2))  # (dim/2,)
    ang = t[:, None] * freqs[None] * np.pi
    return torch.cat([ang.sin(), ang.cos()], dim=1)


class FlowHead(nn.Module):
    """Velocity field v(y_t, t | x) of a rectified flow from N(0, I) to the normalised chunk."""

    def __init__(self, n_in: int, n_out: int, width: int, depth: int) -> None:
        super().__init__()
        self.n_out = n_out
        self.net = MLP(n_in + n_out + 16, n_out, width, depth)

    def velocity(self, x: torch.Tensor, y_t: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([x, y_t, time_embedding(t)], dim=1))

    def loss(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        noise = torch.randn_like(y)
        t = torch.rand(len(y))
        y_t = (1 - t[:, None]) * noise + t[:, None] * y
        return (self.velocity(x, y_t, t) - (y - noise)).pow(2).mean()

    def forward(self, x: torch.Tensor, steps: int = 10) -> torch.Tensor:
        y = torch.randn(len(x), self.n_out)
        for k in range(steps):
            t = torch.full((len(x),), k / steps)
            y = y + self.velocity(x, y, t) / steps
        return y


def evaluate(model, norm, args, seeds) -> dict:
    env = gym.make(PUSHT3D_ID, obs_type="state", episode_length=300, **json.loads(args.env_kwargs))
    base = env.unwrapped
    succ, maxcov = [], []
    model.eval()
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        done, best, queue = False, info["coverage"], []
        while not done:
            if not queue:
                agent = obs["agent_pos"][None].astype(np.float64)
                x = torch.from_numpy(features(agent, base.block_pose()[None], not args.no_block))
                with torch.no_grad():
                    y = (model(x, args.flow_steps) if args.head == "flow" else model(x)).numpy().reshape(
                        args.chunk, 2
                    ) * norm["std"] + norm["mean"]
                if args.action == "delta":
                    y = y + agent
                queue = list(y[: args.exec])
            obs, _, term, trunc, info = env.step(np.clip(queue.pop(0), 0, 512))
            best = max(best, info["coverage"])
            done = term or trunc
        succ.append(bool(info["is_success"]))
        maxcov.append(min(best, 0.95) if not info["is_success"] else 0.95)
    model.train()
    env.close()
    return {"success": float(np.mean(succ)), "mean_max_coverage": float(np.mean(maxcov)), "n": len(seeds)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--episodes", type=int, default=0, help="use the first N episodes (0: all)")
    p.add_argument("--action", choices=["abs", "delta"], default="delta")
    p.add_argument("--chunk", type=int, default=10)
    p.add_argument("--exec", type=int, default=10, help="actions executed per model call")
    p.add_argument("--no-block", action="store_true")
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--depth", type=int, default=3)
    p.add_argument("--eval-every", type=int, default=1000)
    p.add_argument("--eval-episodes", type=int, default=50)
    p.add_argument("--eval-seed", type=int, default=900000)
    p.add_argument("--env-kwargs", default="{}")
    p.add_argument("--head", choices=["l1", "flow"], default="l1")
    p.add_argument("--flow-steps", type=int, default=10, help="Euler steps of the flow head at inference")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    d = np.load(args.data)
    keep = np.ones(len(d["frame_episode"]), bool)
    if args.episodes:
        keep = d["frame_episode"] < args.episodes
    agent, block, act, ep = (d[f"frame_{k}"][keep] for k in ("agent", "block", "action", "episode"))
    x = features(agent.astype(np.float64), block, not args.no_block)
    y = chunks(act, ep, args.chunk)
    if args.action == "delta":
        y = y - agent[:, None, :]
    norm = {"mean": y.reshape(-1, 2).mean(0), "std": y.reshape(-1, 2).std(0) + 1e-6}
    yn = ((y - norm["mean"]) / norm["std"]).reshape(len(y), -1).astype(np.float32)
    xt, yt = torch.from_numpy(x), torch.from_numpy(yn)
    if args.head == "flow":
        model = FlowHead(x.shape[1], yn.shape[1], args.width, args.depth)
    else:
        model = MLP(x.shape[1], yn.shape[1], args.width, args.depth)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, args.steps)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = {"args": vars(args), "frames": len(x), "episodes": int(len(np.unique(ep))), "loss": [], "eval": []}
    seeds = list(range(args.eval_seed, args.eval_seed + args.eval_episodes))
    t0 = time.perf_counter()
    g = torch.Generator().manual_seed(args.seed)
    running = 0.0
    for step in range(1, args.steps + 1):
        idx = torch.randint(0, len(xt), (args.batch,), generator=g)
        if args.head == "flow":
            loss = model.loss(xt[idx], yt[idx])
        else:
            loss = (model(xt[idx]) - yt[idx]).abs().mean()  # L1, as the lpaf policy's action loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        running += loss.item()
        if step % 100 == 0:
            log["loss"].append([step, running / 100])
            running = 0.0
        if step % args.eval_every == 0 or step == args.steps:
            r = evaluate(model, norm, args, seeds)
            r["step"], r["train_s"] = step, time.perf_counter() - t0
            log["eval"].append(r)
            print(json.dumps(r), flush=True)
            (out / "metrics.json").write_text(json.dumps(log, indent=1))


if __name__ == "__main__":
    main()

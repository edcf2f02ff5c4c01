"""Diagnostic for buttons3d: can a vision encoder learn to localise the named button from the global image?

A probe regresses each episode's final pusher target (about the named button's position) from the reference
global image and the task's colour, with attention pooling over the encoder tokens queried by the colour. It is
trained on the first 85% of a dataset's episodes and scored on the held-out rest (new button layouts), against
predicting the mean target. A probe that fits its training layouts but does no better than the mean on new ones
has memorised layouts instead of learning to find a colour: the policy needs more distinct layouts (episodes) or
a stronger inductive bias before a viewpoint sweep can say anything.

    python examples/probe_button_localisation.py --root data/buttons3d_mv --encoder lpaf_default --steps 1500 --lr 1e-3

Prints the held-out error (px), the predict-the-mean error and the final training loss.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from torch import nn

from lerobot_lpaf.policy.encoders import ViTEncoder


class ConvStem(nn.Module):
    """Three stride-2 3x3 convolutions: (B, 3, 96, 96) -> (B, 144, width) tokens with a learned position."""

    def __init__(self, width: int = 128, tokens: int = 144):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(3, 32, 3, 2, 1),
            nn.GELU(),
            nn.Conv2d(32, 64, 3, 2, 1),
            nn.GELU(),
            nn.Conv2d(64, width, 3, 2, 1),
        )
        self.pos = nn.Parameter(torch.randn(1, tokens, width) * 0.02)

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (B, 3, H, W) -> (B, N, D)
        return self.net(x).flatten(2).transpose(1, 2) + self.pos


class Probe(nn.Module):
    """Encoder tokens pooled by attention with a colour query, then an MLP to (x, y)."""

    def __init__(self, encoder: nn.Module, n_tasks: int, width: int = 128):
        super().__init__()
        self.encoder = encoder
        self.query = nn.Embedding(n_tasks, width)
        self.key = nn.Linear(width, width)
        self.out = nn.Sequential(nn.Linear(width, width), nn.GELU(), nn.Linear(width, 2))

    def forward(self, images: torch.Tensor, task: torch.Tensor) -> torch.Tensor:  # -> (B, 2)
        tokens = self.encoder(images)  # (B, N, D)
        q = self.query(task)[:, None]  # (B, 1, D)
        attn = torch.softmax((q * self.key(tokens)).sum(-1) / tokens.shape[-1] ** 0.5, dim=-1)  # (B, N)
        return self.out((attn[..., None] * tokens).sum(1))


ENCODERS = {
    # lpaf's default encoder: 4x4 patchify + 3x3 stride-2 conv to a 12x12 grid, no transformer blocks
    "lpaf_default": lambda: ViTEncoder((96, 96), 8, 128, 0, 4, 2.0, stem="conv"),
    # the earlier default: a patchify ViT, patch 12 (8x8 grid), 3 blocks (--policy.vision_stem=patch
    # --policy.vision_patch_size=12 --policy.vision_depth=3)
    "vit_p12": lambda: ViTEncoder((96, 96), 12, 128, 3, 4, 2.0, stem="patch"),
    # three stride-2 3x3 convolutions (12x12 grid): the first encoder that passed this probe
    "convstem": lambda: ConvStem(),
}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", required=True, help="a buttons3d dataset recorded by lpaf-record")
    p.add_argument("--repo-id", default="local/probe", help="its repo id")
    p.add_argument("--encoder", choices=sorted(ENCODERS), default="lpaf_default", help="encoder to probe")
    p.add_argument("--steps", type=int, default=1500, help="training steps (batch 64)")
    p.add_argument("--lr", type=float, default=1e-3, help="AdamW learning rate")
    p.add_argument("--seed", type=int, default=0, help="torch seed")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = p.parse_args()
    torch.manual_seed(args.seed)
    if args.threads:
        torch.set_num_threads(args.threads)

    ds = LeRobotDataset(args.repo_id, root=args.root)
    hf = ds.hf_dataset.with_format(None)
    ep = np.array(hf["episode_index"])
    task = torch.tensor(np.array(hf["task_index"]))
    act = np.array(hf["action"])
    final = {e: act[np.where(ep == e)[0][-1]] for e in np.unique(ep)}
    target = torch.tensor(np.stack([final[e] for e in ep]), dtype=torch.float32)  # (N, 2)
    images = torch.stack([ds[i]["observation.images.global"] for i in range(len(ds))])  # (N, 3, H, W)
    images = (images - 0.45) / 0.25
    train = torch.tensor(ep < int(0.85 * (ep.max() + 1)))
    mean, std = target[train].mean(0), target[train].std(0)

    model = Probe(ENCODERS[args.encoder](), n_tasks=int(task.max()) + 1)
    opt = torch.optim.AdamW(model.parameters(), args.lr)
    train_idx, test_idx = torch.where(train)[0], torch.where(~train)[0]
    t0 = time.perf_counter()
    for _ in range(args.steps):
        b = train_idx[torch.randint(len(train_idx), (64,))]
        loss = F.l1_loss(model(images[b], task[b]), (target[b] - mean) / std)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = torch.cat([model(images[i], task[i]) for i in test_idx.split(256)]) * std + mean
    err = (pred - target[test_idx]).norm(dim=-1).mean().item()
    base = (mean - target[test_idx]).norm(dim=-1).mean().item()
    n_train, n_test = len(np.unique(ep[train.numpy()])), len(np.unique(ep[~train.numpy()]))
    print(
        f"command: python examples/probe_button_localisation.py --root {args.root} --encoder {args.encoder} "
        f"--steps {args.steps} --lr {args.lr} --seed {args.seed}"
    )
    print(
        f"{args.encoder}: {n_train} training / {n_test} held-out episodes; held-out error {err:.0f} px, "
        f"predict-the-mean {base:.0f} px; final training loss {loss.item():.3f}; {time.perf_counter() - t0:.0f}s"
    )


if __name__ == "__main__":
    main()

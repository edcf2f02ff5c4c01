"""Training cost of encoder variants on a CPU: forward + backward + AdamW step for a batch of 96x96 images.

    python examples/bench_encoder_stems.py --batch 128 --repeats 5

Compares lpaf's default encoder (4x4 patchify + 3x3 stride-2 conv, 12x12 tokens, no transformer blocks) with three
stride-2 3x3 convolutions (same grid; the encoder that first passed examples/probe_button_localisation.py) and the
earlier default patchify ViT (patch 12, 3 blocks). Prints milliseconds per step (median) and the ratio to the default.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from probe_button_localisation import ENCODERS  # the sibling script: the same encoder variants as the probe
from torch import nn

VARIANTS = {
    "lpaf default (patchify-4 + conv s2, depth 0)": ENCODERS["lpaf_default"],
    "three stride-2 3x3 convs": ENCODERS["convstem"],
    "patchify ViT p12, 3 blocks (earlier default)": ENCODERS["vit_p12"],
}


def step_ms(model: nn.Module, images: torch.Tensor, repeats: int) -> float:
    opt = torch.optim.AdamW(model.parameters())
    times = []
    for i in range(repeats + 1):  # the first step warms up
        t0 = time.perf_counter()
        model(images).float().mean().backward()
        opt.step()
        opt.zero_grad()
        if i:
            times.append(1000 * (time.perf_counter() - t0))
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--batch", type=int, default=128, help="images per step (a batch of 64 with global + wrist)"
    )
    p.add_argument("--repeats", type=int, default=5, help="timed steps per variant (median reported)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    images = torch.randn(args.batch, 3, 96, 96)
    results = {name: step_ms(make(), images, args.repeats) for name, make in VARIANTS.items()}
    base = next(iter(results.values()))
    print(
        f"command: python examples/bench_encoder_stems.py --batch {args.batch} --repeats {args.repeats} "
        f"--threads {args.threads} (torch threads: {torch.get_num_threads()})"
    )
    for name, ms in results.items():
        print(f"{name:48s} {ms:8.0f} ms/step  {ms / base:5.2f}x the default")


if __name__ == "__main__":
    main()

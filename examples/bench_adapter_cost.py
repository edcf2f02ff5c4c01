"""Cost of ``lpaf_adapter`` against the policy it wraps: parameters and CPU latency of one model call.

Both checkpoints are loaded as lerobot-eval loads them. Each call is ``predict_action_chunk`` on a batch of one
normalised observation (random images, the checkpoint's image size), so the whole model runs every time (no
action queue). The adapter is timed as within an episode (its rectify corners tracked from the previous call)
and at an episode's first call (``reset()`` before each call: the regressor, then the full refinement). The
three variants are interleaved over ``--rounds`` blocks; the figure is the median block. Usage::

    python examples/bench_adapter_cost.py --base runs/buttons3d_act_landmark_small/train/act_reference/checkpoints/last/pretrained_model \
        --adapter runs/buttons3d_act_landmark_small/train/act_lpaf_rect_s3/checkpoints/last/pretrained_model \
        [--iters 10] [--rounds 20] [--threads N]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch
from lerobot.configs import FeatureType

from lerobot_lpaf.tools.common.loading import load_policy


def observation(policy: torch.nn.Module) -> dict[str, torch.Tensor]:
    """A batch of one: every visual and state input feature of the policy's config, random."""
    torch.manual_seed(0)
    return {
        key: torch.rand(1, *ft.shape) if ft.type is FeatureType.VISUAL else torch.randn(1, *ft.shape)
        for key, ft in policy.config.input_features.items()
        if ft.type in (FeatureType.VISUAL, FeatureType.STATE)
    }


def count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the base policy's pretrained_model folder")
    parser.add_argument("--adapter", required=True, help="the lpaf_adapter checkpoint that wraps it")
    parser.add_argument("--iters", type=int, default=10, help="calls per timed block")
    parser.add_argument("--rounds", type=int, default=20, help="interleaved blocks per variant")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print("command:", " ".join(["python", *sys.argv]))
    base, _, _ = load_policy(args.base)
    adapter, _, _ = load_policy(args.adapter, required_type="lpaf_adapter", tool="--adapter")
    obs = observation(base)
    print(f"torch {torch.__version__}, {args.threads} threads, inputs {sorted(obs)}, batch 1")

    def call(policy: torch.nn.Module, first: bool) -> None:
        if first:
            policy.reset()
        policy.predict_action_chunk(dict(obs))

    variants = {"base": (base, False), "adapter": (adapter, False), "adapter@reset": (adapter, True)}
    times: dict[str, list[float]] = {v: [] for v in variants}
    with torch.inference_mode():
        for policy, first in variants.values():  # warm-up
            policy.reset()
            for _ in range(5):
                call(policy, first)
        for _ in range(args.rounds):
            for variant, (policy, first) in variants.items():
                policy.reset()
                call(policy, False)  # an episode's first call, untimed
                start = time.perf_counter()
                for _ in range(args.iters):
                    call(policy, first)
                times[variant].append((time.perf_counter() - start) / args.iters * 1e3)

    base_params, fusion_params = count(base), count(adapter.fusion)
    base_ms = statistics.median(times["base"])
    print(f"\nbase ({base.config.type}) parameters {base_params}; adapter parameters {count(adapter)}")
    print(f"fusion parameters {fusion_params} = {100 * fusion_params / base_params:.2f}% of the base\n")
    print(f"{'variant':14s} {'ms/call':>8s} {'vs base':>9s}")
    for variant in variants:
        ms = statistics.median(times[variant])
        print(f"{variant:14s} {ms:8.2f} {100 * (ms / base_ms - 1):+8.1f}%")
    print("\n(median over interleaved blocks of the mean ms per predict_action_chunk call)")


if __name__ == "__main__":
    main()

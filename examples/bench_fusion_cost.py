"""Cost of each LPAF fusion type: parameters and CPU latency of ``select_action`` (96x96, global + wrist).

Every call empties the action queue first, so each ``select_action`` runs the whole model (encoder, fusion,
decoder). To isolate the fusion's cost, one policy instance is timed with its ``fusion`` module swapped for
each type's (interleaved over several rounds, same weights everywhere else) and compared with ``none``.
``rectify`` is timed twice: ``rectify`` as within an episode (its corners tracked from the previous call) and
``rectify@reset`` as the first call of an episode (the regressor, then its refinement). Parameter counts come
from a policy built with each fusion type. Random images and a random template: rectify's confidence check
rejects its fits there, so its figures are those of the fallback path; its cost on real frames against
``fusion_type=none`` is what ``examples/bench_rectify_cost.py`` measures. Usage::

    python examples/bench_fusion_cost.py [--size 96] [--iters 20] [--rounds 40] [--threads N] [--fusion-hidden-dim 64]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS, OBS_STATE

from lerobot_lpaf.policy import LpafConfig, LpafPolicy

FUSIONS = ("none", "mlp", "mixer", "attention", "warp", "rectify", "affine")


def build(fusion: str, size: int, hidden_dim: int = 64, **overrides) -> LpafPolicy:
    """A seeded lpaf policy in eval mode (global + wrist camera at ``size``, 2-d state and action), with
    ``fusion_type=fusion`` and any other LpafConfig ``overrides``."""
    cfg = LpafConfig(
        fusion_type=fusion, fusion_hidden_dim=hidden_dim, device="cpu", push_to_hub=False, **overrides
    )
    cfg.input_features = {
        "observation.images.global": PolicyFeature(FeatureType.VISUAL, (3, size, size)),
        "observation.images.wrist": PolicyFeature(FeatureType.VISUAL, (3, size, size)),
        OBS_STATE: PolicyFeature(FeatureType.STATE, (2,)),
    }
    cfg.output_features = {ACTION: PolicyFeature(FeatureType.ACTION, (2,))}
    torch.manual_seed(0)
    policy = LpafPolicy(cfg).eval()
    if fusion == "rectify":  # a trained rectify fusion refines against its template: give it one
        policy.fusion.update_template(torch.rand(1, 3, size, size))
    return policy


def observation(size: int) -> dict[str, torch.Tensor]:
    """One random normalised observation (batch 1) of :func:`build`'s policies, with a 16-token task."""
    return {
        "observation.images.global": torch.rand(1, 3, size, size),
        "observation.images.wrist": torch.rand(1, 3, size, size),
        OBS_STATE: torch.rand(1, 2),
        OBS_LANGUAGE_TOKENS: torch.randint(1, 1024, (1, 16)),
        OBS_LANGUAGE_ATTENTION_MASK: torch.ones(1, 16, dtype=torch.bool),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--iters", type=int, default=20, help="calls per timed block")
    parser.add_argument("--rounds", type=int, default=40, help="interleaved blocks per fusion type")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads())
    parser.add_argument(
        "--fusion-hidden-dim", type=int, default=64, help="policy.fusion_hidden_dim of every fusion"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print("command:", " ".join(["python", *sys.argv]))
    print(
        f"torch {torch.__version__}, {args.threads} threads, image {args.size}x{args.size}, global + wrist, batch 1"
    )

    obs = observation(args.size)
    print(f"fusion_hidden_dim {args.fusion_hidden_dim}")
    policies = {f: build(f, args.size, args.fusion_hidden_dim) for f in FUSIONS}
    params = {
        f: (sum(p.numel() for p in pol.parameters()), sum(p.numel() for p in pol.fusion.parameters()))
        for f, pol in policies.items()
    }
    timed = build("none", args.size)
    # (module, whether every call is the first of an episode: reset() also forgets rectify's tracked corners)
    variants = {f: (p.fusion, False) for f, p in policies.items()}
    variants["rectify@reset"] = (policies["rectify"].fusion, True)
    times: dict[str, list[float]] = {v: [] for v in variants}

    def call(first: bool) -> None:
        if first:
            timed.reset()
        else:
            timed._action_queue.clear()
        timed.select_action(obs)

    with torch.inference_mode():
        for module, first in variants.values():  # warm-up
            timed.fusion = module
            timed.reset()
            for _ in range(20):
                call(first)
        for _ in range(args.rounds):
            for variant, (module, first) in variants.items():
                timed.fusion = module
                timed.reset()
                timed.select_action(obs)  # an episode's first call, untimed
                start = time.perf_counter()
                for _ in range(args.iters):
                    call(first)
                times[variant].append((time.perf_counter() - start) / args.iters * 1e3)

    base_params = params["none"][0]
    base_ms = statistics.median(times["none"])
    print(
        f"\n{'fusion':13s} {'params':>10s} {'fusion params':>14s} {'% of none':>10s} {'ms/call':>8s} "
        f"{'extra latency':>14s}"
    )
    for variant in variants:
        total, fparams = params[variant.split("@")[0]]
        ms = statistics.median(times[variant])
        print(
            f"{variant:13s} {total:10d} {fparams:14d} {100 * fparams / base_params:9.2f}% {ms:8.3f} "
            f"{100 * (ms / base_ms - 1):+13.1f}%"
        )
    print(
        "\n(median over interleaved blocks of the mean ms per select_action call; targets: mlp <= 2% params, <= 5% latency)"
    )


if __name__ == "__main__":
    main()

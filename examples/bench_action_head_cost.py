"""Cost of the flow action head at inference: ``predict_action_chunk`` of an lpaf policy with
``action_head=flow`` (at each of ``--flow-steps``) against the same policy with the L1 head, batch 1, global +
wrist camera, the config's default fusion (``mlp``, as in the cost figures published with it) and sizes,
``action_state_skip`` (the pusht3d stage-1 settings; the fusion adds the same cost to both heads).

The cost does not depend on the weights, so both are freshly built (seeded) and read the same random
observation. Interleaved blocks of ``--iters`` calls per variant, under ``torch.inference_mode()``; medians of
the mean ms per call by the process's CPU time (steadier on a machine other processes share) and by the wall
clock. Usage::

    python examples/bench_action_head_cost.py [--size 64] [--flow-steps 5,10,20] [--iters 20] [--rounds 20] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch
from bench_fusion_cost import build, observation  # the sibling script: the same policy sizes and observation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=64, help="image height and width of both cameras")
    parser.add_argument("--flow-steps", default="5,10,20", help="comma-separated flow_steps values to time")
    parser.add_argument("--iters", type=int, default=20, help="calls per timed block")
    parser.add_argument("--rounds", type=int, default=20, help="interleaved blocks per variant")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print("command:", " ".join(["python", *sys.argv]))
    print(
        f"torch {torch.__version__}, {args.threads} threads, image {args.size}x{args.size}, global + wrist, batch 1"
    )

    obs = observation(args.size)
    variants = {"l1": build("mlp", args.size, action_head="l1", action_state_skip=True)}
    for steps in (int(s) for s in args.flow_steps.split(",")):
        variants[f"flow, {steps} steps"] = build(
            "mlp", args.size, action_head="flow", flow_steps=steps, action_state_skip=True
        )
    cpu: dict[str, list[float]] = {v: [] for v in variants}
    wall: dict[str, list[float]] = {v: [] for v in variants}
    with torch.inference_mode():
        for policy in variants.values():  # warm-up
            for _ in range(10):
                policy.predict_action_chunk(obs)
        for _ in range(args.rounds):
            for name, policy in variants.items():
                c0, w0 = time.process_time(), time.perf_counter()
                for _ in range(args.iters):
                    policy.predict_action_chunk(obs)
                cpu[name].append((time.process_time() - c0) / args.iters * 1e3)
                wall[name].append((time.perf_counter() - w0) / args.iters * 1e3)

    base = statistics.median(cpu["l1"])
    print(f"\n{'head':16s} {'CPU ms/call':>12s} {'x l1':>6s} {'wall ms/call':>13s}")
    for name in variants:
        ms = statistics.median(cpu[name])
        print(f"{name:16s} {ms:12.2f} {ms / base:6.2f} {statistics.median(wall[name]):13.2f}")
    print("\n(medians over interleaved blocks of the mean per predict_action_chunk call)")


if __name__ == "__main__":
    main()

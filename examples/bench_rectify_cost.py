"""Cost of the ``rectify`` fusion at inference: ``predict_action_chunk`` of a rectify checkpoint against the same
policy with ``fusion_type=none``, within an episode and at an episode's first call (issue 21's targets:
<= 1.5x and <= 3x on the project's 2-core machine).

The ``none`` twin is a copy of the loaded checkpoint with its fusion module replaced by the identity (same
encoder, decoder and weights; the global image is not rectified). Both read the same real observations: a few
buttons3d episodes rendered at ``--azimuth`` (the scripted expert acts, the frames are preprocessed by the
checkpoint's own preprocessor once, before timing). Every episode starts with ``reset()`` (rectify forgets its
tracked corners), its first call is timed alone and the following ``--calls - 1`` calls as the within-episode
cost; the two policies alternate episode by episode, under ``torch.inference_mode()`` as in lerobot-eval.
Medians over episodes and rounds, by the wall clock and by the process's CPU time (steadier on a machine other
processes share). Usage::

    python examples/bench_rectify_cost.py [--checkpoint examples/checkpoints/buttons3d_regressor_3seeds/seed0/lpaf_rect]
        [--azimuth 45] [--episodes 8] [--calls 10] [--rounds 3] [--threads 1] [--no-landmark] [--starts 1,5]

``--starts`` times the rectify policy once per value of its ``fusion_refine_starts`` (the starts of an
episode's first fit), each as its own row of the same run.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from pathlib import Path

import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]


def render_episodes(
    task_env: str, azimuth: float, episodes: int, calls: int, landmark: bool
) -> list[list[dict]]:
    """``episodes`` x ``calls`` raw observation batches (the expert acts between them), as lerobot-eval gives them."""
    import gymnasium as gym

    import lerobot_lpaf.envs  # noqa: F401
    from lerobot_lpaf.envs.experts import make_expert

    env = gym.make(
        task_env, disable_env_checker=True, landmark=landmark, image_size=96, camera_azimuth=azimuth
    )
    expert = make_expert(env)
    out = []
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=episode)
            expert.reset(env)
            frames = []
            for _ in range(calls):

                def image(key: str, obs: dict = obs) -> torch.Tensor:
                    return torch.from_numpy(obs["pixels"][key].copy()).permute(2, 0, 1).float().div(255)[None]

                frames.append(
                    {
                        "observation.images.global": image("global"),
                        "observation.images.wrist": image("wrist"),
                        "observation.state": torch.from_numpy(obs["agent_pos"].copy())[None],
                        "task": [env.unwrapped.task_description],
                    }
                )
                obs, _, terminated, truncated, _ = env.step(expert.act(env))
                if terminated or truncated:
                    obs, _ = env.reset(seed=1000 + episode)  # same camera; more frames of the episode's scene
                    expert.reset(env)
            out.append(frames)
    finally:
        env.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--checkpoint", default=str(ROOT / "examples/checkpoints/buttons3d_regressor_3seeds/seed0/lpaf_rect")
    )
    parser.add_argument("--azimuth", type=float, default=45.0, help="global camera azimuth (deg)")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--calls", type=int, default=10, help="predict_action_chunk calls per episode")
    parser.add_argument("--rounds", type=int, default=3, help="passes over the episodes per policy")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--landmark", action=argparse.BooleanOptionalAction, default=True, help="the scene with the landmark"
    )
    parser.add_argument(
        "--starts",
        default=None,
        help="comma list of fusion_refine_starts to time, each its own row (default: 1 and the checkpoint's)",
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from lerobot_lpaf.envs import BUTTONS3D_ID
    from lerobot_lpaf.tools.common.loading import load_policy

    print("command:", " ".join(["python", *sys.argv]))
    rect, pre, _ = load_policy(args.checkpoint, "cpu", required_type="lpaf", tool="the benchmark")
    if rect.config.fusion_type != "rectify":
        raise SystemExit(f"{args.checkpoint} has fusion_type={rect.config.fusion_type!r}, not 'rectify'")
    none = copy.deepcopy(rect)
    none.fusion = nn.Identity()
    none.config = copy.deepcopy(rect.config)
    none.config.fusion_type = "none"
    cfg = rect.config
    starts = (
        [int(v) for v in args.starts.split(",")] if args.starts else sorted({1, cfg.fusion_refine_starts})
    )
    print(
        f"torch {torch.__version__}, {args.threads} thread(s), checkpoint {args.checkpoint} (shipped weights; "
        f"none: the same weights, fusion replaced by the identity), rectify settings: refine_iters "
        f"{cfg.fusion_refine_iters}, track_iters {cfg.fusion_track_iters}, track_every "
        f"{cfg.fusion_track_every}, min_score {cfg.fusion_min_score}, refine_starts as in each row's name"
    )
    frames = render_episodes(BUTTONS3D_ID, args.azimuth, args.episodes, args.calls, args.landmark)
    batches = [[pre(copy.deepcopy(f)) for f in episode] for episode in frames]
    print(
        f"buttons3d at azimuth {args.azimuth:g} deg: {args.episodes} episodes x {args.calls} calls, {args.rounds} rounds"
    )

    # (clock, policy) -> first-call times and within-episode times per call (ms): wall clock, and the process's
    # CPU time, which other processes on a shared machine disturb less.
    clocks = {"wall": time.perf_counter, "cpu": time.process_time}
    policies = {"none": none}
    for k in starts:
        policies[f"rectify s{k}"] = copy.deepcopy(rect)
        policies[f"rectify s{k}"].fusion.refine_starts = k
    first = {(c, p): [] for c in clocks for p in policies}
    within = {(c, p): [] for c in clocks for p in policies}

    def timed(fn) -> dict[str, float]:
        start = {c: clock() for c, clock in clocks.items()}
        fn()
        return {c: (clock() - start[c]) * 1e3 for c, clock in clocks.items()}

    with torch.inference_mode():
        for policy in policies.values():  # warm-up
            policy.reset()
            for batch in batches[0]:
                policy.predict_action_chunk(batch)
        for _ in range(args.rounds):
            for episode in batches:
                for name, policy in policies.items():
                    policy.reset()
                    for c, ms in timed(lambda p=policy, e=episode: p.predict_action_chunk(e[0])).items():
                        first[c, name].append(ms)

                    def rest(p=policy, e=episode) -> None:
                        for batch in e[1:]:
                            p.predict_action_chunk(batch)

                    for c, ms in timed(rest).items():
                        within[c, name].append(ms / max(1, len(episode) - 1))

    for c in clocks:
        base_first, base_within = statistics.median(first[c, "none"]), statistics.median(within[c, "none"])
        print(
            f"\n{c} time    {'first call ms':>14s} {'x none':>7s} {'within episode ms':>18s} {'x none':>7s}"
        )
        for name in policies:
            f_ms, w_ms = statistics.median(first[c, name]), statistics.median(within[c, name])
            print(f"{name:13s} {f_ms:13.2f} {f_ms / base_first:7.2f} {w_ms:18.2f} {w_ms / base_within:7.2f}")
    print(
        "\n(medians over episodes and rounds of predict_action_chunk, batch 1, CPU; wall: elapsed time, cpu: this "
        "process's CPU time; targets: within <= 1.5x, first <= 3x)"
    )


if __name__ == "__main__":
    main()

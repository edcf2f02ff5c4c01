"""Success rate of the scripted experts (lerobot_lpaf.envs.experts) on PushT-3D and Buttons-3D.

Runs ``--episodes`` seeded episodes per env at the EnvConfig defaults (the same env lerobot-eval builds) and
prints the success rate with a 95% Wilson interval, mean episode length and wall time.

    python examples/bench_experts.py --env all --episodes 100
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time

import gymnasium as gym
import numpy as np
from lerobot.envs.factory import make_env_config

import lerobot_lpaf  # noqa: F401  (registers the env types)
from lerobot_lpaf.envs.experts import make_expert
from lerobot_lpaf.tools.common.stats import wilson_interval


def run(env_type: str, episodes: int, seed_start: int) -> dict:
    cfg = make_env_config(env_type)
    env = gym.make(cfg.gym_id, **cfg.gym_kwargs)
    expert = make_expert(env)
    successes, lengths, failed = 0, [], []
    start = time.perf_counter()
    for seed in range(seed_start, seed_start + episodes):
        env.reset(seed=seed)
        expert.reset(env)
        terminated = truncated = False
        steps, info = 0, {}
        while not (terminated or truncated):
            _, _, terminated, truncated, info = env.step(expert.act(env))
            steps += 1
        successes += bool(info["is_success"])
        lengths.append(steps)
        if not info["is_success"]:
            failed.append(seed)
    elapsed = time.perf_counter() - start
    env.close()
    lo, hi = wilson_interval(successes, episodes)
    return {
        "env": env_type,
        "episodes": episodes,
        "successes": successes,
        "rate": successes / episodes,
        "wilson95": (lo, hi),
        "mean_steps": float(np.mean(lengths)),
        "max_steps": int(np.max(lengths)),
        "seconds": elapsed,
        "failed_seeds": failed,
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", choices=["pusht3d", "buttons3d", "all"], default="all")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed-start", type=int, default=0)
    args = parser.parse_args()
    print("command:", shlex.join([sys.executable, *sys.argv]))
    for env_type in ["pusht3d", "buttons3d"] if args.env == "all" else [args.env]:
        r = run(env_type, args.episodes, args.seed_start)
        lo, hi = r["wilson95"]
        print(
            f"{r['env']}: success {r['successes']}/{r['episodes']} = {r['rate']:.1%} "
            f"(95% Wilson [{lo:.1%}, {hi:.1%}]), mean steps {r['mean_steps']:.1f} (max {r['max_steps']}), "
            f"{r['seconds']:.1f} s ({r['seconds'] / r['episodes']:.2f} s/episode), "
            f"seeds {args.seed_start}..{args.seed_start + args.episodes - 1}, failed seeds {r['failed_seeds']}"
        )


if __name__ == "__main__":
    main()

"""Does MetaWorld's scripted expert solve each task through our ``metaworld_mv`` env? (issue 25, task choice)

For each task of --tasks, runs the expert (``make_expert``, what lpaf-record uses) on seeds 0 .. --episodes - 1
with ``MetaWorldMVEnv(obs_type="state")`` (nothing is rendered), at most 500 steps, ending at MetaWorld's success.
Prints per task the successes and the steps each success took; --json-out writes the same.

    PYTHONPATH=. MUJOCO_GL=egl python examples/metaworld_diag/expert_check.py --tasks door-open-v3,push-v3
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch  # noqa: F401  (torch before the first EGL context: examples/docs/metaworld_feasibility.md, section 3)

from lerobot_lpaf.envs.experts import make_expert
from lerobot_lpaf.envs.metaworld.env import MetaWorldMVEnv


def check(task: str, episodes: int) -> dict:
    start = time.perf_counter()
    env = MetaWorldMVEnv(task=task, obs_type="state", episode_length=500)
    expert = make_expert(env)
    steps: list[int | None] = []
    for seed in range(episodes):
        env.reset(seed=seed)
        expert.reset(env)
        info: dict = {}
        n_steps = 0
        while True:
            _, _, terminated, truncated, info = env.step(expert.act(env))
            n_steps += 1
            if terminated or truncated:  # truncated at the env's 500 steps
                break
        steps.append(n_steps if info.get("is_success") else None)
    env.close()
    done = [s for s in steps if s is not None]
    return {
        "successes": len(done),
        "episodes": episodes,
        "steps": steps,
        "mean_steps": float(np.mean(done)) if done else None,
        "wall_s": round(time.perf_counter() - start, 1),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tasks", required=True, help="comma-separated MetaWorld v3 tasks")
    p.add_argument("--episodes", type=int, default=10, help="episodes per task, seeds 0.. (default 10)")
    p.add_argument("--json-out", help="write the results here")
    args = p.parse_args()
    out = {}
    for task in args.tasks.split(","):
        out[task] = check(task, args.episodes)
        print(task, json.dumps(out[task]), flush=True)
    if args.json_out:
        with open(args.json_out, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()

"""Env throughput of PushT-3D / Buttons-3D: env steps per second with both cameras (global + wrist).

For each image size: a single env in this process (one core), with the time split into physics (20 x 5 ms
MuJoCo steps + success check) and rendering (two cameras); then lerobot's ``make_env`` vector envs
(SyncVectorEnv in this process, AsyncVectorEnv with one worker per env) stepping ``--n-envs`` envs.
Each figure is the median of ``--repeats`` runs.

    python examples/bench_env_throughput.py --sizes 96 128 --steps 600 --n-envs 2 --repeats 3

Mesa's llvmpipe rasteriser may use several threads; set LP_NUM_THREADS=1 to measure one core strictly.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time

import numpy as np
from lerobot.envs.factory import make_env, make_env_config

import lerobot_lpaf  # noqa: F401  (registers the env types)
from lerobot_lpaf.envs.buttons3d import Buttons3DEnv
from lerobot_lpaf.envs.pusht3d import PushT3DEnv

ENV_CLASSES = {"pusht3d": PushT3DEnv, "buttons3d": Buttons3DEnv}


def _actions(n: int, n_envs: int | None = None, seed: int = 0) -> np.ndarray:
    """A random walk of pusher targets (touches the block / buttons now and then), px."""
    rng = np.random.default_rng(seed)
    shape = (n, 2) if n_envs is None else (n, n_envs, 2)
    return np.clip(256 + np.cumsum(rng.normal(0, 25, size=shape), axis=0), 30, 480).astype(np.float32)


def bench_single(env_type: str, size: int, steps: int) -> dict:
    env = ENV_CLASSES[env_type](image_size=size)
    actions = _actions(steps)
    env.reset(seed=0)
    env.step(actions[0])  # warm-up: renderers, GL context
    start = time.perf_counter()
    for i, action in enumerate(actions):
        _, _, terminated, _, _ = env.step(action)
        if terminated:
            env.reset(seed=i)
    total = time.perf_counter() - start
    # Same work split in two: physics (control step + success check) and rendering (both cameras).
    env.reset(seed=0)
    physics = render = 0.0
    for action in actions:
        t0 = time.perf_counter()
        env.sim.control_step(action)
        env._evaluate()
        t1 = time.perf_counter()
        env._get_obs()
        render += time.perf_counter() - t1
        physics += t1 - t0
    env.close()
    return {
        "steps_per_s": steps / total,
        "physics_frac": physics / (physics + render),
        "render_ms": 1e3 * render / steps,
        "physics_ms": 1e3 * physics / steps,
    }


def bench_vector(env_type: str, size: int, steps: int, n_envs: int, use_async: bool) -> float:
    cfg = make_env_config(env_type, image_size=size, episode_length=10_000)
    envs = make_env(cfg, n_envs=n_envs, use_async_envs=use_async)
    vec = next(iter(next(iter(envs.values())).values()))  # one suite, one task
    actions = _actions(steps, n_envs)
    vec.reset(seed=list(range(n_envs)))
    vec.step(actions[0])
    start = time.perf_counter()
    for action in actions:
        vec.step(action)
    total = time.perf_counter() - start
    vec.close()
    return steps * n_envs / total


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--envs", nargs="+", default=["pusht3d", "buttons3d"], choices=list(ENV_CLASSES))
    parser.add_argument("--sizes", nargs="+", type=int, default=[96, 128])
    parser.add_argument("--steps", type=int, default=600, help="env steps per measurement (per env)")
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3, help="report the median of this many runs")
    args = parser.parse_args()
    print("command:", shlex.join([sys.executable, *sys.argv]))
    print(f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}, cores={os.cpu_count()}, cameras: global + wrist")
    for env_type in args.envs:
        for size in args.sizes:
            runs = [bench_single(env_type, size, args.steps) for _ in range(args.repeats)]
            single = {key: float(np.median([r[key] for r in runs])) for key in runs[0]}
            sync = float(
                np.median(
                    [
                        bench_vector(env_type, size, args.steps, args.n_envs, False)
                        for _ in range(args.repeats)
                    ]
                )
            )
            asyn = float(
                np.median(
                    [bench_vector(env_type, size, args.steps, args.n_envs, True) for _ in range(args.repeats)]
                )
            )
            print(
                f"{env_type} {size}x{size}: single env {single['steps_per_s']:.0f} steps/s "
                f"(physics {single['physics_ms']:.2f} ms = {single['physics_frac']:.0%}, "
                f"rendering 2 cameras {single['render_ms']:.2f} ms = {1 - single['physics_frac']:.0%}); "
                f"make_env x{args.n_envs}: sync {sync:.0f} steps/s, async {asyn:.0f} steps/s (all envs together)"
            )


if __name__ == "__main__":
    main()

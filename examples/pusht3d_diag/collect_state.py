"""Run the pusht3d scripted expert without rendering and save every frame's state and action (pusht3d diagnosis).

Per frame: agent_pos (2,), block pose (x, y, angle) (3,), the expert's action (2,), coverage, episode index, the
expert's plan count (a new value: the frame where it planned a new push).
Per episode: seed, success, steps, max coverage, start coverage. Prints the expert's success rate and coverage.

    python examples/pusht3d_diag/collect_state.py --episodes 20 --out runs/pusht3d_diag/expert20.npz

--travel-cost / --switch-margin: the consistent PushTExpert options (0, 0: the default expert, lpaf-record's).
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import lerobot_lpaf  # noqa: F401  (registers the envs)
from lerobot_lpaf.envs import PUSHT3D_ID
from lerobot_lpaf.envs.experts import PushTExpert
from lerobot_lpaf.envs.pusht3d import initial_coverage


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed-start", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=300)
    p.add_argument("--env-kwargs", default="{}", help="JSON kwargs for the env (e.g. an easier start)")
    p.add_argument("--travel-cost", type=float, default=0.0, help="PushTExpert travel_cost (0: default)")
    p.add_argument(
        "--switch-margin", type=float, default=0.0, help="PushTExpert switch_margin_px (0: default)"
    )
    p.add_argument("--out", required=True)
    args = p.parse_args()
    env = gym.make(PUSHT3D_ID, obs_type="state", episode_length=args.max_steps, **json.loads(args.env_kwargs))
    base = env.unwrapped
    expert = PushTExpert(travel_cost=args.travel_cost, switch_margin_px=args.switch_margin)
    frames = {k: [] for k in ("agent", "block", "action", "coverage", "episode", "plan")}
    eps = {k: [] for k in ("seed", "success", "steps", "max_coverage", "start_coverage")}
    t0 = time.perf_counter()
    for i, seed in enumerate(range(args.seed_start, args.seed_start + args.episodes)):
        obs, info = env.reset(seed=seed)
        expert.reset(env)
        start_cov = info["coverage"]
        done, steps, max_cov = False, 0, start_cov
        while not done:
            action = expert.act(env)
            frames["agent"].append(obs["agent_pos"].copy())
            frames["block"].append(base.block_pose().copy())
            frames["action"].append(action.copy())
            frames["coverage"].append(info["coverage"])
            frames["episode"].append(i)
            frames["plan"].append(expert.n_plans)
            obs, _, term, trunc, info = env.step(action)
            steps += 1
            max_cov = max(max_cov, info["coverage"])
            done = term or trunc
        eps["seed"].append(seed)
        eps["success"].append(bool(info["is_success"]))
        eps["steps"].append(steps)
        eps["max_coverage"].append(max_cov)
        eps["start_coverage"].append(start_cov)
    elapsed = time.perf_counter() - t0
    np.savez(
        args.out,
        **{f"frame_{k}": np.asarray(v) for k, v in frames.items()},
        **{f"ep_{k}": np.asarray(v) for k, v in eps.items()},
        expert_travel_cost=args.travel_cost,
        expert_switch_margin_px=args.switch_margin,
    )
    s = np.asarray(eps["success"])
    print(
        f"expert: {s.sum()}/{len(s)} success, mean max coverage {np.mean(eps['max_coverage']):.3f}, "
        f"mean steps {np.mean(eps['steps']):.1f} (max {np.max(eps['steps'])}), mean start coverage "
        f"{np.mean(eps['start_coverage']):.3f} (initial_coverage check {np.mean([initial_coverage(x) for x in eps['seed']]):.3f}), "
        f"{len(frames['agent'])} frames, {elapsed:.1f} s"
    )


if __name__ == "__main__":
    main()

"""Privileged state-only control for a MetaWorld task (issue 25 diagnosis, the analogue of pusht3d_diag's
train_state.py): does a small MLP fed state learn the task from the same expert demonstrations the image policy
gets? It tells perception from control.

1. Collects --demos successful expert episodes with our ``metaworld_mv`` env and our scripted expert (what
   lpaf-record uses: ``MetaWorldMVEnv`` + ``make_expert``), obs_type="state" (nothing is rendered), seeds from
   --seed-start on; per frame MetaWorld's raw 39-dim observation (``env.unwrapped.raw_observation``) and the
   expert's action (4,). Saved to OUT/expert.npz (reused by --data).
2. For each --variants entry trains an MLP (L1 loss, inputs and actions normalised by mean/std like the lpaf
   policy) that predicts a chunk of --chunk actions from:
     agent    the hand xyz + gripper (raw[0:4]): the image policy's observation.state; a floor (ignores the image)
     goal     agent + the goal position (raw[36:39]): what a perfect perception of the goal would give
     objgoal  agent + the first object's position (raw[4:7]) + the goal (push-v3 needs the puck too)
     full     the whole 39-dim observation (what the expert reads)
3. Evaluates each model closed loop, executing --exec actions per model call (each value of the list), for
   --eval-episodes episodes at seeds --eval-seed, --eval-seed + 1, ... (held out), --eval-length steps at most
   (an episode ends at MetaWorld's success); the expert too on the same seeds, as a ceiling.

Prints the success rate per variant and exec, the wall times, and writes OUT/metrics.json.

    PYTHONPATH=. MUJOCO_GL=egl python examples/metaworld_diag/state_control.py --task reach-v3 --demos 100 \
        --out runs/mw_diag/reach_100
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import lerobot_lpaf  # noqa: F401  (registers the envs)
from lerobot_lpaf.envs import METAWORLD_MV_ID
from lerobot_lpaf.envs.experts import make_expert

# Entries of MetaWorld's 39-dim observation per input variant.
VARIANTS = {
    "agent": list(range(0, 4)),
    "goal": list(range(0, 4)) + list(range(36, 39)),
    "objgoal": list(range(0, 7)) + list(range(36, 39)),
    "full": list(range(39)),
}


def make_env(task: str, episode_length: int) -> gym.Env:
    return gym.make(
        METAWORLD_MV_ID,
        disable_env_checker=True,
        task=task,
        obs_type="state",
        wrist_enabled=False,
        episode_length=episode_length,
    )


def collect(task: str, demos: int, seed_start: int, max_steps: int) -> dict[str, np.ndarray]:
    """Successful expert episodes (failed seeds are skipped, as lpaf-record does): per frame raw obs + action."""
    env = make_env(task, max_steps)
    expert = make_expert(env)
    raw, act, ep, seeds, failed = [], [], [], [], []
    seed = seed_start
    while len(seeds) < demos:
        env.reset(seed=seed)
        expert.reset(env)
        r, a, done, info = [], [], False, {}
        while not done:
            r.append(env.unwrapped.raw_observation.copy())
            a.append(expert.act(env))
            _, _, term, trunc, info = env.step(a[-1])
            done = term or trunc
        if info.get("is_success"):
            raw += r
            act += a
            ep += [len(seeds)] * len(r)
            seeds.append(seed)
        else:
            failed.append(seed)
        seed += 1
    env.close()
    return {
        "raw": np.asarray(raw),
        "action": np.asarray(act, dtype=np.float32),
        "episode": np.asarray(ep),
        "seeds": np.asarray(seeds),
        "failed_seeds": np.asarray(failed, dtype=np.int64),
    }


def chunks(actions: np.ndarray, episodes: np.ndarray, horizon: int) -> np.ndarray:
    """(N, horizon, 4): each frame's next `horizon` actions in its episode, the last one repeated at the end."""
    out = np.empty((len(actions), horizon, actions.shape[1]), dtype=np.float32)
    for e in np.unique(episodes):
        idx = np.flatnonzero(episodes == e)
        for k in range(horizon):
            out[idx, k] = actions[idx[np.minimum(np.arange(len(idx)) + k, len(idx) - 1)]]
    return out


def mlp(n_in: int, n_out: int, width: int, depth: int) -> nn.Module:
    layers, d = [], n_in
    for _ in range(depth):
        layers += [nn.Linear(d, width), nn.GELU()]
        d = width
    return nn.Sequential(*layers, nn.Linear(d, n_out))


def train(x: np.ndarray, y: np.ndarray, args) -> tuple[nn.Module, dict, list]:
    """MLP from normalised x to the normalised, flattened chunk y; returns (model, norm, loss log)."""
    norm = {
        "x_mean": x.mean(0),
        "x_std": np.maximum(x.std(0), 1e-3),  # constant entries (e.g. a missing second object) stay 0
        "y_mean": y.reshape(-1, 4).mean(0),
        "y_std": np.maximum(y.reshape(-1, 4).std(0), 1e-3),
    }
    xt = torch.from_numpy(((x - norm["x_mean"]) / norm["x_std"]).astype(np.float32))
    yt = torch.from_numpy(((y - norm["y_mean"]) / norm["y_std"]).reshape(len(y), -1).astype(np.float32))
    torch.manual_seed(args.seed)
    model = mlp(xt.shape[1], yt.shape[1], args.width, args.depth)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, args.steps)
    g = torch.Generator().manual_seed(args.seed)
    log, running = [], 0.0
    for step in range(1, args.steps + 1):
        idx = torch.randint(0, len(xt), (args.batch,), generator=g)
        loss = (model(xt[idx]) - yt[idx]).abs().mean()  # L1, as the lpaf policy's action loss
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        running += loss.item()
        if step % 100 == 0:
            log.append([step, running / 100])
            running = 0.0
    model.eval()
    return model, norm, log


def evaluate(act_fn, task: str, seeds: list[int], length: int) -> dict:
    """Closed loop: act_fn(env) -> a list of actions to execute (re-queried when they are used up)."""
    env = make_env(task, length)
    succ, steps = [], []
    for seed in seeds:
        env.reset(seed=seed)
        queue, done, info, n = [], False, {}, 0
        while not done:
            if not queue:
                queue = list(act_fn(env))
            _, _, term, trunc, info = env.step(queue.pop(0))
            n += 1
            done = term or trunc
        succ.append(bool(info.get("is_success")))
        if succ[-1]:
            steps.append(n)
    env.close()
    return {
        "success": float(np.mean(succ)),
        "n_success": int(np.sum(succ)),
        "n": len(seeds),
        "mean_steps_of_successes": float(np.mean(steps)) if steps else None,
    }


def policy_fn(model: nn.Module, norm: dict, cols: list[int], chunk: int, n_exec: int):
    def act(env) -> np.ndarray:
        x = (env.unwrapped.raw_observation[cols] - norm["x_mean"]) / norm["x_std"]
        with torch.no_grad():
            y = model(torch.from_numpy(x.astype(np.float32))[None]).numpy().reshape(chunk, 4)
        return np.clip(y * norm["y_std"] + norm["y_mean"], -1.0, 1.0)[:n_exec]

    return act


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", default="reach-v3", help="MetaWorld v3 task (default reach-v3)")
    p.add_argument(
        "--demos", type=int, default=100, help="successful expert episodes to collect (default 100)"
    )
    p.add_argument(
        "--seed-start", type=int, default=0, help="first collection seed (default 0, as lpaf-record)"
    )
    p.add_argument("--max-steps", type=int, default=500, help="collection episode length (default 500)")
    p.add_argument("--data", help="reuse an expert.npz written by an earlier run instead of collecting")
    p.add_argument(
        "--variants",
        default="agent,goal,full",
        help=f"comma-separated inputs, of {', '.join(VARIANTS)} (default agent,goal,full)",
    )
    p.add_argument("--chunk", type=int, default=10, help="actions predicted per call (default 10, lpaf's)")
    p.add_argument(
        "--exec",
        default="5,1",
        help="comma-separated actions executed per model call, each evaluated (default 5,1)",
    )
    p.add_argument("--steps", type=int, default=3000, help="training steps (default 3000)")
    p.add_argument("--batch", type=int, default=256, help="batch size (default 256)")
    p.add_argument("--lr", type=float, default=1e-3, help="AdamW learning rate, cosine decay (default 1e-3)")
    p.add_argument("--width", type=int, default=256, help="MLP hidden width (default 256)")
    p.add_argument("--depth", type=int, default=2, help="MLP hidden layers (default 2)")
    p.add_argument("--eval-episodes", type=int, default=50, help="evaluation episodes (default 50)")
    p.add_argument("--eval-seed", type=int, default=900000, help="first evaluation seed (default 900000)")
    p.add_argument(
        "--eval-length", type=int, default=150, help="evaluation episode length (default 150, as section 4)"
    )
    p.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    p.add_argument("--out", required=True, help="output folder (expert.npz, metrics.json)")
    args = p.parse_args()
    torch.set_num_threads(1)
    variants = args.variants.split(",")
    execs = [int(e) for e in args.exec.split(",")]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown or any(not 1 <= e <= args.chunk for e in execs):
        p.error(f"unknown variants {unknown} or --exec outside [1, --chunk]")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log: dict = {"args": vars(args), "variants": {}}

    t0 = time.perf_counter()
    if args.data:
        d = dict(np.load(args.data))
    else:
        d = collect(args.task, args.demos, args.seed_start, args.max_steps)
        np.savez(out / "expert.npz", **d)
    log["collect"] = {
        "s": time.perf_counter() - t0,
        "frames": len(d["raw"]),
        "episodes": len(d["seeds"]),
        "failed_seeds": d["failed_seeds"].tolist(),
        "action_saturated_frac": float(np.mean(np.abs(d["action"][:, :3]) >= 0.999)),
    }
    print(f"collect: {json.dumps(log['collect'])}", flush=True)

    seeds = list(range(args.eval_seed, args.eval_seed + args.eval_episodes))
    t0 = time.perf_counter()
    expert = make_expert(make_env(args.task, args.eval_length))
    log["expert_eval"] = evaluate(lambda env: [expert.act(env)], args.task, seeds, args.eval_length)
    log["expert_eval"]["s"] = time.perf_counter() - t0
    print(f"expert: {json.dumps(log['expert_eval'])}", flush=True)

    y = chunks(d["action"], d["episode"], args.chunk)
    for v in variants:
        t0 = time.perf_counter()
        model, norm, loss = train(d["raw"][:, VARIANTS[v]], y, args)
        res = {"train_s": time.perf_counter() - t0, "final_loss": loss[-1][1] if loss else None, "loss": loss}
        for e in execs:
            t0 = time.perf_counter()
            r = evaluate(
                policy_fn(model, norm, VARIANTS[v], args.chunk, e), args.task, seeds, args.eval_length
            )
            r["s"] = time.perf_counter() - t0
            res[f"exec{e}"] = r
            print(f"{args.task} {v} chunk {args.chunk} exec {e}: {json.dumps(r)}", flush=True)
        print(
            f"{args.task} {v}: train {res['train_s']:.1f} s, final L1 (normalised) {res['final_loss']}",
            flush=True,
        )
        log["variants"][v] = res
        (out / "metrics.json").write_text(json.dumps(log, indent=1))
    (out / "metrics.json").write_text(json.dumps(log, indent=1))


if __name__ == "__main__":
    main()

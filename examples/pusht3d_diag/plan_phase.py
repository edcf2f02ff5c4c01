"""Where in the expert's plans do the opposite pushes of multimodality.py come from? (pusht3d diagnosis)

Same close pairs as multimodality.py (nearest frame of another episode, state distance < --close px), each
frame labelled by its place in the expert's plan (collect_state.py's per-frame plan count): "start" (the frame
where the expert planned a new push), "ends" (a new plan starts within the next --chunk frames, so the chunk
crosses a plan boundary) or "mid". Reports, per pair of labels, the pairs and the share whose chunks end in
opposite directions.

    python examples/pusht3d_diag/plan_phase.py --data runs/pusht3d_diag/expert300.npz --chunk 10 --out phase.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from train_state import chunks  # noqa: E402  (same folder)


def plan_labels(plan: np.ndarray, episodes: np.ndarray, horizon: int) -> np.ndarray:
    """Per frame: "start", "ends" (next plan within ``horizon`` frames) or "mid"."""
    n = len(plan)
    start = np.r_[True, (plan[1:] != plan[:-1]) | (episodes[1:] != episodes[:-1])]
    to_next = np.full(n, n)
    nxt = None
    for t in range(n - 1, -1, -1):
        if t == n - 1 or episodes[t + 1] != episodes[t]:
            nxt = None
        to_next[t] = n if nxt is None else nxt - t
        if start[t]:
            nxt = t
    return np.where(start, "start", np.where(to_next < horizon, "ends", "mid"))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="collect_state.py output with frame_plan")
    p.add_argument("--chunk", type=int, default=10)
    p.add_argument("--samples", type=int, default=3000)
    p.add_argument("--close", type=float, default=10.0)
    p.add_argument("--out", required=True)
    args = p.parse_args()
    d = np.load(args.data)
    agent, block, act, ep, plan = (d[f"frame_{k}"] for k in ("agent", "block", "action", "episode", "plan"))
    rel = chunks(act, ep, args.chunk) - agent[:, None, :]
    s = np.concatenate([agent, block[:, :2], 60.0 * np.cos(block[:, 2:3]), 60.0 * np.sin(block[:, 2:3])], 1)
    labels = plan_labels(plan, ep, args.chunk)
    rng = np.random.default_rng(0)  # the same sample as multimodality.py
    counts: dict[str, list[int]] = {}
    for i in rng.choice(len(s), min(args.samples, len(s)), replace=False):
        dd = np.linalg.norm(s - s[i], axis=1) / np.sqrt(3)
        dd[ep == ep[i]] = np.inf
        j = int(np.argmin(dd))
        if dd[j] >= args.close:
            continue
        u, v = rel[i, -1], rel[j, -1]
        opposite = u @ v / max(np.linalg.norm(u) * np.linalg.norm(v), 1e-6) < 0
        key = "/".join(sorted((labels[i], labels[j])))
        c = counts.setdefault(key, [0, 0])
        c[0] += 1
        c[1] += int(opposite)
    n_opp = sum(c[1] for c in counts.values())
    res = {
        "chunk": args.chunk,
        "close_pairs": sum(c[0] for c in counts.values()),
        "opposite": n_opp,
        "plan_start_share_of_frames": float(np.mean(labels == "start")),
        "by_labels": {
            k: {
                "pairs": c[0],
                "opposite": c[1],
                "share_opposite": c[1] / c[0],
                "share_of_all_opposite": c[1] / n_opp,
            }
            for k, c in sorted(counts.items(), key=lambda kv: -kv[1][1])
        },
    }
    print(json.dumps(res, indent=1))
    Path(args.out).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

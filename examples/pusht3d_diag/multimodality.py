"""How multimodal are the pusht3d expert's demonstrations? (pusht3d diagnosis)

For sampled frames, the nearest frame of *another* episode in state space (pusher position, block position and
angle) is found; if the expert were a smooth function of the state, nearly identical states would get nearly
identical action chunks. Reports the action-chunk distance (mean L2 over the chunk of action - pusher position,
px) of close pairs and the share whose first moves point more than 90 degrees apart; plots both.

    python examples/pusht3d_diag/multimodality.py --data runs/pusht3d_diag/expert300.npz --out fig.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from train_state import chunks  # noqa: E402  (same folder)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--chunk", type=int, default=10)
    p.add_argument("--samples", type=int, default=3000)
    p.add_argument("--close", type=float, default=10.0, help="state distance (px-equivalent) of a close pair")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    d = np.load(args.data)
    agent, block, act, ep = (d[f"frame_{k}"] for k in ("agent", "block", "action", "episode"))
    rel = chunks(act, ep, args.chunk) - agent[:, None, :]
    # State in px-equivalents: angle scaled by the T's radius (~60 px per rad).
    s = np.concatenate([agent, block[:, :2], 60.0 * np.cos(block[:, 2:3]), 60.0 * np.sin(block[:, 2:3])], 1)
    rng = np.random.default_rng(0)
    idx = rng.choice(len(s), min(args.samples, len(s)), replace=False)
    dist_s, dist_a, angle = [], [], []
    for i in idx:
        dd = np.linalg.norm(s - s[i], axis=1) / np.sqrt(3)  # rms over the three 2D parts
        dd[ep == ep[i]] = np.inf
        j = int(np.argmin(dd))
        dist_s.append(dd[j])
        dist_a.append(np.linalg.norm(rel[i] - rel[j], axis=1).mean())
        u, v = rel[i, -1], rel[j, -1]
        c = u @ v / max(np.linalg.norm(u) * np.linalg.norm(v), 1e-6)
        angle.append(c < 0)
    dist_s, dist_a, angle = map(np.asarray, (dist_s, dist_a, angle))
    close = dist_s < args.close
    scale = np.linalg.norm(rel, axis=2).mean()
    res = {
        "frames": len(s),
        "pairs": len(idx),
        "close_pairs": int(close.sum()),
        "close_threshold_px": args.close,
        "mean_chunk_motion_px": float(scale),
        "close_mean_action_dist_px": float(dist_a[close].mean()),
        "close_median_action_dist_px": float(np.median(dist_a[close])),
        "close_share_action_dist_gt_30px": float((dist_a[close] > 30).mean()),
        "close_share_opposite_direction": float(angle[close].mean()),
    }
    print(json.dumps(res, indent=1))
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].scatter(dist_s, dist_a, s=3, alpha=0.4)
    ax[0].set_xlim(0, 60)
    ax[0].set_xlabel("state distance to nearest frame of another episode (px)")
    ax[0].set_ylabel(f"action-chunk distance (px, mean over {args.chunk})")
    ax[0].axvline(args.close, color="r", lw=0.8)
    ax[1].hist(dist_a[close], bins=40)
    ax[1].set_xlabel(f"action-chunk distance of pairs closer than {args.close:g} px (px)")
    ax[1].set_title(
        f"{close.sum()} close pairs; {res['close_share_opposite_direction']:.0%} move opposite ways"
    )
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    Path(args.out).with_suffix(".json").write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

"""The first-frame estimate of a rectify checkpoint (``RectifyFusion._estimate``, what an episode's first call
fits) on the probes' conditions, saved to compare two versions of the estimator frame by frame::

    python examples/rectify_diag/estimate_frames.py --out runs/estimates_before.pt   # at one commit
    python examples/rectify_diag/estimate_frames.py --out runs/estimates_after.pt --compare runs/estimates_before.pt   # at another

``--compare`` prints, per condition, how many frames' corners moved by more than ``--tol`` px (of 96) and the
largest move, and which frames changed whether they passed the confidence check."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from conditions import condition_env, first_frame  # noqa: E402

from lerobot_lpaf.tools.common.loading import load_policy  # noqa: E402

p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
p.add_argument("--checkpoint", default="examples/checkpoints/buttons3d_regressor_3seeds/seed0/lpaf_rect")
p.add_argument("--n", type=int, default=40, help="frames (episode seeds) per condition")
p.add_argument("--seed", type=int, default=5000000, help="first episode seed")
p.add_argument("--conds", default="remount,appearance,appearance_remount,az45,az90,az-90")
p.add_argument("--out", required=True, help="where to save the corners (a torch file)")
p.add_argument("--compare", default=None, help="a file saved by an earlier run to compare with")
p.add_argument("--tol", type=float, default=1e-3, help="px of 96 below which corners count as unchanged")
a = p.parse_args()
torch.set_num_threads(1)

policy, pre, _ = load_policy(a.checkpoint, "cpu", required_type="lpaf", tool="estimate_frames")
fusion = policy.fusion
result: dict[str, dict[str, torch.Tensor]] = {}
with torch.inference_mode():
    for cond in a.conds.split(","):
        env = condition_env(cond)
        corners, ok = [], []
        for i in range(a.n):
            image, _ = first_frame(env, a.seed + i, pre)
            c, k = fusion._estimate(fusion._small(image))
            corners.append(c[0].clone())
            ok.append(k[0].clone())
        env.close()
        result[cond] = {"corners": torch.stack(corners), "ok": torch.stack(ok)}
torch.save({"checkpoint": a.checkpoint, "seed": a.seed, "n": a.n, "result": result}, a.out)
print(f"saved {a.out}: {a.n} frames x {len(result)} conditions")
if a.compare:
    old = torch.load(a.compare)["result"]
    for cond, new in result.items():
        move = (new["corners"] - old[cond]["corners"]).norm(dim=-1).amax(
            -1
        ) * 48  # px of 96 (corners in [-1, 1])
        flips = int((new["ok"] != old[cond]["ok"]).sum())
        print(
            f"{cond:20s} frames moved > {a.tol:g} px: {int((move > a.tol).sum())} / {len(move)}, "
            f"largest {float(move.max()):.2e} px, confidence flips {flips}"
        )

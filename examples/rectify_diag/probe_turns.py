"""Issue 22 diagnosis: can the refinement against the mean reference view tell a view turned by a quarter or half
circle from the right one? For ``--n`` first frames per condition (``conditions.py``, e.g. ``az90``) it fits the
regressor's corners and the same corners turned by 90, 180 and 270 degrees about their centre, then prints how
many frames end more than 4 px from the exact table-plane homography when the best-scoring fit is kept
(``best``), when the fit from the regressor's corners is kept (``raw start``), and when the fit nearest the truth is
kept (``nearest``: what a perfect choice among the four would give), with the four scores of the first frame.
Usage::

    python examples/rectify_diag/probe_turns.py --checkpoint <lpaf_rect_1cam checkpoint> --conds az90,az-90,remount [--n 20]
"""

import math

import torch
from conditions import condition_env, corner_error_px, first_frame, probe_parser

from lerobot_lpaf.policy import homography as hg
from lerobot_lpaf.tools.common.loading import load_policy

p = probe_parser(__doc__, "az90,az-90,remount", 20)
a = p.parse_args()
policy, pre, _ = load_policy(a.checkpoint, "cpu", required_type="lpaf", tool="probe")
fusion = policy.fusion
side = fusion.regressor.size // 2
turns = hg._rotations(torch.arange(4) * (math.pi / 2))  # (4, 2, 2): 0, 90, 180, 270 degrees
t_std, t_mean = torch.std_mean(fusion.template.float(), dim=(-2, -1), keepdim=True)
tz = (fusion.template.float() - t_mean) / (t_std + 1e-3)  # the template standardised, (1, 3, h, w)
print(f"# {a.checkpoint}, {a.n} first frames per condition from episode seed {a.seed}")
for cond in a.conds.split(","):
    env = condition_env(cond)
    raw_start, best, nearest, first_scores, disagree = 0, 0, 0, None, 0
    for seed in range(a.seed, a.seed + a.n):
        image, truth = first_frame(env, seed, pre)
        with torch.inference_mode():
            small = fusion._small(image)
            raw = fusion.regress(small).float()  # (1, 4, 2)
            centre = raw.mean(1, keepdim=True)
            starts = centre + torch.einsum("kij,bpj->kpi", turns, raw - centre)  # (4, 4, 2)
            fits, scores = hg.refine_scored(
                small.expand(4, -1, -1, -1), fusion.template, starts, (fusion.refine_iters,), (side,)
            )
            # Where the four fits' rectified images disagree (their variance over the fits, each standardised):
            # the parts of the scene that break the table's symmetry; the same ZNCC, weighted by it.
            views = hg.warp_images(small.expand(4, -1, -1, -1).float(), fits, tuple(tz.shape[-2:]))
            std, mean = torch.std_mean(views, dim=(-2, -1), keepdim=True)
            z = (views - mean) / (std + 1e-3)  # (4, 3, h, w)
            weight = z.var(0).mean(0, keepdim=True)  # (1, h, w)
            weighted = ((z * tz).mean(1) * weight).sum((-2, -1)) / weight.sum()  # (4,)
        errors = [corner_error_px(fits[k], truth) for k in range(4)]
        raw_start += errors[0] > 4
        best += errors[int(scores.argmax())] > 4
        disagree += errors[int(weighted.argmax())] > 4
        nearest += min(errors) > 4
        first_scores = first_scores or [round(float(s), 2) for s in scores]
    env.close()
    print(
        f"{cond:12s} wrong (> 4 px): raw start {raw_start:2d}, best score {best:2d}, best score where the fits "
        f"disagree {disagree:2d}, nearest {nearest:2d} (of {a.n}); "
        f"scores of the 0 / 90 / 180 / 270 degree starts, first frame: {first_scores}",
        flush=True,
    )

"""Issue 21 diagnosis: is a wrong estimate the regressor's start or the refinement's optimum? Per condition
(``conditions.py``), for ``--n`` first frames: how many of the policy's estimates at an episode's second call are
wrong (> 4 px) and how many of those started from a regressor estimate beyond 15 px; how many fits started at the
exact corners (the second call's re-fit) end beyond 4 px; and, for other photometric matches of the same
regressor's input (each channel's mean and standard deviation, the policy's; the grey's; each channel's median
and interquartile range; none), how many first-call fits end beyond 4 px alone, picked by their ZNCC or
local-contrast score, and at best. Usage::

    python examples/rectify_diag/probe_starts.py --checkpoint examples/checkpoints/buttons3d_regressor_3seeds/seed0/lpaf_rect \\
        --conds remount,appearance_remount,remount+floor,appearance [--n 40]
"""

import numpy as np
import torch
from conditions import condition_env, corner_error_px, first_frame, probe_parser

from lerobot_lpaf.policy import homography as hg
from lerobot_lpaf.tools.common.loading import load_policy

p = probe_parser(__doc__, "remount,appearance_remount", 40)
a = p.parse_args()
policy, pre, _ = load_policy(a.checkpoint, "cpu", required_type="lpaf", tool="probe")
f = policy.fusion
template = f.template.float()


def matched_to(stats):
    """The regressor's input with ``stats(x) -> (spread, centre)`` of the image set to the template's."""

    t_spread, t_centre = stats(template)

    def match(small):
        spread, centre = stats(small)
        scale = t_spread / (spread + 1e-3)
        return small * scale + (t_centre - centre * scale)

    return match


def grey_stats(x):
    return torch.std_mean(x.mean(1, keepdim=True), dim=(-2, -1), keepdim=True)


def quartile_stats(x):
    q = torch.quantile(x.flatten(2), torch.tensor([0.25, 0.5, 0.75]), dim=-1)[
        ..., None, None
    ]  # (3, B, C, 1, 1)
    return q[2] - q[0], q[1]


MATCHES = {
    "channels": f.match_photometry,
    "grey": matched_to(grey_stats),
    "quartiles": matched_to(quartile_stats),
    "none": lambda x: x,
}
print(f"# {a.checkpoint}, {a.n} first frames per condition from episode seed {a.seed}")
for cond in a.conds.split(","):
    env = condition_env(cond)
    policy_err, raw_err, truth_err = [], [], []
    fits = {k: [] for k in [*MATCHES, "by ZNCC", "by contrast", "best"]}
    for seed in range(a.seed, a.seed + a.n):
        image, truth = first_frame(env, seed, pre)
        policy.reset()
        with torch.inference_mode():
            small = f._small(image).float()
            raw_err.append(corner_error_px(f.regress(small).float(), truth))
            f.predict_corners(image)  # the episode's first call
            policy_err.append(corner_error_px(f.predict_corners(image), truth))
            from_truth, _ = hg.refine_scored(
                small, template, truth.float().view(1, 4, 2), (f.track_iters,), (f.regressor.size,)
            )
            truth_err.append(corner_error_px(from_truth, truth))
            contrast = hg.local_contrast(small, f.contrast_window)
            found = {}
            for name, match in MATCHES.items():
                start = f.regressor(match(small)).float()
                fit, score = hg.refine_scored(
                    small, template, start, (f.refine_iters,), (f.regressor.size // 2,)
                )
                found[name] = (
                    corner_error_px(fit, truth),
                    float(score),
                    float(f._contrast_score(contrast, fit)),
                )
                fits[name].append(found[name][0])
        fits["by ZNCC"].append(max(found.values(), key=lambda v: v[1])[0])
        fits["by contrast"].append(max(found.values(), key=lambda v: v[2])[0])
        fits["best"].append(min(v[0] for v in found.values()))
    env.close()
    wrong, raw = np.array(policy_err) > 4, np.array(raw_err) > 15
    print(
        f"{cond}: policy wrong {wrong.sum()} (raw > 15 px: {(wrong & raw).sum()}), refit from the exact corners "
        f"> 4 px {(np.array(truth_err) > 4).sum()} | first-call fits > 4 px: "
        + ", ".join(f"{k} {(np.array(v) > 4).sum()}" for k, v in fits.items())
        + f"  (of {a.n})",
        flush=True,
    )

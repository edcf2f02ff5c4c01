"""Issues 21 / 22 diagnosis: how far a rectify checkpoint's homography estimate lands from the exact table-plane
homography, per condition (``conditions.py``: ``remount``, ``appearance_remount``, ``az90``, ``remount+floor``,
``remount+floor_rgb=0.7/0.2/0.2`` ...). For ``--n`` episode seeds from ``--seed`` (seeds no evaluation uses) it
renders the first frame and prints, per condition, the median corner error (pixels of the 96 px image) of the
regressor alone (``raw``) and of the policy's estimate at an episode's second call (``second``, what
lerobot-eval acts on from then), and how many frames are off by more than 15 px (raw) and 4 px (second).
Usage::

    python examples/rectify_diag/probe_conditions.py --checkpoint examples/checkpoints/buttons3d_regressor_3seeds/seed0/lpaf_rect \\
        --conds remount,remount+light,remount+floor,remount+distractors,appearance_remount [--n 40]
"""

import numpy as np
import torch
from conditions import condition_env, corner_error_px, first_frame, probe_parser
from training import FIT_INPUTS, REGRESSOR_INPUTS, set_fit_input, set_regressor_input

from lerobot_lpaf.tools.common.loading import load_policy

p = probe_parser(__doc__, "remount,appearance_remount", 40)
p.add_argument(
    "--regressor-input",
    default="matched",
    choices=REGRESSOR_INPUTS,
    help="what the regressor reads (as trained)",
)
p.add_argument("--fit-on", default="pixels", choices=FIT_INPUTS, help="what the refinement fits on")
a = p.parse_args()
policy, pre, _ = load_policy(a.checkpoint, "cpu", required_type="lpaf", tool="probe")
set_regressor_input(policy, a.regressor_input)
set_fit_input(a.fit_on)
fusion = policy.fusion
print(f"# {a.checkpoint}, {a.n} first frames per condition from episode seed {a.seed}")
for cond in a.conds.split(","):
    env = condition_env(cond)
    raw_err, second_err = [], []
    for seed in range(a.seed, a.seed + a.n):
        image, truth = first_frame(env, seed, pre)
        policy.reset()
        with torch.inference_mode():
            raw = fusion.regress(fusion._small(image)).float()
            fusion.predict_corners(image)  # the episode's first call
            second = fusion.predict_corners(image)
        raw_err.append(corner_error_px(raw, truth))
        second_err.append(corner_error_px(second, truth))
    env.close()
    r, s = np.array(raw_err), np.array(second_err)
    print(
        f"{cond:36s} raw median {np.median(r):5.1f} px, > 15 px {int((r > 15).sum()):2d} | "
        f"second median {np.median(s):5.1f} px, > 4 px {int((s > 4).sum()):2d}   (of {a.n})",
        flush=True,
    )

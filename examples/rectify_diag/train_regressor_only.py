"""Issue 21 experiment: is rectify's regressor under-trained? Train only the corner regressor of a checkpoint for
``--steps`` more steps (Adam, ``--lr``) on its training data with the policy's own training path (the view
selection of stage joint, the streams' alignment targets, synthetic views, the regressor's photometric and
lighting jitter); save copies at ``--save-at`` steps and the last (``<out>_<step>``), then compare them with
``probe_estimate.py --checkpoint <out>_<step>``. ``--reinit`` starts from a new regressor (its training from
scratch, the rest of the checkpoint kept). Usage::

    python examples/rectify_diag/train_regressor_only.py --checkpoint examples/checkpoints/buttons3d_appearance_3seeds/seed0/lpaf_rect \
        --data runs/buttons3d_appearance_seed0/data/train --steps 1000 --save-at 300 --out runs/diag21/ft
"""

import argparse

import torch
from training import (
    REGRESSOR_INPUTS,
    floor_region,
    new_regressor,
    recolour_floor,
    set_regressor_input,
    train_regressor,
    training_batches,
)

from lerobot_lpaf.multiview.transform import view_generator
from lerobot_lpaf.tools.common.loading import load_policy

p = argparse.ArgumentParser()
p.add_argument("--checkpoint", default="examples/checkpoints/buttons3d_appearance_3seeds/seed0/lpaf_rect")
p.add_argument("--data", default="runs/buttons3d_appearance_seed0/data/train")
p.add_argument("--steps", type=int, default=1000)
p.add_argument("--batch", type=int, default=64)
p.add_argument("--lr", type=float, default=1e-3)
p.add_argument("--out", required=True)
p.add_argument("--save-at", default="")
p.add_argument("--reinit", action="store_true", help="train a new regressor from scratch")
p.add_argument(
    "--regressor-input", default="matched", choices=REGRESSOR_INPUTS, help="what the regressor reads"
)
p.add_argument(
    "--recolour-floor",
    type=float,
    default=0.0,
    help="probability that the mean view's floor is recoloured per sample (training.recolour_floor)",
)
a = p.parse_args()
torch.manual_seed(0)
policy, pre, _ = load_policy(a.checkpoint, "cpu", required_type="lpaf")
policy.config.training_stage = "joint"
policy.multiview.stage = "joint"
policy.train()
f = policy.fusion
if a.reinit:
    new_regressor(policy)
set_regressor_input(policy, a.regressor_input)
batches = training_batches(policy, pre, a.data, a.batch)
floor = floor_region(f.template.float())  # the template is fixed here: the regressor alone trains


def pose_loss(step: int) -> tuple[torch.Tensor, dict]:
    """The corner loss of the next batch (stage joint's view selection, the streams' alignment targets)."""
    batch = next(batches)
    gen = view_generator(policy.config.multiview_seed, "joint", 100000 + step, 0)
    sel = policy.multiview.select(batch, 100000, gen)
    corners = f.alignment_targets(
        sel.inputs,
        sel.reference,
        sel.view_index,
        sel.keys,
        batch.get("episode_index"),
        policy.roles.per_episode,
    )
    if a.recolour_floor > 0:
        sel = recolour_floor(policy, sel, corners, floor, a.recolour_floor, gen)
    info = {}
    loss = policy._rectify_pose_loss(sel, corners, gen, info) / policy.config.fusion_pose_weight
    return loss, info


save_at = {int(x) for x in a.save_at.split(",") if x}
train_regressor(policy, a.checkpoint, a.out, a.steps, a.lr, pose_loss, save_at)

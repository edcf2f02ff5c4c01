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
import shutil
import time
from pathlib import Path

import torch
from training import REGRESSOR_INPUTS, new_regressor, set_regressor_input, training_batches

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
opt = torch.optim.Adam(f.regressor.parameters(), lr=a.lr)
step, t0 = 0, time.time()
while step < a.steps:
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
    info = {}
    loss = policy._rectify_pose_loss(sel, corners, gen, info) / policy.config.fusion_pose_weight
    opt.zero_grad()
    loss.backward()
    opt.step()
    step += 1
    if step % 50 == 0:
        print(f"step {step} pose_loss {info['pose_loss']:.4f} {time.time() - t0:.0f}s", flush=True)
    if step in {int(x) for x in a.save_at.split(",") if x} or step == a.steps:
        out = Path(f"{a.out}_{step}")
        shutil.copytree(a.checkpoint, out, dirs_exist_ok=True)
        policy.eval()
        policy.save_pretrained(out)
        policy.train()
        print("saved", out, flush=True)

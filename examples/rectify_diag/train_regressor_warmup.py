"""Issue 22 experiment: is the one-camera regressor under-trained? Train a new corner regressor in a rectify
checkpoint through the policy's own stage-2 warm-up (``forward`` in stage fusion with every step regressor-only:
for a ``single_camera`` checkpoint, synthetic views of the reference camera and their exact corners; the
regressor's photometric and lighting jitter), ``--steps`` Adam steps, then save ``<out>_<steps>`` for
``probe_conditions.py`` / ``probe_turns.py``. Usage::

    python examples/rectify_diag/train_regressor_warmup.py --checkpoint <lpaf_rect_1cam checkpoint> \\
        --data runs/buttons3d_appearance_seed0/data/train --steps 700 --out runs/diag26/E
"""

import argparse

import torch
from training import new_regressor, train_regressor, training_batches

from lerobot_lpaf.tools.common.loading import load_policy

p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
p.add_argument("--checkpoint", required=True, help="an lpaf checkpoint with fusion_type=rectify")
p.add_argument("--data", required=True, help="its training LeRobotDataset (root folder)")
p.add_argument("--steps", type=int, default=700)
p.add_argument("--batch", type=int, default=64)
p.add_argument("--lr", type=float, default=1e-3)
p.add_argument("--out", required=True, help="output prefix: <out>_<steps>")
a = p.parse_args()
torch.manual_seed(0)
policy, pre, _ = load_policy(a.checkpoint, "cpu", required_type="lpaf")
policy.config.training_stage = "fusion"
policy.multiview.stage = "fusion"
policy.config.fusion_regressor_steps = 10**9  # every step is a warm-up step
new_regressor(policy)
batches = training_batches(policy, pre, a.data, a.batch)
policy.train()
train_regressor(
    policy, a.checkpoint, a.out, a.steps, a.lr, lambda step: policy.forward(next(batches)), update=True
)

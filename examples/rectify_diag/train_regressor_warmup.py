"""Issue 22 experiment: is the one-camera regressor under-trained? Train a new corner regressor in a rectify
checkpoint through the policy's own stage-2 warm-up (``forward`` in stage fusion with every step regressor-only:
for a ``single_camera`` checkpoint, synthetic views of the reference camera and their exact corners; the
regressor's photometric and lighting jitter), ``--steps`` Adam steps, then save ``<out>_<steps>`` for
``probe_conditions.py`` / ``probe_turns.py``. Usage::

    python examples/rectify_diag/train_regressor_warmup.py --checkpoint <lpaf_rect_1cam checkpoint> \\
        --data runs/buttons3d_appearance_seed0/data/train --steps 700 --out runs/diag26/E
"""

import argparse
import shutil
import time
from pathlib import Path

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_lpaf.policy.fusion import CornerRegressor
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
fusion = policy.fusion
r = fusion.regressor
fusion.regressor = CornerRegressor(r.size, r.features[2].out_channels, r.head[0].out_features)
ds = LeRobotDataset("local/train", root=a.data)
policy.augment.image_stats = {
    k: {s: torch.as_tensor(v) for s, v in st.items()} for k, st in ds.meta.stats.items()
}
policy.augment.ranges = {}
policy.train()
dl = torch.utils.data.DataLoader(ds, batch_size=a.batch, shuffle=True, num_workers=1, drop_last=True)
opt = torch.optim.Adam(fusion.regressor.parameters(), lr=a.lr)
step, t0, it = 0, time.time(), iter(dl)
while step < a.steps:
    try:
        raw = next(it)
    except StopIteration:
        it = iter(dl)
        raw = next(it)
    raw.pop("task", None)
    batch = pre({**raw, "task": ["x"] * a.batch})
    loss, info = policy.forward(batch)
    opt.zero_grad()
    loss.backward()
    opt.step()
    policy.update()
    step += 1
    if step % 50 == 0:
        print(f"step {step} pose_loss {info['pose_loss']:.4f} {time.time() - t0:.0f}s", flush=True)
out = Path(f"{a.out}_{step}")
shutil.copytree(a.checkpoint, out, dirs_exist_ok=True)
policy.eval()
policy.save_pretrained(out)
print("saved", out, flush=True)

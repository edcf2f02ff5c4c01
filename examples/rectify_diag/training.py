"""The regressor experiments' shared setup (``train_regressor_only.py``, ``train_regressor_warmup.py``, the probes): a
new corner regressor in a loaded policy, what it reads, an endless stream of preprocessed training batches, and
the training loop that saves copies of the checkpoint."""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Collection, Iterator
from pathlib import Path

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_lpaf.policy import homography as hg
from lerobot_lpaf.policy.fusion import CornerRegressor

# What the regressor reads (--regressor-input of the experiments): the policy's own input (each channel matched to
# the template), or each channel's local contrast (homography.local_contrast at the refinement's window: a large
# area of one new colour, a floor, gives zeros inside it and keeps only its edges).
REGRESSOR_INPUTS = ("matched", "local_contrast")


def set_regressor_input(policy, kind: str) -> None:
    """Make the rectify fusion's regressor read ``kind`` (``REGRESSOR_INPUTS``) in this process (an instance
    attribute over ``match_photometry``: not saved with the checkpoint, so a probe of it passes the same flag)."""
    if kind not in REGRESSOR_INPUTS:
        raise ValueError(f"--regressor-input must be one of {REGRESSOR_INPUTS}, found {kind!r}")
    f = policy.fusion
    if kind == "local_contrast":
        f.match_photometry = lambda images: hg.local_contrast(f._small(images), f.contrast_window)


def new_regressor(policy) -> None:
    """Replace the rectify fusion's corner regressor by a new one of the same sizes (seeded: torch seed 0)."""
    r = policy.fusion.regressor
    torch.manual_seed(0)
    policy.fusion.regressor = CornerRegressor(r.size, r.features[2].out_channels, r.head[0].out_features)


# What the refinement fits on (--fit-on of the probes): the pixels (the policy's), each channel's local contrast,
# or its magnitude (an edge's strength whichever side is brighter: a floor lighter or darker than the template's).
FIT_INPUTS = ("pixels", "local_contrast", "abs_local_contrast")


def set_fit_input(kind: str, window: int = 9) -> None:
    """Make the rectify refinement (``homography.refine_scored``, in this process) fit the images and the template
    after ``kind`` (``FIT_INPUTS``); the fit's score stays the pixels' ZNCC, so the confidence check and its
    threshold are the policy's."""
    if kind not in FIT_INPUTS:
        raise ValueError(f"--fit-on must be one of {FIT_INPUTS}, found {kind!r}")
    if kind == "pixels":
        return
    refine_scored = hg.refine_scored

    def transform(x):
        lcn = hg.local_contrast(x.float(), window)
        return lcn.abs() if kind == "abs_local_contrast" else lcn

    def fitted(images, template, corners, iters=(8, 4), sizes=(24, 48)):
        refined, _ = refine_scored(transform(images), transform(template), corners, iters, sizes)
        return refined, hg.ncc_score(images, template, refined, sizes[-1])

    hg.refine_scored = fitted


def training_batches(policy, pre, data: str, batch_size: int) -> Iterator[dict]:
    """Shuffled batches of the LeRobotDataset at ``data`` through the policy's preprocessor ``pre``, without end;
    gives the policy's augmentation the dataset's image statistics (what lerobot-train passes it)."""
    ds = LeRobotDataset("local/train", root=data)
    policy.augment.image_stats = {
        k: {s: torch.as_tensor(v) for s, v in st.items()} for k, st in ds.meta.stats.items()
    }
    policy.augment.ranges = {}
    loader = torch.utils.data.DataLoader(
        ds, batch_size=batch_size, shuffle=True, num_workers=1, drop_last=True
    )
    while True:
        for raw in loader:
            raw.pop("task", None)
            yield pre({**raw, "task": ["x"] * batch_size})


def train_regressor(
    policy,
    checkpoint: str,
    out: str,
    steps: int,
    lr: float,
    loss_of: Callable[[int], tuple[torch.Tensor, dict]],
    save_at: Collection[int] = (),
    update: bool = False,
) -> None:
    """``steps`` Adam steps (``lr``) on the rectify fusion's regressor of ``policy`` of the loss ``loss_of(step)``
    gives with its info (``pose_loss`` printed every 50 steps); ``update``: ``policy.update()`` after each, as
    lerobot-train does. Saves ``<out>_<step>`` (a copy of ``checkpoint`` with the policy's weights) at the steps of
    ``save_at`` and the last."""
    opt = torch.optim.Adam(policy.fusion.regressor.parameters(), lr=lr)
    t0 = time.time()
    for step in range(1, steps + 1):
        loss, info = loss_of(step - 1)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if update:
            policy.update()
        if step % 50 == 0:
            print(f"step {step} pose_loss {info['pose_loss']:.4f} {time.time() - t0:.0f}s", flush=True)
        if step in save_at or step == steps:
            dest = Path(f"{out}_{step}")
            shutil.copytree(checkpoint, dest, dirs_exist_ok=True)
            policy.eval()
            policy.save_pretrained(dest)
            policy.train()
            print("saved", dest, flush=True)

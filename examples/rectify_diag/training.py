"""The regressor experiments' shared setup (``train_regressor_only.py``, ``train_regressor_warmup.py``, the probes): a
new corner regressor in a loaded policy, what it reads, and an endless stream of preprocessed training batches."""

from __future__ import annotations

from collections.abc import Iterator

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

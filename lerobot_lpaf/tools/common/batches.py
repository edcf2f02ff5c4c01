"""Dataset items as model inputs, for the tools that feed a policy frames of a LeRobotDataset outside lerobot's
scripts (``lpaf-heatmap``, ``lpaf-offline-error``, the probes under ``examples/``)."""

from __future__ import annotations

import torch
from torch import Tensor

# Keys of a dataset item that are bookkeeping, not model inputs.
ITEM_BOOKKEEPING = ("index", "episode_index", "frame_index", "timestamp", "task_index")


def as_float_image(img: Tensor) -> Tensor:
    """A camera image as float: uint8 (0..255) scaled to [0, 1], any other dtype only cast to float."""
    return img.float() / 255.0 if img.dtype == torch.uint8 else img.float()

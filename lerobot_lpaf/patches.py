"""A targeted speed fix for lerobot 0.6.1's image-storage datasets, applied when ``lerobot_lpaf`` is imported.

The problem (measured, see README "Training speed"): for every sample with an action chunk, lerobot's
``DatasetReader._query_hf_dataset`` reads ``hf_dataset[key][indices]`` for the chunk's frames. With datasets 4.x
and lerobot's ``set_transform`` that decodes *every* column of those rows — every camera's PNG for each of the
chunk's frames — only to keep ``key``. With six camera streams and a 10-step chunk that is 66 PNG decodes per
sample instead of 0: about 28 ms of a 31 ms sample on a 6-stream dataset here.

The fix: query each key through a cached single-column view (``hf_dataset.select_columns([key])``), which
returns the same tensors (a test compares both paths item by item) and decodes nothing it does not return.

How it is applied: readers built after ``import lerobot_lpaf`` get the subclass :class:`FastQueryDatasetReader`
(their class is switched at the end of ``DatasetReader.__init__``). Because the class is this module's, a reader
pickled into DataLoader workers (spawn) brings the fix with it: unpickling imports this module.

Set ``LPAF_DISABLE_DATASET_PATCH=1`` to turn it off. Any lerobot other than 0.6.x is left untouched.
"""

from __future__ import annotations

import functools
import logging
import os

import torch

logger = logging.getLogger(__name__)

try:  # lerobot 0.6.x layout
    from lerobot.datasets.dataset_reader import DatasetReader
except ImportError:  # pragma: no cover - another lerobot layout: nothing to patch
    DatasetReader = None  # type: ignore[assignment,misc]


if DatasetReader is not None:

    class FastQueryDatasetReader(DatasetReader):  # type: ignore[misc,valid-type]
        """``DatasetReader`` whose per-key frame queries decode only the queried column."""

        def _query_hf_dataset(self, query_indices: dict[str, list[int]]) -> dict:
            views: dict = self.__dict__.setdefault("_lpaf_column_views", {})
            result: dict = {}
            for key, q_idx in query_indices.items():
                if key in self._meta.video_keys:
                    continue
                relative = (
                    q_idx
                    if self._absolute_to_relative_idx is None
                    else [self._absolute_to_relative_idx[i] for i in q_idx]
                )
                source, view = views.get(key, (None, None))
                if source is not self.hf_dataset:  # first use, or the reader reloaded its dataset
                    view = self.hf_dataset.select_columns([key])
                    views[key] = (self.hf_dataset, view)
                result[key] = torch.stack(view[relative][key])
            return result

        def __getstate__(self) -> dict:
            state = self.__dict__.copy()
            state.pop("_lpaf_column_views", None)  # rebuilt lazily in the worker
            return state


def apply() -> bool:
    """Install the fix (idempotent). Returns whether it is active."""
    if DatasetReader is None or os.environ.get("LPAF_DISABLE_DATASET_PATCH") == "1":
        return False
    import lerobot

    if not lerobot.__version__.startswith("0.6."):
        logger.info("lerobot %s: dataset query patch not applied (written for 0.6.x)", lerobot.__version__)
        return False
    if not hasattr(DatasetReader, "_query_hf_dataset"):
        return False
    if getattr(DatasetReader.__init__, "_lpaf_patched", False):
        return True
    original_init = DatasetReader.__init__

    @functools.wraps(original_init)
    def __init__(self, *args, **kwargs) -> None:  # noqa: N807
        original_init(self, *args, **kwargs)
        if type(self) is DatasetReader:
            self.__class__ = FastQueryDatasetReader

    __init__._lpaf_patched = True  # type: ignore[attr-defined]
    DatasetReader.__init__ = __init__
    return True

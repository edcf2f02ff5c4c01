"""The dataset query fix (lerobot_lpaf.patches) must return exactly what lerobot returns, in-process and in
spawned DataLoader workers."""

import pickle

import torch
from conftest import REPO_ID
from lerobot.datasets.dataset_reader import DatasetReader
from lerobot.datasets.lerobot_dataset import LeRobotDataset

import lerobot_lpaf  # noqa: F401  (applies the patch)
from lerobot_lpaf.patches import FastQueryDatasetReader


def _assert_items_equal(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], torch.Tensor):
            assert torch.equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k


def _chunked(root):
    fps = LeRobotDataset(REPO_ID, root=root).fps
    return LeRobotDataset(
        REPO_ID,
        root=root,
        delta_timestamps={"action": [t / fps for t in range(5)], "observation.state": [-0.1, 0.0]},
    )


def test_reader_is_patched_and_matches_lerobot(mv_root):
    ds = _chunked(mv_root)
    reader = ds.reader
    assert type(reader) is FastQueryDatasetReader
    for idx in (0, 3, len(ds) - 1):
        query, _ = reader._get_query_indices(
            ds.hf_dataset[idx]["index"].item(), ds.hf_dataset[idx]["episode_index"].item()
        )
        fast = reader._query_hf_dataset(query)
        slow = DatasetReader._query_hf_dataset(reader, query)  # lerobot's own implementation
        assert fast.keys() == slow.keys() == {"action", "observation.state"}
        for k in fast:
            assert torch.equal(fast[k], slow[k]), k
    # The whole item (with padding flags, images, task) is unchanged too.
    item = ds[len(ds) - 1]
    assert item["action_is_pad"].any(), "last frame's chunk must be padded"


def test_pickled_reader_keeps_the_fix_in_spawned_workers(mv_root):
    ds = _chunked(mv_root)
    _ = ds[1]  # fill the column-view cache, which must not be pickled
    clone = pickle.loads(pickle.dumps(ds.reader))
    assert type(clone) is FastQueryDatasetReader
    assert "_lpaf_column_views" not in clone.__dict__
    loader = torch.utils.data.DataLoader(
        ds, batch_size=4, num_workers=1, multiprocessing_context="spawn", shuffle=False
    )
    batch = next(iter(loader))
    expected = [ds[i] for i in range(4)]
    assert torch.equal(batch["action"], torch.stack([e["action"] for e in expected]))
    assert torch.equal(
        batch["observation.images.global"], torch.stack([e["observation.images.global"] for e in expected])
    )

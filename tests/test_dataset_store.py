"""dataset_store: episodes committed one by one into a real LeRobotDataset; the states a kill can leave (a
half-written staging folder, a commit published up to any one of its files) load as the committed dataset, and
repair drops or finishes the episode in question; roots damaged by a writer without commits are refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from lerobot_lpaf.tools.record import store as store_mod
from lerobot_lpaf.tools.record.store import (
    COMMIT_FILE,
    STAGING_DIR,
    DamagedDatasetError,
    EpisodeStore,
    check_appendable,
    repair,
)

REPO = "lpaf_tests/store"
SIDE = "meta/side.json"
FEATURES = {
    "observation.images.cam": {
        "dtype": "image",
        "shape": (16, 16, 3),
        "names": ["height", "width", "channels"],
    },
    "observation.state": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
    "action": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
}


def _frames(episode: int, n: int = 5) -> list[dict]:
    rng = np.random.default_rng(episode)
    return [
        {
            "observation.images.cam": rng.integers(0, 255, (16, 16, 3), dtype=np.uint8),
            "observation.state": np.full(2, 10 * episode + i, np.float32),
            "action": rng.random(2, dtype=np.float32),
            "task": f"task {episode % 2}",
        }
        for i in range(n)
    ]


def _load(root: Path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    return LeRobotDataset(REPO, root=root)


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def two_episodes(tmp_path_factory) -> Path:
    """A dataset with 2 committed episodes (3 and 4 frames) and a side file."""
    root = tmp_path_factory.mktemp("store") / "ds"
    store = EpisodeStore.create(REPO, root, fps=10, features=FEATURES, robot_type="sim", use_videos=False)
    for ep, n in ((0, 3), (1, 4)):
        assert store.save_episode(_frames(ep, n), side_files={SIDE: {"episodes": ep + 1}}) == ep
    assert not (root / STAGING_DIR).exists()
    return root


def test_episodes_are_committed_one_by_one(two_episodes, tmp_path):
    ds = _load(two_episodes)
    assert ds.num_episodes == 2 and len(ds) == 7
    assert [ds[i]["observation.state"][0].item() for i in range(7)] == [0, 1, 2, 10, 11, 12, 13]
    assert [ds[i]["episode_index"].item() for i in range(7)] == [0, 0, 0, 1, 1, 1, 1]
    assert ds[6]["task"] == "task 1" and ds.meta.total_tasks == 2
    assert json.loads((two_episodes / SIDE).read_text()) == {"episodes": 2}
    # Reopened on another day, the store goes on with the next index and frame numbers.
    root = tmp_path / "ds"
    shutil.copytree(two_episodes, root)
    store = EpisodeStore(REPO, root)
    assert store.save_episode(_frames(2, 2)) == 2
    ds = _load(root)
    assert ds.num_episodes == 3 and len(ds) == 9 and ds[8]["index"].item() == 8
    assert ds.meta.episodes[2]["dataset_from_index"] == 7 and ds[8]["observation.state"][0].item() == 21
    assert store.timings.episodes == 1 and store.timings.write > 0 and store.timings.commit > 0


def test_kill_while_writing_drops_only_the_unfinished_episode(two_episodes, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(two_episodes, root)
    before = _tree(root)
    store = EpisodeStore(REPO, root)
    store.stage_episode(_frames(2))
    # A kill before COMMIT.json was written: the staging folder holds a written but uncommitted episode, and
    # (as LeRobot leaves it while writing) a data file without its footer.
    (root / STAGING_DIR / COMMIT_FILE).unlink()
    staged_data = next((root / STAGING_DIR / "data").glob("*/*.parquet"))
    staged_data.write_bytes(staged_data.read_bytes()[:-200])
    assert {k: v for k, v in _tree(root).items() if not k.startswith(STAGING_DIR)} == before
    assert _load(root).num_episodes == 2  # loads as it was
    message = repair(root)
    assert "killed while writing episode 2" in message and "dropped" in message and "holds its 2" in message
    assert _tree(root) == before and repair(root) is None


def test_kill_at_any_point_of_a_commit(two_episodes, tmp_path):
    """A kill after any number of the commit's renames: the root loads with the committed episodes, and repair
    finishes the commit (3 episodes)."""
    work = tmp_path / "staged"
    shutil.copytree(two_episodes, work)
    EpisodeStore(REPO, work).stage_episode(_frames(2), side_files={SIDE: {"episodes": 3}})
    files = json.loads((work / STAGING_DIR / COMMIT_FILE).read_text())["files"]
    assert files[-1] == "meta/info.json" and files[0].startswith("data/") and SIDE in files
    assert all(not f.startswith("images/") for f in files)
    for k in range(len(files)):
        root = tmp_path / f"killed_after_{k}"
        shutil.copytree(work, root)
        for rel in files[:k]:  # the renames done before the kill
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / STAGING_DIR / rel).replace(root / rel)
        ds = _load(root)
        assert ds.num_episodes == 2 and len(ds) == 7, k
        assert [ds[i]["observation.state"][0].item() for i in range(7)] == [0, 1, 2, 10, 11, 12, 13]
        message = repair(root)
        assert (
            f"committing its finished episode 2; the commit was completed ({len(files) - k} files" in message
        )
        ds = _load(root)
        assert ds.num_episodes == 3 and len(ds) == 12 and ds[11]["observation.state"][0].item() == 24
        assert json.loads((root / SIDE).read_text()) == {"episodes": 3}
        assert not (root / STAGING_DIR).exists()
    # A kill after the last rename (while deleting the staging folder): nothing left to say.
    root = tmp_path / "killed_after_all"
    shutil.copytree(work, root)
    EpisodeStore(REPO, root).publish()
    (root / STAGING_DIR).mkdir()
    (root / STAGING_DIR / COMMIT_FILE).write_text(json.dumps({"episode_index": 2, "files": files}))
    assert repair(root) is None and _load(root).num_episodes == 3


def test_exception_while_writing_leaves_the_root_as_it_was(two_episodes, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(two_episodes, root)
    before = _tree(root)
    bad = _frames(2)
    bad[2]["observation.state"] = np.zeros(3, np.float32)  # wrong shape: LeRobot's add_frame refuses it
    with pytest.raises(ValueError):
        EpisodeStore(REPO, root).save_episode(bad)
    assert _tree(root) == before


def test_damaged_root_is_refused_without_a_change(two_episodes, tmp_path):
    """What a writer without commits (lpaf-record before this module) leaves when killed: a data file without
    its parquet footer and no meta/episodes."""
    root = tmp_path / "ds"
    shutil.copytree(two_episodes, root)
    check_appendable(root)
    data = sorted((root / "data").glob("*/*.parquet"))[-1]
    data.write_bytes(data.read_bytes()[:-100])
    shutil.rmtree(root / "meta" / "episodes")
    before = _tree(root)
    with pytest.raises(DamagedDatasetError) as err:
        check_appendable(root)
    assert "file-001.parquet (no parquet footer)" in str(err.value)
    assert "meta/episodes/ (missing, while info.json counts episodes)" in str(err.value)
    assert "record into a new --root" in str(err.value)
    assert _tree(root) == before


def test_setting_differences_normalise_json_values():
    diffs = store_mod.setting_differences(
        {"a": [45.0, 90.0], "b": 1, "c": "x", "only_recorded": 1}, {"a": (45, 90), "b": 2, "c": "x", "new": 3}
    )
    assert [(d.name, d.expected, d.found) for d in diffs] == [("b", 1, 2)]
    assert str(diffs[0]) == "b: expected 1 (as recorded), found 2 (this command)"


def test_settle_after_an_exception_finishes_or_drops(two_episodes, tmp_path):
    """What record() calls when an exception stopped save_episode: a committed staging folder is published,
    one without its commit is deleted."""
    root = tmp_path / "ds"
    shutil.copytree(two_episodes, root)
    store = EpisodeStore(REPO, root)
    store.stage_episode(_frames(2))
    store.settle()
    assert _load(root).num_episodes == 3 and not (root / STAGING_DIR).exists()
    store.stage_episode(_frames(3))
    (root / STAGING_DIR / COMMIT_FILE).unlink()
    store.settle()
    assert _load(root).num_episodes == 3 and not (root / STAGING_DIR).exists()

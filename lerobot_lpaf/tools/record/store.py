"""Crash-safe recording into a LeRobotDataset: every saved episode is committed atomically, so a recorder killed
at any moment (SIGKILL included) keeps every finished episode, leaves a root that ``LeRobotDataset(repo_id,
root=root)`` loads, and can be appended to afterwards.

Why: LeRobot 0.7.1 writes a data file's parquet footer and the episode metadata (``meta/episodes/``) only when
the dataset is finalized, so a writer killed before that leaves a root that does not load. A finalized dataset
reopens with ``LeRobotDataset.resume``, which starts new files, but reopening reads (and caches again) every
episode metadata file: finalizing the root after each episode costs 0.35 s per episode at 25 episodes and
3.2 s at 150 (six 96 px image streams), quadratic in the recording's length.

How (:class:`EpisodeStore`): each episode is written by its own short-lived LeRobot writer in the staging folder
``<root>/.lpaf_staging``, which starts as a copy of the root's ``info.json``, ``stats.json``, ``tasks.parquet``
and of its *last* episode metadata file only. Reopened there, LeRobot's writer reads the last episode's row and
nothing else of ``meta/episodes`` (``DatasetWriter`` with ``batch_encoding_size=1`` and
``LeRobotDatasetMetadata`` in 0.7.1), so every episode costs the same however long the recording. The writer
is finalized, the caller's side files are written beside it, and ``COMMIT.json`` lists the files to publish:
from then on the episode is durable. Publishing moves them into the root by atomic renames: the new data,
video and episode metadata files first, then tasks, stats and side files, ``meta/info.json`` last. The root
reads as before until info.json is replaced (the new files hold an episode index it does not count yet):
that rename commits the episode.

Repair (:func:`repair`, before appending): a staging folder without ``COMMIT.json`` held an unfinished episode
and is deleted (the root was not touched); one with it is published again (only the renames not done yet are
left), which finishes the commit. Durability is against the process being killed: files are not fsync'ed, so a
power cut may still lose what the OS had not written back.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lerobot_lpaf.tools.common.io import atomic_write_json

STAGING_DIR = ".lpaf_staging"
COMMIT_FILE = "COMMIT.json"
INFO_FILE = "meta/info.json"
STATS_FILE = "meta/stats.json"
TASKS_FILE = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
PUBLISHED_DIRS = ("data/", "videos/", "meta/")

logger = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------------------------
# Reading the root
# ----------------------------------------------------------------------------------------------------------


def read_info(root: Path) -> dict[str, Any]:
    """The dataset's ``meta/info.json`` as a dict (always whole: it is only ever replaced by a rename)."""
    return json.loads((root / INFO_FILE).read_text())


def last_episodes_file(root: Path) -> Path | None:
    """The episode metadata file holding the dataset's last episode (LeRobot numbers its files in order)."""
    files = sorted((root / EPISODES_DIR).glob("*/*.parquet"))
    return files[-1] if files else None


def check_root(root: Path, append: bool) -> bool:
    """Decide what to do with ``--root``. Returns True when it holds a dataset to append to.

    Raises:
        FileExistsError: with what was found and what to do, when the root cannot be written safely.
    """
    if not root.exists():
        return False
    if not root.is_dir():
        raise FileExistsError(f"--root: expected a dataset directory or a new path, found a file at {root}")
    if (root / INFO_FILE).is_file():
        if not append:
            killed = (
                " (a recording into it was killed; --append finishes or drops the episode it was writing)"
                if (root / STAGING_DIR).exists()
                else ""
            )
            raise FileExistsError(
                f"--root: {root} already holds a LeRobotDataset{killed}; pass --append to add episodes to it, "
                f"or choose another --root (nothing was written)"
            )
        return True
    if any(root.iterdir()):
        raise FileExistsError(
            f"--root: {root} exists and is not a LeRobotDataset (no meta/info.json) and not empty; "
            f"refusing to write into it (nothing was written)"
        )
    return False


def damaged_files(root: Path) -> list[str]:
    """What a kill left unreadable in the root itself (not its staging folder): parquet files without their
    footer, a metadata JSON cut short, episode metadata missing while info.json counts episodes. Empty for a
    root written through :class:`EpisodeStore`, whose files appear only once complete."""
    import pyarrow.parquet as pq

    bad: list[str] = []
    for rel in (INFO_FILE, STATS_FILE):
        path = root / rel
        if path.is_file():
            try:
                json.loads(path.read_text())
            except ValueError:
                bad.append(f"{rel} (not valid JSON)")
    if any(b.startswith(INFO_FILE) for b in bad):
        return bad
    parquet = sorted((root / "data").glob("*/*.parquet")) + sorted((root / EPISODES_DIR).glob("*/*.parquet"))
    if (root / TASKS_FILE).is_file():
        parquet.append(root / TASKS_FILE)
    for path in parquet:
        try:
            pq.read_metadata(path)
        except Exception:  # noqa: BLE001  (pyarrow raises several types for a file cut short)
            bad.append(f"{path.relative_to(root).as_posix()} (no parquet footer)")
    if read_info(root).get("total_episodes", 0) > 0 and last_episodes_file(root) is None:
        bad.append(f"{EPISODES_DIR}/ (missing, while info.json counts episodes)")
    return bad


class DamagedDatasetError(ValueError):
    """A root that a kill left unreadable and that has no commit to go back to (written without
    :class:`EpisodeStore`, e.g. by an lpaf-record older than its crash-safe commits)."""

    def __init__(self, root: Path, bad: list[str]) -> None:
        self.root, self.bad = root, bad
        super().__init__(
            f"--append: the dataset at {root} is damaged and cannot be repaired: "
            + "; ".join(bad)
            + ". It was left half-written by a killed writer that did not commit episodes one by one (e.g. an "
            "lpaf-record older than its crash-safe commits): record into a new --root (nothing was written)"
        )


def check_appendable(root: Path) -> None:
    """Raise :class:`DamagedDatasetError` when the root is damaged (see :func:`damaged_files`); read only."""
    bad = damaged_files(root)
    if bad:
        raise DamagedDatasetError(root, bad)


# ----------------------------------------------------------------------------------------------------------
# Settings of an existing recording
# ----------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SettingDifference:
    """One setting whose value in the dataset (``expected``) differs from this command's (``found``)."""

    name: str
    expected: Any
    found: Any

    def __str__(self) -> str:
        return f"{self.name}: expected {self.expected!r} (as recorded), found {self.found!r} (this command)"


def _normalised(value: Any) -> Any:
    """JSON round trip, so that a tuple equals the list it was stored as and 45 equals 45.0."""
    return json.loads(json.dumps(value, default=str))


def setting_differences(recorded: Mapping[str, Any], requested: Mapping[str, Any]) -> list[SettingDifference]:
    """Every setting named in both mappings whose values differ, in ``requested``'s order. A setting that only
    one side names (a dataset recorded before the setting existed) is not compared."""
    return [
        SettingDifference(name, _normalised(recorded[name]), _normalised(value))
        for name, value in requested.items()
        if name in recorded and _normalised(recorded[name]) != _normalised(value)
    ]


class AppendMismatchError(ValueError):
    """``--append`` into a dataset recorded with other settings; the message lists every difference."""

    def __init__(self, root: Path, differences: list[SettingDifference], advice: str) -> None:
        self.root, self.differences = root, differences
        lines = "\n".join(f"  - {d}" for d in differences)
        super().__init__(
            f"--append: the dataset at {root} does not match this recording (nothing was written):\n"
            f"{lines}\n{advice}"
        )


# ----------------------------------------------------------------------------------------------------------
# Committing episodes
# ----------------------------------------------------------------------------------------------------------


def _publish_rank(rel: str) -> tuple[int, str]:
    """Publication order: data and videos, episode metadata, tasks and stats, side files, info.json last."""
    if rel == INFO_FILE:
        return (4, rel)
    if rel.startswith(("data/", "videos/")):
        return (0, rel)
    if rel.startswith(EPISODES_DIR + "/"):
        return (1, rel)
    if rel in (TASKS_FILE, STATS_FILE):
        return (2, rel)
    return (3, rel)


def _publish(root: Path) -> list[str]:
    """Move the files listed in the staging folder's ``COMMIT.json`` into ``root`` (those not moved yet), in
    their order, then delete the staging folder. Returns the files moved by this call."""
    stage = root / STAGING_DIR
    commit = json.loads((stage / COMMIT_FILE).read_text())
    moved = []
    for rel in commit["files"]:
        src = stage / rel
        if src.is_file():
            dst = root / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
            moved.append(rel)
    shutil.rmtree(stage)
    return moved


def repair(root: Path) -> str | None:
    """Finish or undo what a killed recording left in ``root``'s staging folder.

    Returns a sentence saying what was done (which episode was kept or dropped), or None when there was nothing
    to do. A staging folder with ``COMMIT.json`` holds a finished episode and is published; one without it held
    an unfinished episode and is deleted (the root itself was not touched).
    """
    stage = root / STAGING_DIR
    if not stage.exists():
        return None
    if (stage / COMMIT_FILE).is_file():
        episode = json.loads((stage / COMMIT_FILE).read_text())["episode_index"]
        moved = _publish(root)
        if not moved:  # killed while deleting the staging folder of a published episode
            return None
        return (
            f"{root}: a recording was killed while committing its finished episode {episode}; the commit was "
            f"completed ({len(moved)} files moved in). The dataset holds {read_info(root)['total_episodes']} "
            f"episodes."
        )
    shutil.rmtree(stage)
    n = read_info(root)["total_episodes"]
    return (
        f"{root}: a recording was killed while writing episode {n}; that unfinished episode was dropped (it had "
        f"not been committed). The dataset holds its {n} finished episodes."
    )


@contextlib.contextmanager
def _progress_bars_kept() -> Iterator[None]:
    """Keep the ``datasets`` progress-bar setting across a LeRobot call: loading metadata (``load_nested_dataset``
    in 0.7.1) turns the bars back on when it ends, which would print a "Map" bar per saved episode."""
    from datasets.utils import logging as datasets_logging

    enabled = datasets_logging.is_progress_bar_enabled()
    try:
        yield
    finally:
        if not enabled:
            datasets_logging.disable_progress_bar()


@dataclass
class StoreTimings:
    """Seconds spent by :meth:`EpisodeStore.save_episode`: ``write`` is LeRobot's add_frame + save_episode +
    finalize (what a single long-lived writer also spends); ``commit`` is the price of crash safety: preparing
    the staging folder, reopening the writer there and publishing its files."""

    write: float = 0.0
    commit: float = 0.0
    episodes: int = 0


class EpisodeStore:
    """A LeRobotDataset at ``root`` to which every saved episode is committed atomically (module docstring).

    Args:
        repo_id: The dataset's repo id.
        root: The dataset root; it must hold a dataset (:meth:`create` makes a new one) repaired by
            :func:`repair` if a recording into it was killed.
        image_writer_threads: Threads of LeRobot's asynchronous image writer.
    """

    def __init__(self, repo_id: str, root: Path, image_writer_threads: int = 4) -> None:
        self.repo_id = repo_id
        self.root = Path(root)
        self.image_writer_threads = image_writer_threads
        self.timings = StoreTimings()

    @classmethod
    def create(
        cls,
        repo_id: str,
        root: Path,
        *,
        fps: int,
        features: dict[str, dict],
        robot_type: str | None,
        use_videos: bool,
        image_writer_threads: int = 4,
    ) -> EpisodeStore:
        """Make a new empty dataset at ``root`` (which must not exist, or be an empty directory).

        LeRobot writes the new metadata files in place, so it writes them into a sibling folder that is renamed
        to ``root`` once whole: a reader (or a kill) never meets a ``meta/info.json`` cut short."""
        from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata

        root = Path(root)
        building = root.with_name(f".{root.name}.creating")
        if building.exists():  # left by a recorder killed while creating: nothing in it was recorded
            shutil.rmtree(building)
        LeRobotDatasetMetadata.create(
            repo_id=repo_id,
            fps=fps,
            features=features,
            robot_type=robot_type,
            root=building,
            use_videos=use_videos,
        )
        if root.exists():  # an empty directory: replaced by the new dataset
            root.rmdir()
        building.rename(root)
        return cls(repo_id, root, image_writer_threads)

    @property
    def total_episodes(self) -> int:
        """Episodes committed to the root."""
        return int(read_info(self.root)["total_episodes"])

    @property
    def staging(self) -> Path:
        return self.root / STAGING_DIR

    def _prepare_staging(self) -> str | None:
        """A fresh staging folder holding copies of the root's metadata that the writer reads. Returns the
        relative path of the copied episode metadata file (read, never written, by the writer)."""
        stage = self.staging
        if stage.exists():
            shutil.rmtree(stage)
        (stage / "meta").mkdir(parents=True)
        for rel in (INFO_FILE, STATS_FILE, TASKS_FILE):
            if (self.root / rel).is_file():
                shutil.copyfile(self.root / rel, stage / rel)
        last = last_episodes_file(self.root)
        if last is None:
            return None
        rel = last.relative_to(self.root).as_posix()
        (stage / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(last, stage / rel)
        return rel

    def save_episode(
        self, frames: Iterable[Mapping[str, Any]], side_files: Mapping[str, Any] | None = None
    ) -> int:
        """Write one episode and commit it to the root (:meth:`stage_episode`, then :meth:`publish`).
        Returns the episode's index."""
        episode_index = self.stage_episode(frames, side_files)
        t0 = time.perf_counter()
        self.publish()
        self.timings.commit += time.perf_counter() - t0
        self.timings.episodes += 1
        return episode_index

    def stage_episode(
        self, frames: Iterable[Mapping[str, Any]], side_files: Mapping[str, Any] | None = None
    ) -> int:
        """Write one episode into the staging folder, with ``side_files`` (relative path -> JSON payload, e.g. a
        provenance log) to be published in the same commit, and list the files to publish in ``COMMIT.json``:
        from then on the episode survives a kill (:func:`repair` publishes it). Returns the episode's index.

        Videos are encoded in this process (``parallel_encoding=False``): a Ctrl-C sent to the whole process
        group would otherwise kill encoder workers halfway through an episode. On an exception nothing is
        committed and the staging folder is deleted."""
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        t0 = time.perf_counter()
        copied = self._prepare_staging()
        with _progress_bars_kept():
            dataset = LeRobotDataset.resume(
                self.repo_id, root=self.staging, image_writer_threads=self.image_writer_threads
            )
        t1 = time.perf_counter()
        try:
            for frame in frames:
                dataset.add_frame(dict(frame))
            dataset.save_episode(parallel_encoding=False)
            dataset.finalize()
        except BaseException:
            with contextlib.suppress(Exception):
                if dataset.has_pending_frames():
                    dataset.clear_episode_buffer()
                dataset.finalize()
            self.discard_staging()
            raise
        episode_index = dataset.meta.total_episodes - 1
        t2 = time.perf_counter()
        for rel, payload in (side_files or {}).items():
            atomic_write_json(self.staging / rel, payload)
        files = sorted(
            (
                rel
                for p in self.staging.rglob("*")
                if p.is_file()
                and (rel := p.relative_to(self.staging).as_posix()).startswith(PUBLISHED_DIRS)
                and rel != copied
                and not p.name.startswith(".")
            ),
            key=_publish_rank,
        )
        atomic_write_json(self.staging / COMMIT_FILE, {"episode_index": episode_index, "files": files})
        self.timings.write += t2 - t1
        self.timings.commit += (t1 - t0) + (time.perf_counter() - t2)
        return episode_index

    def publish(self) -> list[str]:
        """Move the staged episode's files into the root, ``meta/info.json`` last (which commits it), and
        delete the staging folder. Returns the files moved."""
        return _publish(self.root)

    def settle(self) -> None:
        """After an exception in :meth:`save_episode`: finish publishing an episode already committed to the
        staging folder, or delete a staging folder without a commit. An error doing so is logged, not raised
        (the next :func:`repair` settles it)."""
        try:
            if (self.staging / COMMIT_FILE).is_file():
                _publish(self.root)
            else:
                self.discard_staging()
        except OSError as err:
            logger.warning(f"{self.root}: could not settle {STAGING_DIR} ({err}); the next --append will")

    def discard_staging(self) -> None:
        """Delete a staging folder that holds no committed episode (after an exception while writing)."""
        stage = self.staging
        if stage.exists() and not (stage / COMMIT_FILE).is_file():
            shutil.rmtree(stage, ignore_errors=True)

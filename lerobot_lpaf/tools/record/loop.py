"""The recording loop of ``lpaf-record``: scripted-expert episodes rolled out in memory, each committed to the
dataset once complete, with Ctrl-C / SIGTERM deferred while it is written (:class:`StopGuard`)."""

from __future__ import annotations

import contextlib
import shutil
import signal
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_lpaf.tools.common.io import atomic_write_json
from lerobot_lpaf.tools.record.dataset import RECORD_LOG_FILE, new_log, open_store
from lerobot_lpaf.tools.record.settings import (
    REFERENCE_KEY,
    WRIST_KEY,
    RecordSettings,
    build_features,
    camera_streams,
    make_env,
)
from lerobot_lpaf.tools.record.store import EpisodeStore

# ----------------------------------------------------------------------------------------------------------
# Interruption
# ----------------------------------------------------------------------------------------------------------


class StopGuard:
    """Turns SIGINT / SIGTERM into ``KeyboardInterrupt``, except inside :meth:`deferred` sections (writing an
    episode, finalizing), where the signal is remembered and raised when the section ends."""

    def __init__(self) -> None:
        self.signal_received: int | None = None
        self._defer_depth = 0
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        self.signal_received = signum
        if self._defer_depth == 0:
            raise KeyboardInterrupt(f"signal {signal.Signals(signum).name}")
        print(
            f"\nlpaf-record: {signal.Signals(signum).name} received, stopping after the episode or write in progress (finished episodes are kept)...",
            file=sys.stderr,
        )

    def install(self) -> StopGuard:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)
        return self

    def uninstall(self) -> None:
        for sig, prev in self._previous.items():
            signal.signal(sig, prev)
        self._previous.clear()

    @contextlib.contextmanager
    def deferred(self, raise_after: bool = True) -> Iterator[None]:
        self._defer_depth += 1
        try:
            yield
        finally:
            self._defer_depth -= 1
        if raise_after and self._defer_depth == 0 and self.signal_received is not None:
            raise KeyboardInterrupt(f"signal {signal.Signals(self.signal_received).name}")


# ----------------------------------------------------------------------------------------------------------
# Episodes
# ----------------------------------------------------------------------------------------------------------


@dataclass
class Episode:
    seed: int
    frames: list[dict]
    success: bool
    task: str
    # The pose of every auxiliary camera drawn for this episode (--aux-camera with ranges): stream -> pose dict.
    camera_poses: dict[str, dict[str, Any]] = field(default_factory=dict)
    # The appearance the episode starts with when it is drawn per episode (--appearance with ranges), as a dict.
    appearance: dict[str, Any] | None = None


def run_episode(env, expert, seed: int, aux_poses: dict[str, Any], wrist: bool) -> Episode:
    """Roll the scripted expert out for one episode; frames are kept in memory (nothing touches the disk).

    Frame t holds the observation before action t (all cameras rendered at that instant) and action t."""
    obs, info = env.reset(seed=seed)
    expert.reset(env)
    task = str(env.unwrapped.task_description)
    frames: list[dict] = []
    success = bool(info.get("is_success", False))
    while True:
        action = np.asarray(expert.act(env), dtype=np.float32)  # (action_dim,): 2 table tasks, 4 MetaWorld
        frame = {REFERENCE_KEY: obs["pixels"]["global"]}
        if aux_poses:
            views = env.unwrapped.render_global_views(aux_poses)
            for key in aux_poses:
                frame[key] = views[key]
        if wrist:
            frame[WRIST_KEY] = obs["pixels"]["wrist"]
        frame["observation.state"] = np.asarray(obs["agent_pos"], dtype=np.float32)
        frame["action"] = action
        frame["task"] = task
        frames.append(frame)
        obs, _reward, terminated, truncated, info = env.step(action)
        success = bool(info.get("is_success", False))
        if terminated or truncated:
            break
    return Episode(seed=seed, frames=frames, success=success, task=task)


# ----------------------------------------------------------------------------------------------------------
# The recording
# ----------------------------------------------------------------------------------------------------------


@dataclass
class RecordSummary:
    root: Path
    saved: int = 0
    failed: int = 0
    attempted: int = 0
    frames: int = 0
    total_episodes: int = 0
    seconds: float = 0.0
    interrupted: bool = False
    appended: bool = False
    rollout_s: float = 0.0  # expert planning, simulation and rendering
    write_s: float = 0.0  # LeRobot's add_frame + save_episode + finalize (image files, parquet, stats)
    commit_s: float = 0.0  # crash safety: reopening the writer per episode and publishing its files
    episode_seeds: list[int] = field(default_factory=list)


@dataclass(frozen=True)
class RecordJob:
    """What to record where (the options that do not shape the recorded data)."""

    repo_id: str
    root: Path
    num_episodes: int  # episodes to save in this run (replaced by the missing ones with until_episodes)
    until_episodes: int | None  # record until the dataset holds this many (None: num_episodes more)
    seed: int | None  # first attempted seed; None: 0, or with append the seed after the dataset's last one
    max_attempts: int | None  # None: 2 * num_episodes + 5
    use_videos: bool
    only_successful: bool
    append: bool


def seed_range(job: RecordJob, log: dict[str, Any]) -> tuple[int, int]:
    """(first seed, maximum attempts) of this recording into the dataset whose recording log is ``log``.

    Raises:
        ValueError: some of those seeds were already recorded (or failed) in this dataset.
    """
    first_seed = job.seed if job.seed is not None else int(log.get("next_seed", 0))
    used = {e["seed"] for e in log["episodes"]} | set(log["failed_seeds"])
    max_attempts = job.max_attempts if job.max_attempts is not None else 2 * job.num_episodes + 5
    clash = used & set(range(first_seed, first_seed + max_attempts))
    if clash:
        raise ValueError(
            f"--seed {first_seed}: seeds {sorted(clash)[:5]}... were already recorded in this dataset; "
            f"omit --seed to continue after them (next unused: {log.get('next_seed')})"
        )
    return first_seed, max_attempts


def keep_episode(
    store: EpisodeStore,
    log: dict[str, Any],
    episode: Episode,
    guard: StopGuard,
    job: RecordJob,
    summary: RecordSummary,
) -> dict[str, Any]:
    """Commit a finished episode with the recording log, or only log its seed when it failed and only
    successful episodes are kept; returns the recording log as written."""
    seed = episode.seed
    if episode.success or not job.only_successful:
        entry: dict[str, Any] = {
            "episode_index": store.total_episodes,
            "seed": seed,
            "success": episode.success,
            "length": len(episode.frames),
        }
        if episode.camera_poses:  # committed with the episode: a kill never leaves one without its poses
            entry["camera_poses"] = episode.camera_poses
        if episode.appearance is not None:
            entry["appearance"] = episode.appearance
        committed = {**log, "episodes": [*log["episodes"], entry], "next_seed": seed + 1}
        with guard.deferred():  # the log is published with the episode, in the same commit
            store.save_episode(episode.frames, side_files={RECORD_LOG_FILE: committed})
        summary.saved += 1
        summary.frames += len(episode.frames)
        summary.episode_seeds.append(seed)
        return committed
    summary.failed += 1
    log = {**log, "failed_seeds": [*log["failed_seeds"], seed], "next_seed": seed + 1}
    with guard.deferred():
        atomic_write_json(job.root / RECORD_LOG_FILE, log)
    return log


def record_episodes(
    env: Any,
    expert: Any,
    store: EpisodeStore,
    log: dict[str, Any],
    settings: RecordSettings,
    aux_poses: dict[str, Any],
    guard: StopGuard,
    job: RecordJob,
    summary: RecordSummary,
) -> None:
    """Attempt episodes at consecutive seeds until ``job.num_episodes`` are saved or the attempts run out.

    ``aux_poses``: the auxiliary cameras of fixed pose; those drawn per episode are added from each episode's
    seed (:meth:`RecordSettings.episode_aux_poses`) and logged with the episode, as is the appearance an
    episode starts with when it is drawn per episode (:meth:`RecordSettings.episode_appearance`)."""
    from tqdm import tqdm

    first_seed, max_attempts = seed_range(job, log)
    bar = tqdm(
        total=job.num_episodes, desc=f"lpaf-record {settings.task}", unit="episode", dynamic_ncols=True
    )
    seed = first_seed
    while summary.saved < job.num_episodes and summary.attempted < max_attempts:
        t_ep = time.perf_counter()
        drawn = settings.episode_aux_poses(seed)
        # A signal during the rollout is raised when it ends (the episode is then dropped, not saved): raised
        # inside MuJoCo's rendering it would surface as a ctypes error instead of a KeyboardInterrupt.
        with guard.deferred():
            episode = run_episode(env, expert, seed, {**aux_poses, **drawn}, settings.wrist)
        episode.camera_poses = {key: pose.as_dict() for key, pose in drawn.items()}
        appearance = settings.episode_appearance(seed)
        episode.appearance = None if appearance is None else appearance.as_dict()
        summary.rollout_s += time.perf_counter() - t_ep
        summary.attempted += 1
        saved_before = summary.saved
        log = keep_episode(store, log, episode, guard, job, summary)
        if summary.saved > saved_before:
            bar.update(1)
        bar.set_postfix(success=f"{summary.saved}/{summary.attempted}", failed=summary.failed)
        seed += 1
    bar.close()


def _settle(store: EpisodeStore | None, created: bool, root: Path, summary: RecordSummary) -> None:
    """The store's last word: an interrupted commit finished or dropped, its totals and timings in ``summary``."""
    if store is None:
        return
    store.settle()  # after an exception while committing: finish the commit or drop its files
    summary.total_episodes = store.total_episodes
    summary.write_s, summary.commit_s = store.timings.write, store.timings.commit
    if created and summary.total_episodes == 0:
        # Nothing was recorded into the directory this run made: leave no empty dataset behind.
        shutil.rmtree(root, ignore_errors=True)


def run_recording(settings: RecordSettings, job: RecordJob) -> RecordSummary:
    """Record into a new dataset at ``job.root``, or append to the one there; a Ctrl-C / SIGTERM (or a kill)
    keeps every finished episode. Returns what was recorded."""
    from lerobot_lpaf.envs.experts import make_expert

    guard = StopGuard().install()
    summary = RecordSummary(root=job.root)
    t0 = time.perf_counter()
    store: EpisodeStore | None = None
    created = False
    env = None
    try:
        env, env_cfg = make_env(settings)
        expert = make_expert(env, settings.expert_options)
        features = build_features(settings, env_cfg, job.use_videos)
        aux_poses = settings.fixed_aux_poses()
        # The wrist camera's field of view as the env built it (--wrist-fovy, or the env's own: MetaWorld's).
        settings.wrist_fovy_deg = float(env.unwrapped.wrist_fovy) if settings.wrist else None
        streams = camera_streams(settings, settings.wrist_fovy_deg)
        requested_log = new_log(settings, env_cfg, job.use_videos, job.only_successful)
        with guard.deferred():
            store, log, appended = open_store(
                job.repo_id,
                job.root,
                settings,
                features,
                streams,
                requested_log,
                job.append,
                int(env_cfg.fps),
            )
            created = not appended
            summary.appended = appended
        if job.until_episodes is not None:  # only the missing episodes (none: a finished recording)
            job = replace(job, num_episodes=max(0, job.until_episodes - store.total_episodes))
        record_episodes(env, expert, store, log, settings, aux_poses, guard, job, summary)
    except KeyboardInterrupt:
        summary.interrupted = True
        print(
            f"\nlpaf-record: interrupted; keeping the {summary.saved} finished episodes "
            f"(the episode in progress is dropped)",
            file=sys.stderr,
        )
    finally:
        with guard.deferred(raise_after=False):
            _settle(store, created, job.root, summary)
            if env is not None:
                env.close()
        guard.uninstall()
    summary.seconds = time.perf_counter() - t0
    return summary

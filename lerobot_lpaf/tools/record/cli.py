"""``lpaf-record``: record scripted-expert episodes with paired multiview cameras into a LeRobotDataset v3.

Each frame holds, rendered at the same simulation instant:
    observation.images.global        the reference global camera (``--reference-azimuth``, default 0 deg)
    observation.images.global_p45..  auxiliary global cameras (``--aux-azimuths``; name ``global_{p|m}{|a|}``)
    observation.images.global_NAME   auxiliary global cameras at any pose, fixed or drawn per episode from ranges
                                     (``--aux-camera NAME:az=..,el=..``, :mod:`lerobot_lpaf.tools.record.cameras`)
    observation.images.wrist         the wrist camera (unless ``--no-wrist``)
    observation.state                the pusher position (2,), gym-pusht pixels; metaworld_mv: the hand
                                     position and gripper opening (4,)
    action                           the expert's absolute target (2,), gym-pusht pixels; metaworld_mv:
                                     MetaWorld's hand displacement and gripper effort (4,)
    task                             the env's language instruction (metaworld_mv: the MetaWorld task's)
and ``meta/lpaf_cameras.json`` records each stream's role and camera pose (or its ranges), the recording log
``meta/lpaf_record.json`` each episode's drawn poses (committed with the episode). The scene is the one with the landmark
behind the far wall (``--landmark``, the default) or the 4-fold-symmetric table (``--no-landmark``), recorded in
``meta/lpaf_record.json``; a log from before the flag existed is the symmetric table. ``--appearance SPEC``
(repeatable, :mod:`lerobot_lpaf.tools.common.appearance`) sets the scene's lights, colours and distractor objects,
fixed, drawn per episode from ranges or drifting; the log records it (``settings.appearance``, ``{}`` = today's
scene, also for a log from before the option) and, with ranges, each episode's starting appearance.

Safety: an episode is buffered in memory and only written once it is complete, then committed to the dataset
atomically (:mod:`lerobot_lpaf.tools.record.store`), with Ctrl-C / SIGTERM deferred while it is written. Killed
at any moment, SIGKILL included, the recorder keeps every finished episode: the root loads with
``LeRobotDataset(repo_id, root=...)``, and the same command with ``--append`` first finishes or drops (and says
which) the episode that was being committed, then goes on. An existing dataset is never overwritten: the
recorder refuses, or appends with ``--append`` after checking that every recorded setting (task, cameras and their
poses or ranges, image size, wrist, landmark, appearance, storage, fps, the env's own settings such as the number of buttons)
is this command's.

The tasks are the env types with a scripted expert (``pusht3d``, ``buttons3d``, ``metaworld_mv``: MetaWorld v3's
scripted policies, the MetaWorld task chosen with ``--metaworld-task``); the dataset's fps is the env's control
rate (10 Hz for the table tasks, 80 Hz for MetaWorld). Options that set env config fields a task does not have
(``--landmark``, ``--appearance``, ... for metaworld_mv) are refused naming the tasks that take them (``--help``
lists them).

Example::

    lpaf-record --task=pusht3d --repo-id=local/pusht3d_mv --root=data/pusht3d_mv --num-episodes=100
    lpaf-record --task=metaworld_mv --metaworld-task=pick-place-v3 --repo-id=local/mw_pick_place \
        --root=data/mw_pick_place --num-episodes=50 --aux-azimuths=-45,45
"""


# This module is the CLI (record + main). The parser and the settings it asks for live in record_args, what
# shapes the data in record_settings, the recording log and the dataset checks in record_dataset, the recording
# loop in record_loop (and the crash-safe storage in dataset_store); their names stay importable from here.

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from lerobot_lpaf.tools.record.args import build_parser, job_from_args, parse_azimuths, settings_from_args
from lerobot_lpaf.tools.record.dataset import (
    APPEND_ADVICE,
    ENV_ADVICE,
    EPISODE_LENGTH_LABEL,
    FPS_LABEL,
    KEPT_LABEL,
    RECORD_LOG_FILE,
    RECORD_LOG_FORMAT,
    SETTING_LABELS,
    STORAGE_LABEL,
    check_append,
    comparable_settings,
    new_log,
    open_store,
    read_log,
)
from lerobot_lpaf.tools.record.loop import (
    Episode,
    RecordJob,
    RecordSummary,
    StopGuard,
    keep_episode,
    record_episodes,
    run_episode,
    run_recording,
    seed_range,
)
from lerobot_lpaf.tools.record.settings import (
    REFERENCE_KEY,
    WRIST_KEY,
    RecordSettings,
    aux_stream_key,
    build_features,
    camera_streams,
    env_config_kwargs,
    make_env,
    record_tasks,
)
from lerobot_lpaf.tools.record.store import check_root

__all__ = [
    "APPEND_ADVICE",
    "ENV_ADVICE",
    "EPISODE_LENGTH_LABEL",
    "FPS_LABEL",
    "KEPT_LABEL",
    "RECORD_LOG_FILE",
    "RECORD_LOG_FORMAT",
    "REFERENCE_KEY",
    "SETTING_LABELS",
    "STORAGE_LABEL",
    "WRIST_KEY",
    "Episode",
    "RecordJob",
    "RecordSettings",
    "RecordSummary",
    "StopGuard",
    "aux_stream_key",
    "build_features",
    "build_parser",
    "camera_streams",
    "check_append",
    "comparable_settings",
    "env_config_kwargs",
    "job_from_args",
    "keep_episode",
    "main",
    "make_env",
    "new_log",
    "open_store",
    "parse_azimuths",
    "read_log",
    "record",
    "record_episodes",
    "record_tasks",
    "run_episode",
    "run_recording",
    "seed_range",
    "settings_from_args",
]


def record(argv: Sequence[str] | None = None) -> RecordSummary:
    """Run the recorder with CLI arguments ``argv``; returns what was recorded."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        settings = settings_from_args(args)
    except ValueError as err:
        parser.error(str(err))
    from lerobot.utils.constants import HF_LEROBOT_HOME

    root = Path(args.root) if args.root is not None else HF_LEROBOT_HOME / args.repo_id
    try:
        check_root(root, args.append)
    except FileExistsError as err:
        parser.error(str(err))
    return run_recording(settings, job_from_args(args, root))


def main(argv: Sequence[str] | None = None) -> None:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    import datasets

    datasets.disable_progress_bars()  # one "Map" bar per saved episode would drown the recorder's own bar
    try:
        s = record(argv)
    except (ValueError, FileExistsError) as err:
        print(f"lpaf-record: error: {err}", file=sys.stderr)
        sys.exit(2)
    rate = 60.0 * s.attempted / s.seconds if s.seconds > 0 else float("nan")
    state = "interrupted" if s.interrupted else "done"
    print(
        f"lpaf-record {state}: saved {s.saved} episodes ({s.frames} frames), dropped {s.failed} failed expert "
        f"episodes of {s.attempted} attempted, in {s.seconds:.1f} s ({rate:.1f} episodes/min; rollouts "
        f"{s.rollout_s:.1f} s, writing {s.write_s:.1f} s, committing {s.commit_s:.1f} s); dataset now "
        f"holds {s.total_episodes} episodes at {s.root}" + (" (appended)" if s.appended else "")
    )
    if s.interrupted:
        sys.exit(130)


if __name__ == "__main__":
    main()

"""``lpaf-record``'s command line: the parser, and the recording settings it asks for (checked)."""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path

from lerobot_lpaf.tools.common.appearance import add_appearance_option, parse_appearance_option
from lerobot_lpaf.tools.common.cli import ChoicesHelpFormatter, add_scene_flags, choices_block
from lerobot_lpaf.tools.record.cameras import parse_aux_cameras
from lerobot_lpaf.tools.record.loop import RecordJob
from lerobot_lpaf.tools.record.settings import (
    ENV_FIELD_OPTIONS,
    REFERENCE_KEY,
    WRIST_KEY,
    RecordSettings,
    aux_stream_key,
    env_config_class,
    env_config_fields,
    make_env_config,
    record_tasks,
)

# --aux-azimuths when neither it nor --aux-camera is given.
DEFAULT_AUX_AZIMUTHS = "-90,-45,45,90"
METAWORLD_TASK_OPTION = "--metaworld-task"
# The options only some tasks take, as --help spells them -> their argparse dest (None when not given).
TASK_OPTIONS: dict[str, str] = {
    METAWORLD_TASK_OPTION: "metaworld_task",
    "--wrist-fovy": "wrist_fovy",
    "--landmark / --no-landmark": "landmark",
    "--target-color": "target_color",
    "--appearance": "appearance",
}


def option_tasks(option: str) -> list[str]:
    """The tasks (``--task``) that take ``option`` (a key of :data:`TASK_OPTIONS`): metaworld_mv for
    ``--metaworld-task`` (a table task's env type is its task), else those whose env config has every field the
    option sets (:data:`~lerobot_lpaf.tools.record.settings.ENV_FIELD_OPTIONS`)."""
    if option == METAWORLD_TASK_OPTION:
        return ["metaworld_mv"]
    fields = {f for f, o in ENV_FIELD_OPTIONS.items() if o == option}
    return [task for task in record_tasks() if fields <= env_config_fields(task)]


def check_task_options(args: argparse.Namespace) -> None:
    """Refuse an option given (not None) that ``args.task`` does not take.

    Raises:
        ValueError: naming the option, the task, the tasks that take it and what to do.
    """
    for option, dest in TASK_OPTIONS.items():
        tasks = option_tasks(option)
        if getattr(args, dest) is None or args.task in tasks:
            continue
        if option == METAWORLD_TASK_OPTION:
            why = "it names a MetaWorld task; a table task's env type is its task"
        else:
            fields = "/".join(sorted(f for f, o in ENV_FIELD_OPTIONS.items() if o == option))
            why = f"it sets the env config field {fields}, which {args.task}'s config does not have"
        raise ValueError(
            f"{option}: --task={args.task} does not take it ({why}; the tasks that take it: {', '.join(tasks)}); "
            f"leave {option} out for --task={args.task}"
        )


def parse_azimuths(text: str, option: str = "--aux-azimuths") -> list[float]:
    """Parse a comma list of azimuths in degrees (empty string: none). Raises ValueError naming the option."""
    text = text.strip()
    if not text:
        return []
    out: list[float] = []
    for part in text.split(","):
        try:
            value = float(part)
        except ValueError:
            raise ValueError(
                f"{option}: expected a comma list of angles in degrees (e.g. -90,-45,45,90), "
                f"found {part.strip()!r} in {text!r}"
            ) from None
        if not math.isfinite(value):
            raise ValueError(f"{option}: expected finite angles, found {part.strip()!r}")
        out.append(value)
    if len(set(out)) != len(out):
        raise ValueError(f"{option}: found a repeated angle in {text!r}")
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpaf-record",
        description=(
            "Record scripted-expert episodes of a 3D task into a LeRobotDataset v3 with a reference global "
            "camera, auxiliary global cameras rendered at the same instant, a wrist camera, state and action. "
            "Any kill, SIGKILL included, keeps every finished episode; an existing dataset is never overwritten."
        ),
        epilog=choices_block("Tasks (--task):", record_tasks())
        + "\n\n"
        + choices_block(
            "Options only some tasks take (every other option applies to every task):",
            {option: ", ".join(option_tasks(option)) for option in TASK_OPTIONS},
        ),
        formatter_class=ChoicesHelpFormatter,
    )
    p.add_argument(
        "--task",
        required=True,
        help=f"env type to record: one of {', '.join(record_tasks())} (each listed at the end with what it is, "
        "then the options only some tasks take).",
    )
    p.add_argument(
        METAWORLD_TASK_OPTION,
        default=None,
        metavar="NAME",
        help="metaworld_mv: the MetaWorld v3 task to record (the env config's task, --env.task in lerobot-eval), "
        "e.g. reach-v3, push-v3, pick-place-v3, door-open-v3 (default: push-v3, the env config's); several joined "
        "by + record one multi-task dataset, attempt seed s running task s %% n (drawer-open-v3+plate-slide-v3: "
        "even seeds open the drawer). Each episode's task in the dataset is its task's instruction, e.g. 'Push the "
        "puck to a goal'.",
    )
    p.add_argument(
        "--repo-id", required=True, help="dataset repo id stored in the metadata, e.g. local/pusht3d_mv."
    )
    p.add_argument(
        "--root",
        type=Path,
        default=None,
        help="dataset directory (default: $HF_LEROBOT_HOME/<repo-id>). Must be new, empty, or (with --append) "
        "an existing dataset recorded with the same streams.",
    )
    count = p.add_mutually_exclusive_group()
    count.add_argument(
        "--num-episodes", type=int, default=50, help="episodes to save in the dataset (in this run)."
    )
    count.add_argument(
        "--until-episodes",
        type=int,
        default=None,
        metavar="N",
        help="instead of --num-episodes: record until the dataset holds N episodes (with --append, only the "
        "missing ones: the same command resumes a killed recording and does nothing once it is complete).",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the first attempted episode; attempt i uses seed+i (default: 0, or with --append the "
        "seed after the last one used in the dataset).",
    )
    p.add_argument("--image-size", type=int, default=96, help="side of every (square) camera image, pixels.")
    p.add_argument(
        "--reference-azimuth",
        type=float,
        default=0.0,
        help="azimuth (deg) of the reference global camera, stored as observation.images.global.",
    )
    p.add_argument(
        "--aux-azimuths",
        default=None,
        help="comma list of azimuths (deg) of the auxiliary global cameras, at the reference camera's "
        "elevation, distance and fovy, each stored as observation.images.global_{p|m}<|angle|> (empty string: "
        f"none; default: {DEFAULT_AUX_AZIMUTHS}, or none when --aux-camera is given).",
    )
    p.add_argument(
        "--aux-camera",
        action="append",
        default=None,
        metavar="NAME:KEY=VALUE,...",
        help="an auxiliary global camera at any pose, stored as observation.images.global_<NAME>; repeat for "
        "more. Keys: az (deg), el (deg), dist (m), fovy (deg), offset (look-at x/y, m), roll (deg); one left "
        "out is the reference camera's. A fixed pose: high:az=45,el=65,dist=1.0,fovy=40,offset=0.03/-0.02,roll=5; "
        "a value lo..hi is drawn anew for every episode (from its seed and the stream), e.g. "
        "orbit:az=-90..90,el=35..75. meta/lpaf_cameras.json records each pose or its ranges, "
        "meta/lpaf_record.json the pose of every episode.",
    )
    p.add_argument(
        "--elevation",
        type=float,
        default=None,
        help="elevation (deg) of every global camera (default: the env's).",
    )
    p.add_argument(
        "--distance",
        type=float,
        default=None,
        help="distance (m) of the global cameras from the table centre (default: the env's).",
    )
    p.add_argument(
        "--fovy",
        type=float,
        default=None,
        help="vertical field of view (deg) of the global cameras (default: the env's).",
    )
    p.add_argument(
        "--wrist-fovy",
        type=float,
        default=None,
        help="field of view (deg) of the wrist camera, pusht3d and buttons3d (default: the env's; metaworld_mv's "
        "is MetaWorld's gripperPOV, recorded in meta/lpaf_cameras.json).",
    )
    p.add_argument("--no-wrist", action="store_true", help="record without the wrist camera stream.")
    add_scene_flags(
        p,
        landmark_help="record the scene with its landmark behind the far wall (--env.landmark=true), which makes the "
        "global camera's azimuth visible in its image: the default (the flag is kept for older commands).",
        no_landmark_help="record the 4-fold-symmetric table without the landmark (--env.landmark=false; the default before "
        "the landmark became it), e.g. for the symmetry study; evaluate with --env.landmark=false.",
    )
    p.set_defaults(landmark=None)  # not given: the landmark for the table tasks, nothing for metaworld_mv
    p.add_argument(
        "--target-color",
        default=None,
        help="buttons3d: name this colour's button (always on the table) in every episode, the task for a policy "
        "without an instruction input such as ACT; evaluate with --env.target_color=<colour>. Default: a random "
        "button of each episode.",
    )
    add_appearance_option(
        p,
        "Every camera sees it. meta/lpaf_record.json records it (compared on --append) and, with ranges, the "
        "appearance each episode starts with; evaluate with lpaf-sweep --appearance (or lerobot-eval's "
        "--env.appearance.*, --env.appearance_ranges.*, --env.light_drift.*).",
    )
    storage = p.add_mutually_exclusive_group()
    storage.add_argument(
        "--images",
        dest="video",
        action="store_false",
        help="store frames as PNG images (the default: fast to decode on CPU).",
    )
    storage.add_argument(
        "--video",
        dest="video",
        action="store_true",
        help="store frames as MP4 videos (smaller, slower to decode).",
    )
    p.set_defaults(video=False)
    ok = p.add_mutually_exclusive_group()
    ok.add_argument(
        "--only-successful",
        dest="only_successful",
        action="store_true",
        help="drop expert episodes that fail (the default) and report how many.",
    )
    ok.add_argument(
        "--keep-failed",
        dest="only_successful",
        action="store_false",
        help="also save episodes where the expert failed.",
    )
    p.set_defaults(only_successful=True)
    p.add_argument(
        "--max-attempts",
        type=int,
        default=None,
        help="stop after this many expert episodes even if "
        "fewer than --num-episodes succeeded (default: 2 * num-episodes + 5).",
    )
    p.add_argument("--max-steps", type=int, default=None, help="episode step limit (default: the env's).")
    p.add_argument(
        "--expert-option",
        action="append",
        default=None,
        metavar="NAME=VALUE",
        help="a setting of the task's scripted expert, repeatable, e.g. pusht3d's --expert-option travel_cost=2 "
        "--expert-option switch_margin_px=5 (the settings are its constructor's numeric arguments: "
        "lerobot_lpaf.envs.experts; a wrong name lists them). Recorded in meta/lpaf_record.json and compared "
        "on --append (default: the expert's own settings, the recorded datasets' expert).",
    )
    p.add_argument(
        "--append",
        "--resume",
        dest="append",
        action="store_true",
        help="add episodes to the existing dataset at --root, which must have been recorded with the same "
        "settings (every difference is listed, nothing is written); what a killed recording left is first "
        "finished or dropped.",
    )
    return p


def settings_from_args(args: argparse.Namespace) -> RecordSettings:
    """The recording settings the parsed options ask for, checked (the env config built from them too).

    Raises:
        ValueError: naming the option, what was expected and what was found.
    """
    tasks = record_tasks()
    if args.task not in tasks:
        raise ValueError(f"--task: expected one of {', '.join(tasks)}, found {args.task!r}")
    check_task_options(args)
    if args.aux_azimuths is not None:
        aux_text = args.aux_azimuths
    else:
        aux_text = "" if args.aux_camera else DEFAULT_AUX_AZIMUTHS
    aux = parse_azimuths(aux_text)
    if args.reference_azimuth in aux:
        raise ValueError(f"--aux-azimuths: {args.reference_azimuth:g} is the reference azimuth already")
    keys = [aux_stream_key(a) for a in aux]
    if len(set(keys)) != len(keys):
        raise ValueError(f"--aux-azimuths: angles {aux} give the same stream name twice ({keys})")
    if args.num_episodes < 1:
        raise ValueError(f"--num-episodes: expected an integer >= 1, found {args.num_episodes}")
    if args.until_episodes is not None and args.until_episodes < 1:
        raise ValueError(f"--until-episodes: expected an integer >= 1, found {args.until_episodes}")
    if args.max_steps is not None and args.max_steps < 1:
        raise ValueError(f"--max-steps: expected an integer >= 1, found {args.max_steps}")
    from lerobot_lpaf.envs.camera import CameraPose
    from lerobot_lpaf.envs.metaworld.tasks import check_task

    defaults = env_config_class(args.task)
    taken = option_task_dests(args.task)
    metaworld_task = None
    if "metaworld_task" in taken:  # the MetaWorld task, named in the log
        metaworld_task = check_task(METAWORLD_TASK_OPTION, args.metaworld_task or defaults.task)
    landmark = None
    if "landmark" in taken:
        landmark = True if args.landmark is None else args.landmark
    distance = args.distance if args.distance is not None else defaults.camera_distance
    elevation = args.elevation if args.elevation is not None else defaults.camera_elevation
    fovy = args.fovy if args.fovy is not None else defaults.camera_fovy
    for a in [args.reference_azimuth, *aux]:  # validates every pose with the env's own checks
        CameraPose(a, elevation_deg=elevation, distance_m=distance, fovy_deg=fovy)
    reference = {
        "azimuth_deg": float(args.reference_azimuth),
        "elevation_deg": float(elevation),
        "distance_m": float(distance),
        "fovy_deg": float(fovy),
    }
    appearance = parse_appearance_option(args.appearance)
    expert = parse_expert_options(args.task, args.expert_option or [])
    aux_cameras = parse_aux_cameras(args.aux_camera or [], reference)
    clash = sorted(set(aux_cameras) & {*keys, REFERENCE_KEY, WRIST_KEY})
    if clash:
        raise ValueError(f"--aux-camera: {clash} is already the name of another stream; choose another NAME")
    settings = RecordSettings(
        task=args.task,
        image_size=(args.image_size, args.image_size),
        reference_azimuth_deg=float(args.reference_azimuth),
        aux_azimuths_deg=aux,
        elevation_deg=float(elevation),
        distance_m=float(distance),
        fovy_deg=float(fovy),
        wrist=not args.no_wrist,
        landmark=landmark,
        wrist_fovy_deg=args.wrist_fovy,
        max_steps=args.max_steps,
        aux_cameras=aux_cameras,
        target_color=args.target_color,
        appearance=appearance,
        expert_options=expert,
        metaworld_task=metaworld_task,
    )
    try:  # the env config checks what it is given: a bad value fails here, before anything is written
        make_env_config(settings)
    except ValueError as err:
        # The config names its --env.<field>: say which of this command's options set it.
        named = [f for f in re.findall(r"--env\.(\w+)", str(err)) if f in ENV_FIELD_OPTIONS]
        given = f" (set by {', '.join(dict.fromkeys(ENV_FIELD_OPTIONS[f] for f in named))})" if named else ""
        raise ValueError(
            f"--task={args.task}: the env config refuses this command's settings{given}: {err}"
        ) from None
    return settings


def option_task_dests(task: str) -> set[str]:
    """The argparse dests of the :data:`TASK_OPTIONS` that ``task`` takes."""
    return {dest for option, dest in TASK_OPTIONS.items() if task in option_tasks(option)}


def parse_expert_options(task: str, items: list[str]) -> dict[str, float]:
    """``--expert-option NAME=VALUE`` items -> {name: value}, checked against the task's expert.

    Raises:
        ValueError: an item without ``=``, a name given twice, or what
            :func:`lerobot_lpaf.envs.experts.check_expert_options` rejects.
    """
    from lerobot_lpaf.envs.experts import EXPERTS, check_expert_options

    options: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--expert-option: expected NAME=VALUE (e.g. travel_cost=2), found {item!r}")
        if name.strip() in options:
            raise ValueError(f"--expert-option: {name.strip()} is given twice")
        options[name.strip()] = value.strip()
    return check_expert_options(EXPERTS[task], options)


def job_from_args(args: argparse.Namespace, root: Path) -> RecordJob:
    """What the parsed options ask to record into the dataset at ``root``."""
    return RecordJob(
        repo_id=args.repo_id,
        root=root,
        num_episodes=args.num_episodes,
        until_episodes=args.until_episodes,
        seed=args.seed,
        max_attempts=args.max_attempts,
        use_videos=args.video,
        only_successful=args.only_successful,
        append=args.append,
    )

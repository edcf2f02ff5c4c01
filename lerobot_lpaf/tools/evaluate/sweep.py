"""``lpaf-sweep``: success rate of one or several policies over every kind of global-camera move: a grid of
viewpoints over any pose dimension (azimuth over the full circle, elevation, distance, field of view, look-at
offset, roll) and random remounts (N episodes, each from a camera pose drawn from stated ranges); and over the
scene's appearance: ``--appearance SPEC`` for every episode (fixed, drawn per episode from ranges, drifting
lights; :mod:`lerobot_lpaf.tools.common.appearance`) and appearance dimensions of the grid (light intensities,
the light's direction, distractor counts), crossed with the camera's.

Every cell is evaluated with lerobot-eval's own code path (:mod:`lerobot_lpaf.tools.evaluate.rollout`): the env is
built by ``lerobot.envs.factory.make_env`` from the env config with the global camera moved, the policy by
``lerobot.policies.make_policy`` and its *saved* processors by ``make_pre_post_processors`` with the same
device / rename overrides lerobot-eval passes, env processors by ``make_env_pre_post_processors``, and the
rollouts by ``lerobot.scripts.lerobot_eval.eval_policy`` with ``start_seed=seed``, so episode ``i`` of every
viewpoint and every policy starts from the same initial state (seed ``seed + i``). A remount episode's camera
pose is drawn from its seed too (:mod:`lerobot_lpaf.tools.evaluate.remount`): the same poses for every policy.
The scene is the env's default (the landmark; ``--env.landmark=false``: the symmetric table); a policy whose
checkpoint says it was trained on the other scene gets a warning naming the flag that matches it.

Outputs in ``--output-dir``:
    results.json            every evaluated grid cell (also cells of earlier runs with other settings),
                            rewritten atomically after each cell; a re-run skips cells whose key is there.
    results.csv             this run's grid cells, one row per (policy, viewpoint): the camera pose and the
                            appearance dimensions (headlight_intensity, light_intensity, light_azimuth_deg,
                            light_elevation_deg, n_distractors); results.json also has ``appearances``, each
                            episode's drawn appearance, where --appearance has ranges.
    table.md                success per |azimuth| bin [0,30], (30,60], ... (150,180] (pooled episodes, 95%
                            Wilson), one row group per setting of the other pose dimensions.
    success_vs_azimuth.png  one curve per policy (and other pose setting), shaded 95% Wilson intervals.
    success_vs_<dim>.png    the same against each other swept dimension (distance_m, fovy_deg, light_intensity,
                            n_distractors, ...).
    heatmap_azimuth_elevation.png  success per (azimuth, elevation) cell, one panel per policy.
    remounts.json           the remount chunks (resumable like results.json), with each episode's pose.
    remounts.csv / remounts.md     remount success per policy: rate, 95% Wilson interval, n.
    remount_episodes.csv    one row per remount episode: seed, success, camera pose, appearance dimensions.
    remount_success_vs_azimuth.png, remount_heatmap_azimuth_elevation.png  remount episodes by drawn pose.
    videos/<label>/<view>/  optional rollout videos (``--max-videos``).

Examples::

    lpaf-sweep --policy.path=outputs/train/lpaf/checkpoints/last/pretrained_model \\
        --policy.path=outputs/train/act/checkpoints/last/pretrained_model --labels=lpaf,act \\
        --env.type=pusht3d --n-episodes=50 --output-dir=outputs/sweep/pusht3d
    # the full circle at two elevations (success-vs-azimuth curves and an azimuth x elevation heatmap)
    lpaf-sweep ... --azimuths=-180:150:30 --elevations=40,65
    # a roll sweep at the reference view
    lpaf-sweep ... --azimuths=0 --rolls=-20:20:10
    # 200 random remounts, the same 200 camera poses for every policy
    lpaf-sweep ... --remount.n=200 --remount.azimuth=-90,90 --remount.elevation=35,75 \\
        --remount.distance=0.8,1.05 --remount.fovy=35,60 --remount.target_offset=0.05 --remount.roll=10
    # the appearance: 2 azimuths x 4 light intensities x 3 distractor counts = 24 cells
    lpaf-sweep ... --azimuths=0,45 --light-intensities=0.4,0.7,1,1.5 --distractor-counts=0,2,4
    # appearance with remounts: each episode a random camera pose and a random appearance, the same for every policy
    lpaf-sweep ... --remount.n=200 --remount.azimuth=-90,90 \\
        --appearance light_intensity=0.3..1.2,light_azimuth_deg=-90..90,light_elevation_deg=40..90,n_distractors=0..3
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from lerobot_lpaf.envs.configs import TASKS
from lerobot_lpaf.tools.common.appearance import (
    add_appearance_option,
    describe_appearance,
    episode_appearances,
    parse_appearance_option,
    with_appearance,
)
from lerobot_lpaf.tools.common.cli import ChoicesHelpFormatter, choices_block
from lerobot_lpaf.tools.evaluate.grid import (
    APPEARANCE_DIMS,
    DEFAULT_AZIMUTHS,
    GRID_DIMENSIONS,
    Viewpoint,
    appearance_of,
    make_grid,
    parse_dimension_values,
    parse_float_list,
    pose_of,
    viewpoint_of,
    with_viewpoint,
)
from lerobot_lpaf.tools.evaluate.plots import (
    HEATMAP_PNG,
    PLOT_PNG,
    plot_dimension,
    plot_heatmap,
    plot_success,
)
from lerobot_lpaf.tools.evaluate.remount import (
    DEFAULT_CHUNK,
    REMOUNT_OPTIONS,
    TARGET_OFFSET_HELP,
    RemountSpec,
    parse_remount,
    remount_env_config,
    remount_poses,
)
from lerobot_lpaf.tools.evaluate.report import (
    AZIMUTH_BINS,
    CSV_COLUMNS,
    REMOUNTS_CSV,
    RESULTS_CSV,
    TABLE_MD,
    azimuth_bin,
    bin_table,
    markdown_table,
    remount_table,
    write_csv,
    write_remount_reports,
    write_reports,
)
from lerobot_lpaf.tools.evaluate.rollout import (
    LoadedPolicy,
    derive_label,
    evaluate_cell,
    evaluate_oracle_remounts,
    load_policy_config,
    load_policy_for_env,
    make_base_env_config,
    make_labels,
    policy_identity,
    scene_warnings,
    set_oracle,
    split_paths,
)
from lerobot_lpaf.tools.evaluate.store import (
    REMOUNTS_FORMAT,
    REMOUNTS_JSON,
    RESULTS_FORMAT,
    RESULTS_JSON,
    ResultStore,
    cell_key,
    env_settings,
    make_entry,
    make_remount_entry,
    remount_key,
)

# The CLI's building blocks live in the modules beside this one; their names stay importable from here.
__all__ = [
    "AZIMUTH_BINS",
    "CSV_COLUMNS",
    "DEFAULT_AZIMUTHS",
    "HEATMAP_PNG",
    "PLOT_PNG",
    "REMOUNTS_CSV",
    "REMOUNTS_FORMAT",
    "REMOUNTS_JSON",
    "RESULTS_CSV",
    "RESULTS_FORMAT",
    "RESULTS_JSON",
    "TABLE_MD",
    "LoadedPolicy",
    "RemountSpec",
    "ResultStore",
    "Viewpoint",
    "azimuth_bin",
    "bin_table",
    "build_parser",
    "cell_key",
    "derive_label",
    "env_settings",
    "evaluate_cell",
    "load_policy_config",
    "load_policy_for_env",
    "main",
    "make_base_env_config",
    "make_entry",
    "make_grid",
    "make_labels",
    "markdown_table",
    "parse_float_list",
    "plot_dimension",
    "plot_heatmap",
    "plot_success",
    "policy_identity",
    "remount_key",
    "remount_poses",
    "remount_table",
    "run_sweep",
    "scene_warnings",
    "split_paths",
    "viewpoint_of",
    "with_viewpoint",
    "write_csv",
    "write_reports",
]

logger = logging.getLogger("lpaf-sweep")


def _dest(dim: str) -> str:
    return "grid_" + dim


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpaf-sweep",
        description=(
            "Evaluate one or several policies over global-camera moves with lerobot-eval's rollout code: a "
            "grid of viewpoints over any pose dimension (every combination of the values given) and/or random "
            "remounts (--remount.*). Writes results.json / results.csv, a markdown table by |azimuth| bin, "
            "success plots and an azimuth x elevation heatmap; remounts.json / remounts.csv / remounts.md for "
            "the remounts. Resumable: re-running skips cells already stored. Env settings other than the moved "
            "camera are passed as --env.<field>=<value> (as in lerobot-eval), e.g. --env.camera_drift.azimuth="
            "0.3 to evaluate with a drifting camera."
        ),
        epilog=choices_block(
            "lerobot_lpaf's tasks (--env.type; their env configs have the camera fields the grid and the "
            "remounts move):",
            TASKS,
        ),
        formatter_class=ChoicesHelpFormatter,
    )
    p.add_argument(
        "--policy.path",
        dest="policy_paths",
        action="append",
        required=True,
        metavar="PATH",
        help="policy to evaluate: a local pretrained_model directory or a Hub id (from the local HF cache). "
        "Repeat the option or give a comma list to compare several policies.",
    )
    p.add_argument(
        "--labels",
        default=None,
        help="comma list of policy names for tables and the plot, one per policy "
        "(default: derived from the path, e.g. run_name@step).",
    )
    p.add_argument(
        "--oracle-labels",
        default="",
        help="comma list of --labels whose (rectify) policy rectifies with the exact table-plane homography of "
        "each viewpoint's camera pose instead of its prediction: the oracle, an upper bound given the "
        "calibration; in remounts each episode's own pose (a batch's rows rectified apart).",
    )
    p.add_argument(
        "--env.type",
        dest="env_type",
        required=True,
        help=f"LeRobot env type: one of lerobot_lpaf's tasks {', '.join(TASKS)} (each listed at the end with "
        "what it is) or another registered LeRobot env type.",
    )
    add_appearance_option(
        p,
        "Every episode of the sweep, grid cells and remounts alike, has it (ranges: each episode its own draw, "
        "the same for every policy); it is part of each result's env settings, so cells stored with another "
        "appearance are not reused. The same as --env.appearance.*, --env.appearance_ranges.* and "
        "--env.light_drift.* (give one or the other).",
    )
    grid = p.add_argument_group(
        "viewpoint grid",
        "Each option is a comma list (-90,-45,0) or start:stop:step (stop included); the grid is every "
        "combination, of the camera's pose and of the appearance dimensions (--azimuths=0,45 "
        "--light-intensities=0.5,1 is 4 cells); give values that start with '-' as --option=VALUE. Without any "
        "grid option the grid is --azimuths' default, unless --remount.n is given: then only the remounts are "
        "evaluated.",
    )
    for dim, spec in GRID_DIMENSIONS.items():
        grid.add_argument(spec.option, dest=_dest(dim), default=None, metavar="LIST", help=spec.help)
    p.add_argument(
        "--n-episodes",
        type=int,
        default=50,
        help="episodes per (policy, viewpoint). Episode i uses seed+i at every viewpoint and for every policy.",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=1000,
        help="seed of the first episode, as lerobot-eval's --seed (grid cells and remounts alike).",
    )
    remount = p.add_argument_group(
        "random remounts",
        "N episodes, episode i (seed --seed + i) with the global camera at a pose drawn from the ranges below "
        "by the env itself from the episode seed (its camera_*_range fields): the same N poses for every "
        "policy. A parameter without a range keeps the env config's value. Result: success rate with its 95% "
        "Wilson interval and n per policy.",
    )
    remount.add_argument(
        "--remount.n",
        dest="remount_n",
        type=int,
        default=0,
        metavar="N",
        help="number of remount episodes per policy (0: none).",
    )
    for name, spec in REMOUNT_OPTIONS.items():
        metavar = "LO,HI|R" if spec.symmetric else "LO,HI"
        remount.add_argument(
            f"--remount.{name}", dest=f"remount_{name}", default=None, metavar=metavar, help=spec.help
        )
    remount.add_argument(
        "--remount.target_offset",
        dest="remount_target_offset",
        default=None,
        metavar="R",
        help=TARGET_OFFSET_HELP,
    )
    remount.add_argument(
        "--remount.chunk",
        dest="remount_chunk",
        type=int,
        default=DEFAULT_CHUNK,
        metavar="N",
        help="remount episodes per stored cell: a killed sweep loses at most the chunk it was evaluating; "
        "raising --remount.n later reuses the chunks already evaluated.",
    )
    p.add_argument(
        "--eval.batch_size",
        dest="batch_size",
        type=int,
        default=1,
        help="number of envs stepped together in a gymnasium vector env (as lerobot-eval's --eval.batch_size).",
    )
    p.add_argument(
        "--eval.use_async_envs",
        dest="use_async_envs",
        action="store_true",
        help="step the vector env's workers in subprocesses (AsyncVectorEnv) instead of in-process.",
    )
    p.add_argument(
        "--policy.device",
        dest="device",
        default=None,
        help="torch device of the policies (cpu, cuda, cuda:1...); default: the checkpoint's, falling back to "
        "what is available.",
    )
    p.add_argument(
        "--rename_map",
        default="{}",
        help="JSON dict renaming env observation keys to the policy's, e.g. '{\"observation.images.global\": "
        "\"observation.images.top\"}' (as lerobot-eval's --rename_map).",
    )
    p.add_argument("--output-dir", required=True, type=Path, help="where results, table, plot and videos go.")
    p.add_argument(
        "--max-videos",
        type=int,
        default=0,
        help="rollout videos saved per (policy, viewpoint) and per remount chunk under <output-dir>/videos "
        "(0: none).",
    )
    p.add_argument(
        "--force", action="store_true", help="re-evaluate cells already in results.json / remounts.json."
    )
    p.add_argument(
        "--rollout-progress",
        action="store_true",
        help="also show lerobot-eval's per-rollout progress bars (hidden by default under the sweep's bar).",
    )
    return p


def _parse(argv: Sequence[str] | None) -> tuple[argparse.Namespace, argparse.ArgumentParser, list[str]]:
    parser = build_parser()
    args, rest = parser.parse_known_args(argv)
    bad = [r for r in rest if not r.startswith("--env.")]
    if bad:
        parser.error(f"unrecognized arguments: {' '.join(bad)} (env settings are --env.<field>=<value>)")
    for name, value, low in (("--n-episodes", args.n_episodes, 1), ("--eval.batch_size", args.batch_size, 1)):
        if value < low:
            parser.error(f"{name}: expected an integer >= {low}, found {value}")
    if args.max_videos < 0:
        parser.error(f"--max-videos: expected an integer >= 0, found {args.max_videos}")
    return args, parser, rest


def grid_values(args: argparse.Namespace, remount: RemountSpec | None) -> dict[str, list[float]] | None:
    """The values of each grid dimension the options ask for; None when no grid is to be evaluated (only
    --remount.* given)."""
    given = {dim: getattr(args, _dest(dim)) for dim in GRID_DIMENSIONS}
    given = {dim: text for dim, text in given.items() if text is not None}
    if not given and remount is not None:
        return None
    values = {dim: parse_dimension_values(dim, text) for dim, text in given.items()}
    values.setdefault("azimuth_deg", list(DEFAULT_AZIMUTHS))
    return values


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.@+-]", "_", text)


def run_sweep(
    argv: Sequence[str] | None = None,
    progress: Callable[[Iterable], Iterable] | None = None,
) -> list[dict]:
    """Run the sweep described by ``argv`` (the CLI's arguments); returns this run's grid entries, then its
    remount entries (those have ``"kind": "remount"``)."""
    args, parser, env_overrides = _parse(argv)

    from lerobot.utils.import_utils import register_third_party_plugins

    import lerobot_lpaf  # noqa: F401  (registers the lpaf policy and the pusht3d / buttons3d envs)

    register_third_party_plugins()
    try:
        paths = split_paths(args.policy_paths)
        labels = make_labels(paths, args.labels)
        oracles = {x.strip() for x in args.oracle_labels.split(",") if x.strip()}
        if oracles - set(labels):
            raise ValueError(
                f"--oracle-labels: {sorted(oracles - set(labels))} are not among --labels {labels}"
            )
        appearance = parse_appearance_option(args.appearance)
        remount = parse_remount(args, look_drawn=appearance.ranges.any or appearance.drift.active)
        values = grid_values(args, remount)
        rename_map = json.loads(args.rename_map)
        if not isinstance(rename_map, dict):
            raise ValueError(f"--rename_map: expected a JSON object, found {args.rename_map!r}")
        base_env = with_appearance(make_base_env_config(args.env_type, env_overrides), appearance)
        viewpoints = make_grid(values) if values is not None else []
        env_cfgs = {vp: with_viewpoint(base_env, vp) for vp in viewpoints}
        remount_env = remount_env_config(base_env, remount) if remount is not None else None
        policy_cfgs = [load_policy_config(p, args.device) for p in paths]
    except (ValueError, json.JSONDecodeError) as err:
        parser.error(str(err))
    scene_warnings(labels, policy_cfgs, base_env)

    from tqdm import tqdm

    output_dir: Path = args.output_dir
    if output_dir.exists() and not output_dir.is_dir():
        parser.error(f"--output-dir: expected a directory, found a file at {output_dir}")
    output_dir.mkdir(parents=True, exist_ok=True)
    store = ResultStore(output_dir / RESULTS_JSON) if viewpoints else None
    remount_store = ResultStore(output_dir / REMOUNTS_JSON, REMOUNTS_FORMAT) if remount is not None else None
    camera_dims = set(values or {}) - set(APPEARANCE_DIMS)
    what = "azimuth" if camera_dims <= {"azimuth_deg", "elevation_deg"} else "pose"
    if set(values or {}) & set(APPEARANCE_DIMS):
        what += " and scene appearance"
    title = f"{args.env_type}: success vs global-camera {what} ({args.n_episodes} episodes per viewpoint)"
    looks = "" if appearance.is_default else f"; appearance {describe_appearance(appearance)}"
    title += looks
    remount_title = ""
    if remount is not None:
        remount_title = (
            f"{args.env_type}: success over {remount.n} random remounts ({remount.describe()}{looks})"
        )

    run_entries: list[dict] = []
    remount_entries: list[dict] = []
    chunks = remount.chunks(args.seed) if remount is not None else []
    cells: list[tuple[int, Any]] = []
    for i in range(len(paths)):
        cells += [(i, vp) for vp in viewpoints] + [(i, chunk) for chunk in chunks]
    bar = tqdm(total=len(cells), desc="lpaf-sweep (policy, cell)", unit="cell", dynamic_ncols=True)
    n_done = n_skipped = 0
    loaded: LoadedPolicy | None = None
    for i, cell in cells:
        is_remount = not isinstance(cell, Viewpoint)
        if is_remount:
            start_seed, n = cell
            env_cfg, name, active_store = remount_env, f"remount_{start_seed}", remount_store
        else:
            env_cfg, name, active_store = env_cfgs[cell], cell.name, store
        env = env_settings(env_cfg)
        identity = policy_identity(paths[i]) if loaded is None or loaded.path != paths[i] else loaded.identity
        if labels[i] in oracles:
            pose = "each episode's camera pose" if is_remount else "the cell's camera pose"
            identity = {**identity, "oracle": f"table-plane homography of {pose}"}
        if is_remount:
            key = remount_key(identity, env, start_seed, n)
        else:
            key = cell_key(identity, env, cell, args.n_episodes, args.seed)
        existing = active_store.get(key)
        bar.set_postfix_str(f"{labels[i]} {name}")
        if existing is not None and not args.force:
            (remount_entries if is_remount else run_entries).append({**existing, "label": labels[i]})
            n_skipped += 1
            bar.update(1)
            continue
        if loaded is None or loaded.path != paths[i]:
            loaded = None  # free the previous policy first
            loaded = load_policy_for_env(paths[i], labels[i], policy_cfgs[i], base_env, rename_map)
        if labels[i] in oracles and not is_remount:
            set_oracle(loaded, base_env, env_cfg)
        elif getattr(getattr(loaded.policy, "fusion", None), "fixed_corners", None) is not None:
            set_oracle(loaded, base_env, None)  # the same checkpoint under a label without the oracle
        videos_dir = output_dir / "videos" / _slug(labels[i]) / name
        t0 = time.perf_counter()
        rollouts = (args.batch_size, args.use_async_envs, args.max_videos, videos_dir, args.rollout_progress)
        if labels[i] in oracles and is_remount:  # a camera per episode: each batch row its own homography
            poses = remount_poses(env_cfg, start_seed, n)
            info = evaluate_oracle_remounts(loaded, base_env, env_cfg, poses, start_seed, *rollouts)
        else:
            seed = start_seed if is_remount else args.seed
            info = evaluate_cell(loaded, env_cfg, n if is_remount else args.n_episodes, seed, *rollouts)
        common = dict(
            key=key,
            label=labels[i],
            policy_id=identity,
            policy_type=loaded.policy.config.type,
            env=env,
            per_episode=info["per_episode"],
            eval_s=time.perf_counter() - t0,
            video_paths=info.get("video_paths", []),
        )
        if is_remount:
            entry = make_remount_entry(
                **common,
                ranges=remount.ranges(),
                start_seed=start_seed,
                poses=remount_poses(env_cfg, start_seed, n),
                appearances=episode_appearances(env_cfg, range(start_seed, start_seed + n)),
            )
            remount_store.put(entry)
            remount_entries.append(entry)
            write_remount_reports(remount_entries, output_dir, remount_title, remount.ranges())
        else:
            entry = make_entry(
                **common,
                vp=cell,
                effective_elevation=viewpoint_of(env_cfg)[1],
                seed=args.seed,
                pose=pose_of(env_cfg),
                appearance=appearance_of(env_cfg),
                appearances=episode_appearances(env_cfg, range(args.seed, args.seed + args.n_episodes)),
            )
            store.put(entry)
            run_entries.append(entry)
            write_reports(run_entries, output_dir, title)
        n_done += 1
        bar.update(1)
        bar.set_postfix_str(f"{labels[i]} {name} success {entry['n_success']}/{entry['n_episodes']}")
    bar.close()
    written: list[str] = []
    if viewpoints:
        written += write_reports(run_entries, output_dir, title)
        print(markdown_table(run_entries, title))
    if remount is not None:
        written += write_remount_reports(remount_entries, output_dir, remount_title, remount.ranges())
        print(remount_table(remount_entries, remount_title))
    stores = " and ".join(str(s.path) for s in (store, remount_store) if s is not None)
    print(
        f"lpaf-sweep: {n_done} cells evaluated, {n_skipped} already in {stores}; "
        f"wrote {', '.join(written)} in {output_dir}"
    )
    return run_entries + remount_entries


def main(argv: Sequence[str] | None = None) -> None:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        run_sweep(argv)
    except KeyboardInterrupt:
        print(
            "lpaf-sweep: interrupted; finished cells are saved, re-run the same command to resume.",
            file=sys.stderr,
        )
        sys.exit(130)


if __name__ == "__main__":
    main()

"""``lpaf-sweep``: success rate of one or several policies over a grid of global-camera viewpoints.

Every (policy, viewpoint) cell is evaluated with lerobot-eval's own code path: the env is built by
``lerobot.envs.factory.make_env`` from the env config with the global camera moved, the policy by
``lerobot.policies.make_policy`` and its *saved* processors by ``make_pre_post_processors`` with the same
device / rename overrides lerobot-eval passes, env processors by ``make_env_pre_post_processors``, and the
rollouts by ``lerobot.scripts.lerobot_eval.eval_policy`` with ``start_seed=seed``, so episode ``i`` of every
viewpoint and every policy starts from the same initial state (seed ``seed + i``).

Outputs in ``--output-dir``:
    results.json            every evaluated cell (also cells of earlier runs with other settings), rewritten
                            atomically after each cell; a re-run skips cells whose key is already there.
    results.csv             this run's cells, one row per (policy, viewpoint).
    table.md                success per |azimuth| bin [0,30], (30,60], (60,90] (pooled episodes, 95% Wilson).
    success_vs_azimuth.png  one curve per policy, shaded 95% Wilson intervals.
    videos/<label>/<view>/  optional rollout videos (``--max-videos``).

Example::

    lpaf-sweep --policy.path=outputs/train/lpaf/checkpoints/last/pretrained_model \\
        --policy.path=outputs/train/act/checkpoints/last/pretrained_model --labels=lpaf,act \\
        --env.type=pusht3d --n-episodes=50 --output-dir=outputs/sweep/pusht3d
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

from lerobot_lpaf.tools.cli import HelpFormatter
from lerobot_lpaf.tools.evaluation import (
    LoadedPolicy,
    derive_label,
    evaluate_cell,
    load_policy,
    load_policy_config,
    make_base_env_config,
    make_labels,
    policy_identity,
    split_paths,
)
from lerobot_lpaf.tools.sweep_grid import (
    DEFAULT_AZIMUTHS,
    Viewpoint,
    parse_float_list,
    viewpoint_of,
    with_viewpoint,
)
from lerobot_lpaf.tools.sweep_plots import PLOT_PNG, plot_success
from lerobot_lpaf.tools.sweep_report import (
    AZIMUTH_BINS,
    CSV_COLUMNS,
    RESULTS_CSV,
    TABLE_MD,
    azimuth_bin,
    bin_table,
    markdown_table,
    write_csv,
    write_reports,
)
from lerobot_lpaf.tools.sweep_store import (
    RESULTS_FORMAT,
    RESULTS_JSON,
    ResultStore,
    cell_key,
    env_settings,
    make_entry,
)

# The CLI's building blocks live in the modules beside this one; their names stay importable from here.
__all__ = [
    "AZIMUTH_BINS",
    "CSV_COLUMNS",
    "DEFAULT_AZIMUTHS",
    "PLOT_PNG",
    "RESULTS_CSV",
    "RESULTS_FORMAT",
    "RESULTS_JSON",
    "TABLE_MD",
    "LoadedPolicy",
    "ResultStore",
    "Viewpoint",
    "azimuth_bin",
    "bin_table",
    "build_parser",
    "cell_key",
    "derive_label",
    "env_settings",
    "evaluate_cell",
    "load_policy",
    "load_policy_config",
    "main",
    "make_base_env_config",
    "make_entry",
    "make_labels",
    "markdown_table",
    "parse_float_list",
    "plot_success",
    "policy_identity",
    "run_sweep",
    "split_paths",
    "viewpoint_of",
    "with_viewpoint",
    "write_csv",
    "write_reports",
]

logger = logging.getLogger("lpaf-sweep")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpaf-sweep",
        description=(
            "Evaluate one or several policies over a grid of global-camera viewpoints with lerobot-eval's "
            "rollout code, and write results.json / results.csv, a markdown table by |azimuth| bin and a "
            "success-vs-azimuth plot. Resumable: re-running skips cells already in results.json. "
            "Env settings other than the viewpoint are passed as --env.<field>=<value> (as in lerobot-eval)."
        ),
        formatter_class=HelpFormatter,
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
        "--env.type", dest="env_type", required=True, help="LeRobot env type, e.g. pusht3d or buttons3d."
    )
    p.add_argument(
        "--azimuths",
        default="-90:90:10",
        help="global-camera azimuths in degrees: comma list (-90,-45,0,45,90) or start:stop:step (stop included).",
    )
    p.add_argument(
        "--elevations",
        default=None,
        help="global-camera elevations in degrees (comma list or start:stop:step); default: the env config's.",
    )
    p.add_argument(
        "--n-episodes",
        type=int,
        default=50,
        help="episodes per (policy, viewpoint). Episode i uses seed+i at every viewpoint and for every policy.",
    )
    p.add_argument(
        "--seed", type=int, default=1000, help="seed of the first episode, as lerobot-eval's --seed."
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
        help="rollout videos saved per (policy, viewpoint) under <output-dir>/videos (0: none).",
    )
    p.add_argument("--force", action="store_true", help="re-evaluate cells already in results.json.")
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


def run_sweep(
    argv: Sequence[str] | None = None,
    progress: Callable[[Iterable], Iterable] | None = None,
) -> list[dict]:
    """Run the sweep described by ``argv`` (the CLI's arguments); returns this run's entries."""
    args, parser, env_overrides = _parse(argv)

    from lerobot.utils.import_utils import register_third_party_plugins

    import lerobot_lpaf  # noqa: F401  (registers the lpaf policy and the pusht3d / buttons3d envs)

    register_third_party_plugins()
    try:
        paths = split_paths(args.policy_paths)
        labels = make_labels(paths, args.labels)
        azimuths = parse_float_list(args.azimuths, "--azimuths")
        elevations = parse_float_list(args.elevations, "--elevations") if args.elevations else [None]
        rename_map = json.loads(args.rename_map)
        if not isinstance(rename_map, dict):
            raise ValueError(f"--rename_map: expected a JSON object, found {args.rename_map!r}")
        base_env = make_base_env_config(args.env_type, env_overrides)
        viewpoints = [Viewpoint(a, e) for e in elevations for a in azimuths]
        env_cfgs = {vp: with_viewpoint(base_env, vp) for vp in viewpoints}
        policy_cfgs = [load_policy_config(p, args.device) for p in paths]
    except (ValueError, json.JSONDecodeError) as err:
        parser.error(str(err))

    from tqdm import tqdm

    output_dir: Path = args.output_dir
    if output_dir.exists() and not output_dir.is_dir():
        parser.error(f"--output-dir: expected a directory, found a file at {output_dir}")
    output_dir.mkdir(parents=True, exist_ok=True)
    store = ResultStore(output_dir / RESULTS_JSON)
    title = f"{args.env_type}: success vs global-camera azimuth ({args.n_episodes} episodes per viewpoint)"

    run_entries: list[dict] = []
    cells = [(i, vp) for i in range(len(paths)) for vp in viewpoints]
    bar = tqdm(total=len(cells), desc="lpaf-sweep (policy, viewpoint)", unit="cell", dynamic_ncols=True)
    n_done = n_skipped = 0
    loaded: LoadedPolicy | None = None
    for i, vp in cells:
        env_cfg = env_cfgs[vp]
        env = env_settings(env_cfg)
        identity = policy_identity(paths[i]) if loaded is None or loaded.path != paths[i] else loaded.identity
        key = cell_key(identity, env, vp, args.n_episodes, args.seed)
        existing = store.get(key)
        bar.set_postfix_str(f"{labels[i]} {vp.name}")
        if existing is not None and not args.force:
            existing = {**existing, "label": labels[i]}
            run_entries.append(existing)
            n_skipped += 1
            bar.update(1)
            continue
        if loaded is None or loaded.path != paths[i]:
            loaded = None  # free the previous policy first
            loaded = load_policy(paths[i], labels[i], policy_cfgs[i], base_env, rename_map)
        videos_dir = output_dir / "videos" / re.sub(r"[^A-Za-z0-9_.@+-]", "_", labels[i]) / vp.name
        t0 = time.perf_counter()
        info = evaluate_cell(
            loaded,
            env_cfg,
            args.n_episodes,
            args.seed,
            args.batch_size,
            args.use_async_envs,
            args.max_videos,
            videos_dir,
            args.rollout_progress,
        )
        entry = make_entry(
            key=key,
            label=labels[i],
            policy_id=identity,
            policy_type=loaded.policy.config.type,
            env=env,
            vp=vp,
            effective_elevation=viewpoint_of(env_cfg)[1],
            seed=args.seed,
            per_episode=info["per_episode"],
            eval_s=time.perf_counter() - t0,
            video_paths=info.get("video_paths", []),
        )
        store.put(entry)
        run_entries.append(entry)
        n_done += 1
        write_reports(run_entries, output_dir, title)
        bar.update(1)
        bar.set_postfix_str(f"{labels[i]} {vp.name} success {entry['n_success']}/{entry['n_episodes']}")
    bar.close()
    write_reports(run_entries, output_dir, title)
    print(markdown_table(run_entries, title))
    print(
        f"lpaf-sweep: {n_done} cells evaluated, {n_skipped} already in {output_dir / RESULTS_JSON}; "
        f"wrote {RESULTS_CSV}, {TABLE_MD}, {PLOT_PNG} in {output_dir}"
    )
    return run_entries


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

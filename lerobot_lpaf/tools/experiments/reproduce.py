"""``lpaf-reproduce``: the whole moved-camera experiment in one idempotent, resumable command.

    lpaf-reproduce --task buttons3d --budget small --output-dir runs/buttons3d_landmark_small
    lpaf-reproduce --task buttons3d --budget small --no-landmark   # the 4-fold-symmetric table instead

The scene is the one with the landmark behind the far wall (``--landmark``, the default: the headline results);
``--no-landmark`` records and evaluates the 4-fold-symmetric table. The default output folder names the scene
(``runs/<task>_landmark_<budget>`` or ``runs/<task>_<budget>``), and ``summary.json`` records it (``landmark``).

The parts (``--parts``) run in order, each skipped when its outputs already exist (re-running after an
interruption continues where it stopped; a training run that was cut off resumes from its last checkpoint with
``lerobot-train --resume``). The parts, the policies (``--policies``), the controls, the ablations
(``--ablations``) and the ``--base`` plans are listed at the end of this help, each with what it is.

Stage 1 of the fusion policies is the reference run's checkpoint at step S1, so that stage 1 + 2 + 3 = S steps
for every fusion policy and the reference run has S steps too. A rectify chain's stage 2 adds, before its
fusion steps, twice as many steps that train its corner regressor alone (no encoder pass, nothing the other
policies have).

Several training seeds of one experiment (combined by ``lpaf-combine``) can share the recorded data and the
evaluation layouts, so that only the training seed differs:

    lpaf-reproduce --budget full --landmark --seed 0 --eval-seed 900000 --output-dir runs/x_seed0
    lpaf-reproduce --budget full --landmark --seed 1 --eval-seed 900000 --data-from runs/x_seed0 \
        --output-dir runs/x_seed1

``--data-from`` trains and probes on the finished datasets of another output folder (read-only, recorded with
that folder's seed) instead of recording; ``--eval-seed`` gives every seed the same evaluation episodes.
"""

# This module is the CLI (parse_args + main). The plan lives in .plan, the parts that carry it out in .parts,
# the report in .report, --publish in .publish and --ship in .ship.

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

from lerobot_lpaf.tools.common.cli import add_scene_flags, choices_block
from lerobot_lpaf.tools.evaluate.grid import has_appearance_axis
from lerobot_lpaf.tools.experiments.parts import (
    PARTS,
    SHARED_DATA,
    STALE_CHOICES,
    EvalScene,
    Timer,
    check_recorded_scene,
    heatmaps,
    moves,
    offline,
    policy_paths,
    record,
    shared_data,
    sweep,
    train,
)
from lerobot_lpaf.tools.experiments.plan import (
    ABLATIONS,
    ADAPTER_BASES,
    APPEARANCE_MOVES,
    BUDGET_ABOUT,
    BUDGETS,
    MOVE_SETS,
    NO_INSTRUCTION_BASES,
    Budget,
    Run,
    budget_for,
    describe_adapter_policies,
    describe_policies,
    plan_adapter_runs,
    plan_runs,
    reproduce_tasks,
    run_chain,
    select_policies,
    stage_lr,
    task_recipe,
)
from lerobot_lpaf.tools.experiments.publish import publish
from lerobot_lpaf.tools.experiments.report import (
    report,
)


def _listed(entries: dict[str, str]) -> str:
    """``name: what it is; ...`` of a registry, for an option's help."""
    return "; ".join(f"{name}: {about}" for name, about in entries.items())


def choices_epilog() -> str:
    """The end of ``--help``: every part, policy, control, oracle, ablation and ``--base`` plan the command
    accepts, each with what it is, from the registries the command uses (:data:`.parts.PARTS`, the plan of
    :func:`.plan.plan_runs` / :func:`.plan.plan_adapter_runs`, :data:`.plan.ABLATIONS`, :data:`.plan.ADAPTER_BASES`)."""
    main = describe_policies()
    every = describe_policies(True)

    def of_kind(policies: dict, kind: str) -> dict[str, str]:
        return {label: info.about for label, info in policies.items() if info.kind == kind}

    def added_by(ablation: str) -> list[str]:
        return [label for label in describe_policies({ablation}) if label not in main]

    ablations = {name: f"{about}; adds {', '.join(added_by(name))}" for name, about in ABLATIONS.items()}
    blocks = [
        choices_block("Parts (--parts, in the order they run; default: all):", PARTS),
        choices_block(
            "Policies (--policies; default: all; the main comparison):", of_kind(main, "comparison")
        ),
        choices_block(
            "Controls (also --policies; the same stage-1 checkpoint as the fusion policies, the same remaining "
            "steps):",
            of_kind(main, "control"),
        ),
        choices_block(
            "Oracles (also --policies; evaluated in closed loop, not offline):", of_kind(main, "oracle")
        ),
        choices_block("Ablations (--ablations: all, or a comma list):", ablations),
        choices_block(
            "Policies the ablations add (--policies with --ablations):", of_kind(every, "ablation")
        ),
        choices_block(
            "--base plans (--base NAME: the comparison with and without lpaf_adapter):", ADAPTER_BASES
        ),
    ]
    for base in ADAPTER_BASES:
        policies = {label: info.about for label, info in describe_adapter_policies(base).items()}
        blocks.append(choices_block(f"Policies of --base {base} (--policies with --base {base}):", policies))
    return "\n\n".join(blocks)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="lpaf-reproduce",
        description=__doc__,
        epilog=choices_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    tasks = reproduce_tasks()
    p.add_argument(
        "--task",
        default="buttons3d",
        choices=tasks,
        help=f"simulation (default buttons3d): {_listed(tasks)}",
    )
    p.add_argument(
        "--budget",
        default="small",
        choices=BUDGETS,
        help=_listed(BUDGET_ABOUT),
    )
    p.add_argument(
        "--output-dir",
        default=None,
        help="everything goes here (default runs/<task>_landmark_<budget>, or runs/<task>_<budget> with "
        "--no-landmark: the folder name says the scene)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="training seed S; also the recording's (training data S, probe S+100000; not with --data-from) "
        "and, without --eval-seed, the evaluation episodes' (from S+200000)",
    )
    p.add_argument(
        "--data-from",
        default=None,
        metavar="DIR",
        help="train and probe on the finished recorded datasets (data/train, data/probe) of another "
        "lpaf-reproduce output folder instead of recording them: read-only, recorded with DIR's seed, refused "
        "when unfinished or recorded with other settings (task, episodes, landmark, auxiliary azimuths); e.g. "
        "training seeds 1 and 2 on seed 0's data",
    )
    p.add_argument(
        "--eval-seed",
        type=int,
        default=None,
        metavar="E",
        help="first episode seed of the evaluation parts: episode i of the sweep runs with seed E+i (at "
        "every azimuth), of remount E+100000+i, of small_moves E+200000+i; pass the same E to every training "
        "seed to evaluate them all on the same layouts. Default: --seed + 200000 (each training seed its own "
        "layouts). A finished evaluation part with another E is stale (see --stale)",
    )
    p.add_argument(
        "--ablations",
        nargs="?",
        const=",".join(ABLATIONS),
        default="",
        help=f"also train and evaluate the paper's ablations: all of them, or a comma list of "
        f"{','.join(ABLATIONS)} (each listed at the end with what it changes and the policies it adds)",
    )
    add_scene_flags(
        p,
        landmark_help="record and evaluate with the scene's landmark behind the far wall (--env.landmark=true), which "
        "makes the global camera's azimuth visible in its image: the default, the headline results' scene "
        "(the flag is kept for older commands)",
        no_landmark_help="record and evaluate on the 4-fold-symmetric table without the landmark (--env.landmark=false), "
        "which looks the same from azimuths 90 degrees apart: the symmetry study, and the default before the "
        "landmark became it",
    )
    p.set_defaults(
        landmark=None
    )  # resolved per task below: the landmark for the table tasks, none for MetaWorld
    p.add_argument(
        "--base",
        default=None,
        choices=ADAPTER_BASES,
        help="instead of the lpaf policies, compare a policy of LeRobot's own type (configs/<task>/<base>_"
        "reference.json, trained on the reference and wrist cameras) on the reference view "
        "(<base>_reference), wrapped in lpaf_adapter with the rectify fusion on its stage-1 checkpoint "
        "(<base>_lpaf_rect), and with multi-view mixing continued from that checkpoint for the same remaining "
        "steps (<base>_mixing_cont); no --ablations, no heatmap part. Default folder runs/<task>_<base>_... "
        "The bases and their policies are listed at the end.",
    )
    p.add_argument(
        "--target-color",
        default=None,
        help="buttons3d: the button named in every episode, recorded and evaluated (lpaf-record --target-color, "
        "--env.target_color): the task for a policy without an instruction input, which --base act needs",
    )
    p.add_argument(
        "--image-size",
        type=int,
        default=None,
        metavar="PX",
        help="side of every camera image in pixels, recorded (lpaf-record --image-size) and evaluated "
        "(--env.image_size); the training takes it from the data. Default: the task's recipe (pusht3d, "
        "metaworld_mv: 64), "
        "else the recorder's and the env's, 96. A folder recorded at another size is stale (see --stale), and "
        "--data-from needs the same size",
    )
    p.add_argument(
        "--steps",
        type=int,
        default=None,
        help="total gradient steps of every policy (default: the budget's); stage 1 (its share of the budget's "
        "step split) must be a multiple of the budget's checkpoint period (full: 300, small: 200; pusht3d's "
        "full: 2500), e.g. --steps 12000 on a GPU",
    )
    p.add_argument(
        "--batch-size",
        type=int,
        default=None,
        help="training batch size of every policy (default: the budget's; e.g. 32 for --base act on a CPU)",
    )
    p.add_argument(
        "--policies",
        default="",
        help="comma list: train and evaluate only these policies (and the runs they start from), e.g. "
        "reference,mixing,lpaf_mlp on a small machine; a later run without it adds the others (default: all; "
        "every policy is listed at the end)",
    )
    p.add_argument(
        "--device",
        default=None,
        help="torch device for training (cpu, cuda, mps...); default: LeRobot's choice (cuda, then mps, then cpu)",
    )
    p.add_argument(
        "--sweep-step",
        type=int,
        default=None,
        help="azimuth step of the sweep in degrees (default: the budget's)",
    )
    p.add_argument(
        "--sweep-episodes",
        type=int,
        default=None,
        help="episodes per azimuth and policy (default: the budget's)",
    )
    p.add_argument(
        "--move-episodes",
        type=int,
        default=None,
        help="episodes per policy of the remount and small_moves parts (default: 4 x the sweep's per azimuth)",
    )
    p.add_argument(
        "--stale",
        default="refuse",
        choices=STALE_CHOICES,
        help="a finished part (recording, training run, sweep) whose recorded settings or code differ from now: "
        + _listed(STALE_CHOICES),
    )
    p.add_argument(
        "--parts",
        default=",".join(PARTS),
        help=f"comma-separated subset of {','.join(PARTS)} (each listed at the end with what it does)",
    )
    p.add_argument(
        "--publish",
        default=None,
        help="after the report, copy result data and plots to this folder (e.g. examples/results/X)",
    )
    p.add_argument(
        "--ship",
        default=None,
        help="after the report, copy the final checkpoints of --ship-policies to this folder (e.g. "
        "examples/checkpoints/X), each with a model card (command, commits, measured success) and a regression "
        "sample (tests/test_shipped_checkpoints.py)",
    )
    p.add_argument(
        "--ship-policies",
        default="reference,mixing,lpaf_rect",
        help="comma list of the policies --ship copies: the headline's reference, mixing and best fusion",
    )
    p.add_argument(
        "--readme",
        default=None,
        help="with --publish: replace this README's <!-- RESULTS:<publish folder name>:START/END --> block by "
        "the report",
    )
    args = p.parse_args(argv)
    if args.image_size is None:
        args.image_size = task_recipe(args.task).image_size
    from lerobot_lpaf.tools.record.settings import env_config_fields

    if "landmark" in env_config_fields(args.task):
        args.landmark = True if args.landmark is None else args.landmark
    elif args.landmark is not None:
        p.error(
            f"--{'' if args.landmark else 'no-'}landmark: --task={args.task} has no landmark (its scene is "
            f"{args.task}'s own); leave the flag out for --task={args.task}"
        )
    return args


def default_output_dir(task: str, budget: str, landmark: bool, base: str | None = None) -> str:
    """``runs/<task>_landmark_<budget>`` on the scene with the landmark, ``runs/<task>_<budget>`` on the symmetric
    table (the names these runs had before the landmark became the default, so earlier runs resume);
    ``runs/<task>_<base>_...`` for the ``--base`` comparison."""
    return f"runs/{task}{f'_{base}' if base else ''}{'_landmark' if landmark else ''}_{budget}"


def budget_of(args: argparse.Namespace) -> Budget:
    """The ``--budget``, with the sweep's step and episodes from ``--sweep-step`` / ``--sweep-episodes``."""
    b = budget_for(args.task, args.budget)
    if args.sweep_step or args.sweep_episodes or args.batch_size or args.steps:
        b = replace(
            b,
            steps=args.steps or b.steps,
            sweep_step_deg=args.sweep_step or b.sweep_step_deg,
            sweep_episodes=args.sweep_episodes or b.sweep_episodes,
            batch_size=args.batch_size or b.batch_size,
        )
    return b


def planned_runs(args: argparse.Namespace, b: Budget) -> tuple[list[Run], dict[str, str]]:
    """The training runs and evaluated policies of ``--base`` (or ``--ablations``) and ``--policies``."""
    try:
        if args.base:
            if args.task == "buttons3d" and args.base in NO_INSTRUCTION_BASES and not args.target_color:
                raise ValueError(
                    f"{args.base} has no instruction input, and buttons3d names a random button each episode: "
                    "pass --target-color red (or green, blue, yellow) to name the same button in every episode"
                )
            if args.ablations:
                raise ValueError("--ablations are those of the lpaf policies, not of a --base comparison")
            runs, evaluate = plan_adapter_runs(b, args.base, stage_lr(args.task, f"{args.base}_reference"))
        else:
            runs, evaluate = plan_runs(
                b, {x for x in args.ablations.split(",") if x}, stage_lr(args.task, "stage1_action")
            )
        return select_policies(
            runs, evaluate, {x for x in args.policies.split(",") if x} if args.policies else None
        )
    except ValueError as err:
        raise SystemExit(f"lpaf-reproduce (--steps, --base, --ablations, --policies): {err}") from err


def data_roots(
    args: argparse.Namespace, parts: list[str], b: Budget, out: Path, timer: Timer
) -> tuple[Path, Path]:
    """The training and probe datasets: another folder's (``--data-from``, checked by :func:`shared_data`), or
    this folder's own, recorded when ``record`` is among ``parts``.

    Raises:
        SystemExit: no ``--data-from`` where a part that reads the data would run on a folder that an earlier
            run pointed at another folder's data (its policies were trained on that data).
    """
    if args.data_from is not None:
        if "record" in parts:
            print(f"record: using the recorded data of {args.data_from} (--data-from)", flush=True)
        return shared_data(
            Path(args.data_from),
            args.task,
            b,
            out,
            args.landmark,
            args.stale,
            args.target_color,
            args.image_size,
        )
    pointer = out / "data" / SHARED_DATA
    if pointer.exists() and {"record", "train", "offline", "heatmap"} & set(parts):
        raise SystemExit(
            f"{out} trains on the data of {json.loads(pointer.read_text())['from']} (an earlier run with "
            f"--data-from): pass --data-from again, or delete {pointer} to record and use this folder's own "
            "data"
        )
    if "record" in parts:
        return record(
            args.task,
            b,
            out,
            args.seed,
            timer,
            args.landmark,
            args.stale,
            args.target_color,
            args.image_size,
        )
    check_recorded_scene(out, args.landmark)
    return out / "data" / "train", out / "data" / "probe"


def run_parts(
    args: argparse.Namespace,
    parts: list[str],
    b: Budget,
    out: Path,
    timer: Timer,
    runs: list[Run],
    evaluate: dict[str, str],
) -> None:
    """The experiment's ``parts``, in the order of ``PARTS``."""
    data, probe = data_roots(args, parts, b, out, timer)
    if "train" in parts:
        train(args.task, b, runs, data, out, args.seed, timer, args.device, args.stale)
    paths = policy_paths(out, evaluate)
    if "offline" in parts:
        offline(paths, probe, out, timer)
    if "heatmap" in parts and args.base:
        print("heatmap: skipped (--base: the heatmaps read lpaf's own encoder tokens)", flush=True)
    elif "heatmap" in parts:
        heatmaps(b, paths, probe, out, timer)
    # the scene and the evaluation layouts, the same for the orbit and the camera moves
    scene = EvalScene(
        args.task, args.seed, args.landmark, args.stale, args.eval_seed, args.target_color, args.image_size
    )
    if "sweep" in parts:
        sweep(scene, b, paths, out, timer)
    for kind in MOVE_SETS:
        if kind in parts and kind in APPEARANCE_MOVES and not has_appearance_axis(args.task):
            print(f"{kind}: skipped ({args.task} has no appearance axis: --env.appearance)", flush=True)
        elif kind in parts:
            n = args.move_episodes or 4 * b.sweep_episodes
            moves(scene, kind, n, paths, out, timer)
    if "report" in parts:
        extra = "".join(
            f" --{flag} {value}"
            for flag, value in (
                ("sweep-step", args.sweep_step),
                ("sweep-episodes", args.sweep_episodes),
                ("move-episodes", args.move_episodes),
                ("base", args.base),
                ("target-color", args.target_color),
                ("batch-size", args.batch_size),
                ("steps", args.steps),
                ("image-size", args.image_size),
            )
            if value
        ) + "".join(
            f" --{flag} {value}"
            for flag, value in (("eval-seed", args.eval_seed), ("data-from", args.data_from))
            if value is not None
        )
        md = report(
            args.task,
            args.budget,
            out,
            evaluate,
            args.seed,
            args.ablations,
            args.landmark,
            args.policies,
            budget_used=b,
            command_extra=extra,
            eval_seed=args.eval_seed,
            base=args.base,
            target_color=args.target_color,
        )
        print(f"wrote {md}")


def ship_policies(
    args: argparse.Namespace,
    argv: list[str] | None,
    out: Path,
    runs: list[Run],
    evaluate: dict[str, str],
) -> None:
    """``--ship``: the final checkpoints of ``--ship-policies`` with their model cards (:func:`.ship.ship`)."""
    from lerobot_lpaf.tools.experiments.ship import ship

    labels = [x for x in args.ship_policies.split(",") if x]
    missing = [x for x in labels if x not in evaluate]
    if missing:
        raise SystemExit(f"--ship-policies: {missing} are not among the evaluated policies {list(evaluate)}")
    command = "lpaf-reproduce " + " ".join(argv if argv is not None else sys.argv[1:])
    shipped = ship(
        out,
        Path(args.ship),
        labels,
        policy_paths(out, {x: evaluate[x] for x in labels}),
        {x: run_chain(runs, evaluate[x]) for x in labels},
        command,
        **({"image_size": args.image_size} if args.image_size is not None else {}),
    )
    print("shipped " + ", ".join(str(p) for p in shipped))


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    parts = [x for x in args.parts.split(",") if x]
    unknown = set(parts) - set(PARTS)
    if unknown:
        raise SystemExit(f"--parts: unknown {sorted(unknown)}, expected a subset of {list(PARTS)}")
    b = budget_of(args)
    out = Path(args.output_dir or default_output_dir(args.task, args.budget, args.landmark, args.base))
    out.mkdir(parents=True, exist_ok=True)
    timer = Timer(out / "timings.json")
    runs, evaluate = planned_runs(args, b)
    run_parts(args, parts, b, out, timer, runs, evaluate)
    if args.publish:
        publish(out, Path(args.publish), Path(args.readme) if args.readme else None)
        print(f"published to {args.publish}" + (f" and {args.readme}" if args.readme else ""))
    if args.ship:
        ship_policies(args, argv, out, runs, evaluate)
    print("timings (s): " + json.dumps(timer.data))


if __name__ == "__main__":
    main()

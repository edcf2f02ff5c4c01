"""``lpaf-combine``: several training seeds of one ``lpaf-reproduce`` experiment in one result.

    lpaf-reproduce --task buttons3d --budget full --landmark --seed 0 --eval-seed 900000 --output-dir runs/x_seed0
    lpaf-reproduce --task buttons3d --budget full --landmark --seed 1 --eval-seed 900000 \
        --data-from runs/x_seed0 --output-dir runs/x_seed1
    lpaf-combine runs/x_seed0 runs/x_seed1 --out runs/x_seeds \\
        --publish examples/results/x_seeds --readme README.md

Each folder (an lpaf-reproduce output folder, or one its --publish wrote) must be the same experiment apart
from --seed: same task, budget and settings, sweep and camera-move episodes (else it stops and names what
differs). Outputs under --out:
    summary.json            per seed and policy the mean success over the sweep's azimuths, the [0,30] and
                            (60,90] |azimuth| bands, the remounts and the small moves, with 95% layout-bootstrap
                            intervals; the across-seed means, spread and intervals; paired differences against
                            mixing, reference, mixing_cont and none_ft; per-azimuth means; each seed's provenance
    results.md              the tables of those numbers
    success_vs_azimuth.png  success vs azimuth averaged over the seeds, shaded layout-bootstrap band

The bootstrap resamples the layouts (episode seeds, the same at every azimuth and for every policy) with
replacement, the same drawn layouts at every azimuth and for both sides of a difference, and averages the
seeds: one draw shared by every seed where the seeds were evaluated on the same layouts (the same
lpaf-reproduce --eval-seed), each seed's own draw otherwise; the training seeds are not resampled (see
lerobot_lpaf.tools.common.stats.seeds_layout_bootstrap).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from lerobot_lpaf.tools.common.cli import HelpFormatter
from lerobot_lpaf.tools.common.stats import DEFAULT_RESAMPLES
from lerobot_lpaf.tools.experiments.combined_report import write_outputs
from lerobot_lpaf.tools.experiments.publish import publish_combined
from lerobot_lpaf.tools.experiments.seeds import SeedMismatchError, combine, read_seed


class _Formatter(HelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Option defaults appended, the description kept as written."""


def build_parser() -> argparse.ArgumentParser:
    """The options of ``lpaf-combine``."""
    p = argparse.ArgumentParser(prog="lpaf-combine", description=__doc__, formatter_class=_Formatter)
    p.add_argument(
        "folders",
        nargs="+",
        metavar="OUT_SEED",
        help="the per-seed output folders of lpaf-reproduce (one per training seed), each with its summary.json",
    )
    p.add_argument("--out", required=True, help="folder for the combined summary.json, results.md and plot")
    p.add_argument(
        "--resamples", type=int, default=DEFAULT_RESAMPLES, help="bootstrap replicates of every interval"
    )
    p.add_argument(
        "--rng-seed",
        type=int,
        default=0,
        help="seed of the bootstrap's generator (same seed, same intervals)",
    )
    p.add_argument(
        "--publish",
        default=None,
        help="then copy summary.json, results.md and the plot to this folder (e.g. examples/results/X)",
    )
    p.add_argument(
        "--readme",
        default=None,
        help="with --publish: replace this README's <!-- RESULTS:<publish folder name>:START/END --> block by "
        "results.md and the plot",
    )
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    if args.readme and not args.publish:
        raise SystemExit("--readme needs --publish (the README block links to the published folder)")
    if args.resamples < 1:
        raise SystemExit(f"--resamples: expected at least 1, found {args.resamples}")
    try:
        combined = combine([read_seed(f) for f in args.folders], args.resamples, args.rng_seed)
    except SeedMismatchError as err:
        raise SystemExit(f"lpaf-combine: {err}") from err
    for path in write_outputs(combined, Path(args.out)):
        print(f"wrote {path}")
    if args.publish:
        try:
            publish_combined(Path(args.out), Path(args.publish), Path(args.readme) if args.readme else None)
        except ValueError as err:
            raise SystemExit(f"--readme: {err}") from err
        print(f"published to {args.publish}" + (f" and {args.readme}" if args.readme else ""))


if __name__ == "__main__":
    main()

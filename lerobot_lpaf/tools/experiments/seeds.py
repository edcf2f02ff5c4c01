"""``lpaf-combine``'s data: several per-seed ``lpaf-reproduce`` output folders into one combined summary.

Each folder is one training seed of the same experiment (``lpaf-reproduce ... --seed S --output-dir X``, or a
folder that ``--publish`` wrote). :func:`read_seed` reads its ``summary.json`` (the sweep's per-episode
outcomes) and the per-episode CSVs of the camera-move parts (``<kind>/remount_episodes.csv``, or
``<kind>_episodes.csv`` in a published folder); :func:`check_same_settings` refuses folders that differ in more
than their seed (:class:`SeedMismatchError`); :func:`combine` builds the combined summary: per seed and policy
the mean success over the sweep's azimuths, its two |azimuth| bands, the remounts and the small moves with
layout-bootstrap intervals (:func:`.stats.seeds_layout_bootstrap`), the across-seed means, their spread and
intervals, paired differences against the baselines, the per-azimuth means and every seed's provenance.
The tables and the plot of that summary are :mod:`.multiseed_report`'s.

The bootstrap of an across-seed number draws its layouts (episode seeds) in one of two ways, per part (sweep,
remount, small_moves): when every seed in it was evaluated on the same layouts (``lpaf-reproduce
--eval-seed E`` for every seed; ``layouts.<part>.shared_draw``), one resample of those layouts per replicate,
shared by every seed, since a hard layout is hard for every seed; otherwise (the default episode seeds, which
start at the training seed + 200000, so that seeds overlap in all but a few layouts) each seed's own layouts
are resampled independently.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_lpaf.envs.pusht3d import SUCCESS_COVERAGE
from lerobot_lpaf.tools.common.stats import DEFAULT_RESAMPLES, Interval, seeds_layout_bootstrap
from lerobot_lpaf.tools.evaluate.grid import ENTRY_DIMS, entry_value
from lerobot_lpaf.tools.evaluate.report import REMOUNT_EPISODES_CSV, wrap_azimuth
from lerobot_lpaf.tools.experiments.per_task import combine_per_task
from lerobot_lpaf.tools.experiments.plan import ADAPTER_BASES, MOVE_SETS

SUMMARY_JSON = "summary.json"
COMBINED_FORMAT = "lpaf-combine/1"
LEVEL = 0.95
# The policies every other one is compared with (paired differences), those of them that were evaluated.
BASELINES = (
    "mixing",
    "reference",
    "mixing_aug",
    "reference_aug",
    "mixing_cont",
    "none_ft",
    # lpaf-reproduce --base: the base policy type's controls
    *(f"{base}_{control}" for base in ADAPTER_BASES for control in ("mixing_cont", "reference")),
)
# |azimuth| bands of the sweep (azimuth brought into [-180, 180) first), as in lpaf-reproduce's report.
BANDS: dict[str, Callable[[float], bool]] = {
    "[0,30]": lambda a: a <= 30,
    "(60,90]": lambda a: 60 < a <= 90,
}
MOVE_KINDS = tuple(MOVE_SETS)  # remount, small_moves, appearance, appearance_remount
METRICS = ("sweep", *BANDS, *MOVE_KINDS)
# The pose fields of a sweep entry, copied into the per-azimuth rows.
POSE_FIELDS = ("azimuth_deg", "elevation_deg", "distance_m", "fovy_deg", "target_offset_m", "roll_deg")
BOOTSTRAP_SCHEME = (
    "percentile interval of a bootstrap over layouts (episode seeds): each replicate redraws layouts with "
    "replacement, the same drawn layouts at every azimuth and for both policies of a difference, and averages "
    "the seeds' means; where the seeds were evaluated on the same layouts (layouts.<part>.shared_draw) one "
    "draw is shared by every seed (a hard layout is hard for every seed), otherwise each seed's layouts are "
    "redrawn on their own; the training seeds themselves are not resampled (their spread is reported beside "
    "the interval)"
)


class SeedMismatchError(ValueError):
    """The per-seed folders are not the same experiment (apart from the seed), or one of them is unusable."""


@dataclass
class SeedOutcomes:
    """One training seed's per-episode outcomes, read from its folder by :func:`read_seed`.

    ``sweep[policy]`` is a ``(n_cells, n_layouts)`` bool array: row ``i`` the cell ``cells[i]`` (a pose tuple over
    ``ENTRY_DIMS``), column ``j`` the layout ``layouts[j]`` (episode seed), the same columns for every policy.
    ``moves[kind][policy]`` is the ``(n_episodes,)`` bool array of that camera-move part, episode ``j`` at seed
    ``move_layouts[kind][j]``, the same for every policy."""

    seed: int
    folder: Path
    summary: dict
    cells: list[tuple]
    cell_poses: list[dict]
    layouts: list[int]
    sweep: dict[str, np.ndarray]
    move_layouts: dict[str, list[int]] = field(default_factory=dict)
    moves: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    # ``max_rewards[policy]``: the episodes' highest rewards, (n_cells, n_layouts) like ``sweep`` (empty where
    # the sweep entries do not hold them).
    max_rewards: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def policies(self) -> list[str]:
        return list(self.sweep)


def _unusable(folder: Path, what: str, fix: str) -> SeedMismatchError:
    return SeedMismatchError(f"{folder}: {what}; {fix}")


def _sweep_outcomes(
    folder: Path, entries: Sequence[dict]
) -> tuple[list[tuple], list[dict], list[int], dict, dict]:
    """(cells, their pose fields, layouts, {policy: (cells, layouts) bool array}, {policy: (cells, layouts)
    highest rewards}) of the sweep entries (the rewards empty unless every entry holds ``max_rewards``)."""
    by_policy: dict[str, dict[tuple, dict[int, bool]]] = {}
    rewards: dict[str, dict[tuple, dict[int, float]]] | None = {}
    poses: dict[tuple, dict] = {}
    layouts: set[int] | None = None
    for e in entries:
        if "seeds" not in e or "successes" not in e:
            raise _unusable(
                folder,
                f"sweep entry {e.get('label')} at azimuth {e.get('azimuth_deg')} has no per-episode outcomes "
                "(seeds, successes)",
                "rerun its sweep part with the current lpaf-sweep",
            )
        cell = tuple(entry_value(e, d) for d in ENTRY_DIMS)
        own = by_policy.setdefault(e["label"], {})
        if cell in own:
            raise _unusable(folder, f"two sweep entries of {e['label']} at pose {cell}", "keep one of them")
        outcomes = dict(zip((int(s) for s in e["seeds"]), (bool(x) for x in e["successes"]), strict=True))
        if layouts is None:
            layouts = set(outcomes)
        elif set(outcomes) != layouts:
            raise _unusable(
                folder,
                f"the sweep entry of {e['label']} at azimuth {e['azimuth_deg']} has other episode seeds than the "
                "first entry (a layout bootstrap needs the same layouts in every cell and for every policy)",
                "rerun the sweep with the same --seed and --sweep-episodes for every policy",
            )
        own[cell] = outcomes
        if rewards is not None and len(e.get("max_rewards") or []) == len(e["seeds"]):
            rewards.setdefault(e["label"], {})[cell] = dict(
                zip((int(x) for x in e["seeds"]), map(float, e["max_rewards"]), strict=True)
            )
        else:
            rewards = None
        poses.setdefault(cell, {k: e[k] for k in POSE_FIELDS if k in e})
    if layouts is None:
        raise _unusable(
            folder, "its summary has no sweep entries", "run lpaf-reproduce's sweep and report parts"
        )
    cells = sorted(poses, key=lambda c: tuple(float("-inf") if v is None else v for v in c))
    order = sorted(layouts)
    sweep = {}
    for label, own in by_policy.items():
        absent = [poses[c].get("azimuth_deg") for c in cells if c not in own]
        if absent:
            raise _unusable(
                folder,
                f"policy {label} has no sweep result at azimuths {absent}",
                "finish its sweep (rerun lpaf-reproduce with the same settings)",
            )
        sweep[label] = np.array([[own[c][s] for s in order] for c in cells], dtype=bool)
    highest = {
        label: np.array([[own[c][s] for s in order] for c in cells], dtype=float)
        for label, own in (rewards or {}).items()
    }
    return cells, [poses[c] for c in cells], order, sweep, highest


def _episodes_csv(folder: Path, kind: str) -> Path | None:
    """The per-episode CSV of camera-move part ``kind``: in an lpaf-reproduce folder or a published one."""
    for path in (folder / kind / REMOUNT_EPISODES_CSV, folder / f"{kind}_episodes.csv"):
        if path.exists():
            return path
    return None


def _move_outcomes(folder: Path, path: Path, kind: str) -> tuple[list[int], dict[str, np.ndarray]]:
    """(episode seeds, {policy: (n_episodes,) bool array}) of one camera-move part's episodes CSV."""
    by_policy: dict[str, dict[int, bool]] = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            by_policy.setdefault(row["label"], {})[int(row["seed"])] = bool(int(float(row["success"])))
    if not by_policy:
        return [], {}
    first = next(iter(by_policy.values()))
    for label, own in by_policy.items():
        if set(own) != set(first):
            raise _unusable(
                folder,
                f"{path.name}: policy {label} has other {kind} episode seeds than {next(iter(by_policy))}",
                "rerun that part with the same --move-episodes for every policy",
            )
    order = sorted(first)
    return order, {label: np.array([own[s] for s in order], dtype=bool) for label, own in by_policy.items()}


def read_seed(folder: str | Path) -> SeedOutcomes:
    """One per-seed folder: its summary.json, the sweep's and the camera moves' per-episode outcomes.

    Raises:
        SeedMismatchError: no summary.json, no sweep, or outcomes that a layout bootstrap cannot pair (other
            episode seeds in some cell or for some policy), naming the folder and what to do.
    """
    folder = Path(folder)
    path = folder / SUMMARY_JSON
    if not path.exists():
        raise _unusable(
            folder, f"no {SUMMARY_JSON}", "pass an lpaf-reproduce output folder (run its report part there)"
        )
    summary = json.loads(path.read_text())
    evaluated = summary.get("policies")  # the sweep's results may hold earlier policies: the report's only

    def kept(label: str) -> bool:
        return evaluated is None or label in evaluated

    entries = [e for e in (summary.get("sweep") or {}).get("entries", []) if kept(e["label"])]
    cells, cell_poses, layouts, sweep, max_rewards = _sweep_outcomes(folder, entries)
    outcomes = SeedOutcomes(int(summary["seed"]), folder, summary, cells, cell_poses, layouts, sweep)
    outcomes.max_rewards = max_rewards
    for kind in MOVE_KINDS:
        csv_path = _episodes_csv(folder, kind)
        if csv_path is not None:
            order, moves = _move_outcomes(folder, csv_path, kind)
            moves = {label: a for label, a in moves.items() if kept(label)}
            if moves:
                outcomes.move_layouts[kind], outcomes.moves[kind] = order, moves
    return outcomes


def _settings(s: SeedOutcomes) -> dict[str, Any]:
    """What must be the same in every seed's folder, flat: ``name -> value``. Keys starting ``policies.`` and
    the camera-move counts may be absent from some seeds (a policy or a part that seed lacks)."""
    summary = s.summary
    flat: dict[str, Any] = {
        "task": summary.get("task"),
        "budget": summary.get("budget"),
        "landmark": summary.get("landmark"),
        "base": summary.get("base"),
        "target_color": summary.get("target_color"),
        **{f"budget_settings.{k}": v for k, v in (summary.get("budget_settings") or {}).items()},
        "sweep azimuths": [p.get("azimuth_deg") for p in s.cell_poses],
        "sweep poses": sorted(
            {tuple(v for d, v in zip(ENTRY_DIMS, c, strict=True) if d != "azimuth_deg") for c in s.cells},
            key=str,
        ),
        "sweep episodes per cell": len(s.layouts),
    }
    flat |= {f"{kind} episodes per policy": len(order) for kind, order in s.move_layouts.items()}
    flat |= {f"policies.{label}": run for label, run in (summary.get("policies") or {}).items()}
    return flat


def _optional(key: str) -> bool:
    return key.startswith("policies.") or key.endswith(" episodes per policy")


def check_same_settings(seeds: Sequence[SeedOutcomes]) -> None:
    """Refuse seed folders that are not the same experiment apart from the seed.

    Compared: task, budget, its settings, landmark, the sweep's poses and episodes per cell, the camera moves'
    episodes per policy and the training run behind each policy label that several folders share.

    Raises:
        SeedMismatchError: two folders with the same seed, or each setting that differs with its value in
            every folder, and what to do.
    """
    by_seed: dict[int, list[Path]] = {}
    for s in seeds:
        by_seed.setdefault(s.seed, []).append(s.folder)
    twice = {seed: paths for seed, paths in by_seed.items() if len(paths) > 1}
    if twice:
        raise SeedMismatchError(
            "several folders have the same training seed: "
            + "; ".join(f"seed {seed}: {', '.join(map(str, paths))}" for seed, paths in twice.items())
            + ". Pass one folder per seed (each made with its own lpaf-reproduce --seed)"
        )
    flats = [_settings(s) for s in seeds]
    keys = list(dict.fromkeys(k for flat in flats for k in flat))
    lines = []
    for key in keys:
        have = [(s, flat[key]) for s, flat in zip(seeds, flats, strict=True) if key in flat]
        missing = len(have) < len(seeds) and not _optional(key)
        if missing or len({json.dumps(v, sort_keys=True) for _, v in have}) > 1:
            lines.append(
                f"  {key}: "
                + ", ".join(
                    f"{flat.get(key, '<absent>')} (seed {s.seed}, {s.folder})"
                    for s, flat in zip(seeds, flats, strict=True)
                )
            )
    if lines:
        raise SeedMismatchError(
            "the per-seed folders differ in more than their seed:\n"
            + "\n".join(lines)
            + "\nCombine only folders made by the same lpaf-reproduce command apart from --seed: rerun the odd "
            "folder(s) with the others' settings, or leave them out"
        )


# ----------------------------------------------------------------------------------------------------------
# The combined summary
# ----------------------------------------------------------------------------------------------------------


def _metrics(s: SeedOutcomes, policy: str) -> dict[str, np.ndarray | None]:
    """One seed's outcome arrays of ``policy`` per metric: the whole sweep (cells x layouts), each band's cells,
    each camera-move part (episodes); None where the seed lacks it."""
    out: dict[str, np.ndarray | None] = {}
    sweep = s.sweep.get(policy)
    out["sweep"] = sweep
    azimuths = [abs(wrap_azimuth(p["azimuth_deg"])) for p in s.cell_poses]
    for band, inside in BANDS.items():
        rows = [i for i, a in enumerate(azimuths) if inside(a)]
        out[band] = None if sweep is None or not rows else sweep[rows]
    for kind in MOVE_KINDS:
        out[kind] = s.moves.get(kind, {}).get(policy)
    return out


def _interval(i: Interval, key: str) -> dict[str, Any]:
    return {key: i.mean, "ci95": [i.low, i.high]}


@dataclass(frozen=True)
class _Boot:
    """The bootstrap's settings, passed to every interval of one combined summary."""

    n_resamples: int
    rng_seed: int

    def __call__(
        self,
        per_seed: Sequence[np.ndarray],
        baseline: Sequence[np.ndarray] | None = None,
        layouts: Sequence[Sequence[int]] | None = None,
    ) -> Interval:
        """The interval of ``per_seed`` (minus ``baseline``); ``layouts`` (each seed's episode seeds, the
        arrays' columns) decide the scheme: one shared draw when several seeds have the same ones."""
        return seeds_layout_bootstrap(
            per_seed, baseline, self.n_resamples, self.rng_seed, LEVEL, shared_layouts=same_layouts(layouts)
        )


def same_layouts(layouts: Sequence[Sequence[int]] | None) -> bool:
    """Whether several seeds were evaluated on the very same layouts (episode seeds, in the same order)."""
    return layouts is not None and len(layouts) > 1 and len({tuple(x) for x in layouts}) == 1


def _layouts_of(s: SeedOutcomes, metric: str) -> list[int]:
    """The episode seeds behind the columns of ``metric``'s arrays in seed ``s`` (the sweep's for a band)."""
    return s.move_layouts[metric] if metric in MOVE_KINDS else s.layouts


def _across(
    boot: _Boot,
    seeds: list[int],
    arrays: Sequence[np.ndarray],
    baseline: Sequence[np.ndarray] | None,
    key: str,
    layouts: Sequence[Sequence[int]],
) -> dict[str, Any] | None:
    """Across-seed block of one metric: mean, interval, spread and std of the per-seed means, the seeds;
    ``layouts`` the seeds' episode seeds (the arrays' columns)."""
    if not arrays:
        return None
    each = [
        boot([a], None if baseline is None else [b]) for a, b in zip(arrays, baseline or arrays, strict=True)
    ]
    means = [i.mean for i in each]
    block = {
        **_interval(boot(arrays, baseline, layouts), key),
        "spread": [min(means), max(means)],
        "std": float(np.std(means, ddof=1)) if len(means) > 1 else 0.0,
        "seeds": seeds,
    }
    if baseline is not None:  # the per-seed differences are nowhere else in the summary
        block["per_seed"] = {str(s): _interval(i, key) for s, i in zip(seeds, each, strict=True)}
    return block


def _nest(blocks: Mapping[str, Any]) -> dict[str, Any]:
    """{metric: block} -> the sweep's block at the top, ``bands`` and the camera moves under their names."""
    return {
        **(blocks["sweep"] or {}),
        "bands": {band: blocks[band] for band in BANDS},
        **{kind: blocks[kind] for kind in MOVE_KINDS},
    }


def _per_seed(boot: _Boot, s: SeedOutcomes, policy: str) -> dict[str, Any]:
    blocks = {}
    for metric, a in _metrics(s, policy).items():
        blocks[metric] = (
            None
            if a is None
            else {
                **_interval(boot([a]), "mean_success"),
                "n_episodes": int(a.size),
                "n_layouts": int(a.shape[-1]),
            }
        )
    return _nest(blocks)


def _pair(boot: _Boot, seeds: Sequence[SeedOutcomes], policy: str, baseline: str | None) -> dict[str, Any]:
    """Across-seed blocks of ``policy`` (minus ``baseline``) per metric, over the seeds that have both."""
    blocks = {}
    for metric in METRICS:
        have = []
        for s in seeds:
            a = _metrics(s, policy)[metric]
            b = a if baseline is None else _metrics(s, baseline)[metric]
            if a is not None and b is not None:
                have.append((s, a, b))
        blocks[metric] = _across(
            boot,
            [s.seed for s, _, _ in have],
            [a for _, a, _ in have],
            None if baseline is None else [b for _, _, b in have],
            "mean_success" if baseline is None else "mean_difference",
            [_layouts_of(s, metric) for s, _, _ in have],
        )
    return _nest(blocks)


def mean_coverage(s: SeedOutcomes, policy: str, cell: int | None = None) -> float | None:
    """pusht3d: the mean over the sweep's episodes (of one ``cell``, or all) of each episode's highest goal
    coverage (its highest reward x ``SUCCESS_COVERAGE``: the reward is coverage / 0.95 capped at 1, so a success
    counts as 0.95); None for another task or where the seed's sweep holds no per-episode rewards."""
    rewards = s.max_rewards.get(policy)
    if s.summary.get("task") != "pusht3d" or rewards is None:
        return None
    return float(SUCCESS_COVERAGE * (rewards if cell is None else rewards[cell]).mean())


def _coverage_across(values: Sequence[float | None]) -> dict[str, Any]:
    """``{"mean_coverage": mean of the seeds' values}`` (over the seeds that have one), or {} when none has."""
    have = [v for v in values if v is not None]
    return {"mean_coverage": float(np.mean(have))} if have else {}


def _per_azimuth(boot: _Boot, seeds: Sequence[SeedOutcomes], policy: str) -> list[dict[str, Any]]:
    """One row per sweep cell: its pose, the across-seed mean success, interval and each seed's rate (and on
    pusht3d the across-seed ``mean_coverage``)."""
    rows = []
    for i, pose in enumerate(seeds[0].cell_poses):
        have = [(s, s.sweep[policy][i]) for s in seeds if policy in s.sweep]
        rows.append(
            {
                **pose,
                **_interval(boot([a for _, a in have], None, [s.layouts for s, _ in have]), "mean_success"),
                "per_seed": {str(s.seed): float(a.mean()) for s, a in have},
                "seeds": [s.seed for s, _ in have],
                **_coverage_across([mean_coverage(s, policy, i) for s, _ in have]),
            }
        )
    return rows


def _layouts(seeds: Sequence[SeedOutcomes]) -> dict[str, dict[str, Any]]:
    """Per part: each seed's number of layouts (episode seeds), how many of them every seed shares, and
    whether every seed has the very same ones (``shared_draw``: the bootstrap then draws one resample of them
    for every seed)."""
    lists = {"sweep": {s.seed: s.layouts for s in seeds}}
    lists |= {k: {s.seed: s.move_layouts[k] for s in seeds if k in s.move_layouts} for k in MOVE_KINDS}
    return {
        part: {
            "per_seed": {str(seed): len(x) for seed, x in own.items()},
            "shared_by_all_seeds": (
                len(set.intersection(*map(set, own.values()))) if len(own) == len(seeds) else 0
            ),
            "shared_draw": len(own) == len(seeds) and same_layouts(list(own.values())),
        }
        for part, own in lists.items()
        if own
    }


def _data_of(summary: dict) -> dict[str, Any]:
    """Where a seed's training data came from: ``from`` (the folder of ``--data-from``, None for its own) and
    the recording ``seed`` (None when its summary does not record it)."""
    train = (summary.get("runs") or {}).get("data/train") or {}
    return {"from": summary.get("data_from"), "seed": (train.get("settings") or {}).get("seed")}


def _moves_summary(per_seed: dict[str, dict], across: dict[str, dict], kind: str) -> dict[str, Any]:
    """``{policy: {"success", "n", "ci95", "spread", "per_seed"}}`` of one camera-move part (``remount`` or
    ``small_moves``): the mean over seeds of each seed's success rate, the episodes of all seeds, the across-seed
    interval and spread, and each seed's rate (policies without the part are left out)."""
    out: dict[str, Any] = {}
    for policy, block in across.items():
        moves = block.get(kind)
        if not moves:
            continue
        rates = {
            seed: policies[policy][kind]
            for seed, policies in per_seed.items()
            if (policies.get(policy) or {}).get(kind)
        }
        out[policy] = {
            "success": moves["mean_success"],
            "n": sum(r["n_episodes"] for r in rates.values()),
            "ci95": moves["ci95"],
            "spread": moves["spread"],
            "per_seed": {seed: r["mean_success"] for seed, r in rates.items()},
        }
    return out


def combine(
    seeds: Sequence[SeedOutcomes], n_resamples: int = DEFAULT_RESAMPLES, rng_seed: int = 0
) -> dict[str, Any]:
    """The combined summary of several training seeds of one experiment (checked by :func:`check_same_settings`).

    Returns a JSON-ready dict (outlined in the README's lpaf-combine section):
    ``seeds``, ``per_seed[seed][policy]`` (mean success over the sweep's cells and layouts with its interval,
    ``n_episodes``, ``n_layouts``; ``bands``, ``remount``, ``small_moves`` the same, None where missing),
    ``across_seeds[policy]`` (mean of the per-seed means, ``ci95``, ``spread`` [min, max], ``std``, ``seeds``,
    ``complete``; bands and camera moves the same), ``remount`` / ``small_moves`` (``{policy: {success, n,
    ci95, spread, per_seed}}``, from the blocks before), ``differences[baseline][policy]`` (``mean_difference``,
    paired, with ``per_seed``; a baseline is compared with the baselines after it in ``BASELINES`` only, so
    that no pair appears twice), ``per_azimuth[policy]`` (one row per sweep cell), ``layouts`` (per part, each
    seed's layout count, how many every seed shares and ``shared_draw``), ``incomplete`` (policies absent
    from some seeds), ``missing_parts``, ``data`` (per seed: ``from``, the folder its data is shared from, and
    the recording's ``seed``) and ``runs`` (``seed<s>/<run>``: commit, dirty) with each
    seed's ``code``, ``command`` and source folder.
    """
    seeds = sorted(seeds, key=lambda s: s.seed)
    check_same_settings(seeds)
    boot = _Boot(n_resamples, rng_seed)
    first = seeds[0].summary
    policies = list(dict.fromkeys(p for s in seeds for p in s.policies))
    seed_ids = [s.seed for s in seeds]
    having = {p: [s.seed for s in seeds if p in s.sweep] for p in policies}
    incomplete = {
        p: {"seeds": have, "missing_seeds": [x for x in seed_ids if x not in have]}
        for p, have in having.items()
        if len(have) < len(seeds)
    }
    baselines = [b for b in BASELINES if b in policies]
    per_seed = {str(s.seed): {p: _per_seed(boot, s, p) for p in s.policies} for s in seeds}
    for s in seeds:
        for p in s.policies:
            if (coverage := mean_coverage(s, p)) is not None:
                per_seed[str(s.seed)][p]["mean_coverage"] = coverage
    across = {
        p: {
            **_pair(boot, seeds, p, None),
            "complete": p not in incomplete,
            **_coverage_across([mean_coverage(s, p) for s in seeds if p in s.sweep]),
        }
        for p in policies
    }
    return {
        "format": COMBINED_FORMAT,
        "task": first.get("task"),
        "budget": first.get("budget"),
        "budget_settings": first.get("budget_settings"),
        "landmark": first.get("landmark"),
        "base": first.get("base"),
        "target_color": first.get("target_color"),
        "seeds": seed_ids,
        "policies": {
            p: next((s.summary.get("policies") or {}).get(p) for s in seeds if p in s.sweep) for p in policies
        },
        "bootstrap": {
            "n_resamples": n_resamples,
            "rng_seed": rng_seed,
            "level": LEVEL,
            "scheme": BOOTSTRAP_SCHEME,
        },
        "bands": {"[0,30]": "0 <= |azimuth| <= 30 deg", "(60,90]": "60 < |azimuth| <= 90 deg"},
        "per_seed": per_seed,
        "across_seeds": across,
        **{kind: _moves_summary(per_seed, across, kind) for kind in MOVE_KINDS},
        "baselines": baselines,
        "differences": {
            b: {p: _pair(boot, seeds, p, b) for p in policies if p not in baselines[: i + 1]}
            for i, b in enumerate(baselines)
        },
        "per_azimuth": {p: _per_azimuth(boot, seeds, p) for p in policies},
        "layouts": _layouts(seeds),
        "incomplete": incomplete,
        "missing_parts": {
            str(s.seed): list(
                dict.fromkeys(
                    [*s.summary.get("missing_parts", []), *(k for k in MOVE_KINDS if k not in s.moves)]
                )
            )
            for s in seeds
        },
        "sources": {str(s.seed): str(s.folder) for s in seeds},
        "commands": {str(s.seed): s.summary.get("command") for s in seeds},
        "data": {str(s.seed): _data_of(s.summary) for s in seeds},
        "code": {str(s.seed): s.summary.get("code") for s in seeds},
        "runs": {
            f"seed{s.seed}/{name}": {"commit": run.get("commit"), "dirty": run.get("dirty")}
            for s in seeds
            for name, run in (s.summary.get("runs") or {}).items()
        },
        # a multi-task env (metaworld_mv): success per task, each seed's and their mean
        **(
            {"metaworld_tasks": first["metaworld_tasks"], "per_task": per_task}
            if (per_task := combine_per_task([s.summary for s in seeds])) is not None
            else {}
        ),
    }

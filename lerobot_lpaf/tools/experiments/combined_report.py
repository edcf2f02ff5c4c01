"""The outputs of ``lpaf-combine``: ``summary.json``, ``results.md`` and ``success_vs_azimuth.png`` of a combined
summary (:func:`.multiseed.combine`).

results.md: per metric (mean over all azimuths, the [0,30] and (60,90] |azimuth| bands, remounts, small moves)
a table of each policy's per-seed mean [interval], across-seed mean [interval] and min-max spread; the project's
targets checked seed by seed (:mod:`.targets`, also in summary.json and, where missed, the README block); the paired
differences against the baselines; the success per azimuth averaged over the seeds. The plot is lpaf-sweep's
(:func:`.sweep_plots.plot_success`) fed the per-azimuth means and their layout-bootstrap bands.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lerobot_lpaf.envs.pusht3d import SUCCESS_COVERAGE
from lerobot_lpaf.tools.common.io import atomic_write_json, atomic_write_text
from lerobot_lpaf.tools.evaluate.plots import PLOT_PNG, plot_success
from lerobot_lpaf.tools.experiments.per_task import combined_markdown
from lerobot_lpaf.tools.experiments.plan import MOVE_TITLES
from lerobot_lpaf.tools.experiments.seeds import BANDS, MOVE_KINDS, SUMMARY_JSON
from lerobot_lpaf.tools.experiments.targets import check_targets, missed_sentence, targets_markdown

RESULTS_MD = "results.md"
# Metric -> what its table's title says it is.
METRIC_TITLES = {
    "sweep": "mean over all azimuths",
    "[0,30]": "|azimuth| in [0,30]",
    "(60,90]": "|azimuth| in (60,90]",
    **{kind: title for kind, (_, title) in MOVE_TITLES.items()},
}


HEADLINE_MD = "headline.md"  # the README's table (publish_combined)
PLOT_ALL_PNG = (
    "success_vs_azimuth_all.png"  # every policy; PLOT_PNG has only HEADLINE_POLICIES when it differs
)
HEADLINE_POLICIES = ("reference", "mixing", "reference_aug", "mixing_aug", "lpaf_mlp", "lpaf_rect")


def _block(entry: dict[str, Any] | None, metric: str) -> dict[str, Any] | None:
    """The block of ``metric`` in a per-seed, across-seed or difference entry (the sweep's is the entry)."""
    if entry is None:
        return None
    if metric == "sweep":
        return entry if "ci95" in entry else None
    if metric in BANDS:
        return entry["bands"][metric]
    return entry[metric]


def _pct(block: dict[str, Any] | None, key: str = "mean_success", signed: bool = False) -> str:
    """'61.0% [51.2, 70.0]' (or '+5.2 [-1.0, 11.3]' for a difference in points), '-' when missing."""
    if block is None:
        return "-"
    lo, hi = block["ci95"]
    if signed:
        return f"{100 * block[key]:+.1f} [{100 * lo:+.1f}, {100 * hi:+.1f}]"
    return f"{100 * block[key]:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}]"


def _metric_table(combined: dict[str, Any], metric: str) -> list[str]:
    seeds = [str(s) for s in combined["seeds"]]
    rows = []
    for policy, entry in combined["across_seeds"].items():
        across = _block(entry, metric)
        if across is None:
            continue
        per = [_pct(_block(combined["per_seed"][s].get(policy), metric)) for s in seeds]
        lo, hi = across["spread"]
        flag = (
            ""
            if len(across["seeds"]) == len(seeds)
            else " (seeds " + ", ".join(map(str, across["seeds"])) + ")"
        )
        rows.append(
            f"| {policy}{flag} | " + " | ".join(per) + f" | {_pct(across)} | {100 * lo:.1f}-{100 * hi:.1f} |"
        )
    if not rows:
        return []
    return [
        "",
        f"### Success, {METRIC_TITLES[metric]}",
        "",
        "| policy | "
        + " | ".join(f"seed {s}" for s in seeds)
        + " | across seeds [95% CI] | spread (min-max) |",
        "|---" * (len(seeds) + 3) + "|",
        *rows,
    ]


def _difference_table(combined: dict[str, Any]) -> list[str]:
    rows = []
    for baseline, others in combined["differences"].items():
        for policy, entry in others.items():
            cells = [_pct(_block(entry, m), "mean_difference", signed=True) for m in METRIC_TITLES]
            if all(c == "-" for c in cells):
                continue
            seeds = entry.get("seeds") or []
            rows.append(
                f"| {policy} - {baseline} | " + " | ".join(cells) + f" | {', '.join(map(str, seeds))} |"
            )
    if not rows:
        return []
    return [
        "",
        "### Paired differences (percentage points, policy minus baseline, across-seed mean [95% CI])",
        "",
        "| policy - baseline | all azimuths | [0,30] | (60,90] | "
        + " | ".join(MOVE_TITLES[kind][0] for kind in MOVE_KINDS)
        + " | seeds (all azimuths) |",
        "|---" * (len(METRIC_TITLES) + 2) + "|",
        *rows,
    ]


def _azimuth_table(combined: dict[str, Any]) -> list[str]:
    rows_of = combined["per_azimuth"]
    azimuths = list(dict.fromkeys(r["azimuth_deg"] for rows in rows_of.values() for r in rows))
    if len(azimuths) < sum(len(rows) for rows in rows_of.values()) / max(len(rows_of), 1):
        return []  # the grid varies more than the azimuth: the JSON and the plot have the cells
    md = [
        "",
        "### Success per azimuth, mean over the seeds",
        "",
        "| policy | " + " | ".join(f"{a:+.0f}" for a in azimuths) + " |",
        "|---" * (len(azimuths) + 1) + "|",
    ]
    for policy, rows in rows_of.items():
        by_az = {r["azimuth_deg"]: r for r in rows}
        md.append(
            f"| {policy} | "
            + " | ".join(f"{100 * by_az[a]['mean_success']:.0f}%" if a in by_az else "-" for a in azimuths)
            + " |"
        )
    return md


def _coverage_table(combined: dict[str, Any]) -> list[str]:
    """pusht3d: the mean max goal coverage per policy over the orbit (each seed's, their mean) and per azimuth
    (mean over the seeds); nothing for another task."""
    rows_of = combined["per_azimuth"]
    if not any("mean_coverage" in r for rows in rows_of.values() for r in rows):
        return []
    seeds = [str(s) for s in combined["seeds"]]
    azimuths = list(dict.fromkeys(r["azimuth_deg"] for rows in rows_of.values() for r in rows))
    md = [
        "",
        f"### Mean max goal coverage (max reward x {SUCCESS_COVERAGE}; a success counts as {SUCCESS_COVERAGE})",
        "",
        "| policy | mean over the seeds | "
        + " | ".join(f"seed {s}" for s in seeds)
        + " | "
        + " | ".join(f"{a:+.0f}" for a in azimuths)
        + " |",
        "|---" * (2 + len(seeds) + len(azimuths)) + "|",
    ]

    def cell(value: float | None) -> str:
        return "-" if value is None else f"{value:.3f}"

    for policy, rows in rows_of.items():
        by_az = {r["azimuth_deg"]: r.get("mean_coverage") for r in rows}
        own = [(combined["per_seed"].get(s) or {}).get(policy, {}).get("mean_coverage") for s in seeds]
        md.append(
            f"| {policy} | {cell(combined['across_seeds'][policy].get('mean_coverage'))} | "
            + " | ".join(map(cell, own))
            + " | "
            + " | ".join(cell(by_az.get(a)) for a in azimuths)
            + " |"
        )
    return md


def _provenance(combined: dict[str, Any]) -> list[str]:
    md = [
        "",
        "### Seeds",
        "",
        "| seed | folder | command | data | commit | dirty | missing parts |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in map(str, combined["seeds"]):
        code = combined["code"].get(s) or {}
        data = (combined.get("data") or {}).get(s) or {}
        recorded = "own" if data.get("from") is None else f"from `{data['from']}`"
        if data.get("seed") is not None:
            recorded += f", recorded with seed {data['seed']}"
        md.append(
            f"| {s} | `{combined['sources'][s]}` | `{combined['commands'][s]}` | {recorded} | "
            f"{str(code.get('commit'))[:7]} | {code.get('dirty')} | "
            f"{', '.join(combined['missing_parts'][s]) or '-'} |"
        )
    return md


def _layout_note(combined: dict[str, Any]) -> list[str]:
    """Which bootstrap draw each part's intervals used: one shared by every seed where the seeds were evaluated
    on the same layouts, each seed's own otherwise (and how many layouts the seeds share anyway)."""
    if len(combined["seeds"]) < 2:
        return []
    names = {"sweep": "the sweep", **{kind: f"the {heading}" for kind, (heading, _) in MOVE_TITLES.items()}}
    shared, own = [], []
    for part, info in combined.get("layouts", {}).items():
        counts = set(info["per_seed"].values())
        if info.get("shared_draw"):
            shared.append(f"{names.get(part, part)} ({counts.pop()} layouts)")
        elif info.get("shared_by_all_seeds"):
            own.append(
                f"{names.get(part, part)} ({info['shared_by_all_seeds']} of them shared by every seed)"
            )
    md = []
    if shared:
        md += [
            "",
            "Every seed was evaluated on the same layouts (lpaf-reproduce --eval-seed) in "
            + ", ".join(shared)
            + ": each bootstrap replicate draws one resample of those layouts shared by every seed, since a "
            "layout that is hard is hard for every seed.",
        ]
    if own:
        md += [
            "",
            "Each seed's layouts are resampled on their own in "
            + ", ".join(own)
            + " (the default episode seeds start at the training seed + 200000, so consecutive seeds share "
            "most of them): the intervals leave out that the seeds' layout luck is partly shared. Pass the "
            "same --eval-seed to every seed's lpaf-reproduce to evaluate them on the same layouts.",
        ]
    return md


def results_markdown(combined: dict[str, Any]) -> str:
    """The combined results as markdown (a ``##`` title, then ``###`` sections)."""
    seeds = combined["seeds"]
    b = combined["budget_settings"] or {}
    boot = combined["bootstrap"]
    md = [
        f"## {combined['task']}, budget `{combined['budget']}`, {len(seeds)} training seeds "
        f"({', '.join(map(str, seeds))}), combined",
        "",
        f"{b.get('steps')} gradient steps per policy (a rectify chain's regressor-only steps apart), "
        f"{b.get('sweep_episodes')} episodes per viewpoint and seed. "
        "Each seed's number is the mean success over the sweep's azimuths (or a band of them, or the "
        "camera-move episodes) and its layouts (episode seeds, the same at every azimuth and for every policy); "
        "the across-seed number is the mean of the seeds' numbers. Intervals: 95% "
        f"{boot['scheme']} ({boot['n_resamples']} resamples, rng seed {boot['rng_seed']}).",
    ]
    commits = {str((c or {}).get("commit"))[:7] for c in combined["code"].values()}
    dirty = [s for s, c in combined["code"].items() if (c or {}).get("dirty")]
    if len(commits) > 1:
        md += ["", f"The seeds ran at different commits ({', '.join(sorted(commits))}): see the Seeds table."]
    if dirty:
        md += ["", f"Seeds {', '.join(dirty)} ran from a dirty working tree."]
    if combined["incomplete"]:
        md += [
            "",
            "Not in every seed (their across-seed numbers are over the seeds listed): "
            + "; ".join(
                f"{p} (seeds {', '.join(map(str, v['seeds']))})" for p, v in combined["incomplete"].items()
            )
            + ".",
        ]
    md += _layout_note(combined)
    md += ["", "### Across-seed means (the README's table)", *_summary_table(combined)]
    md += targets_markdown(check_targets(combined))
    for metric in METRIC_TITLES:
        md += _metric_table(combined, metric)
    md += _difference_table(combined)
    md += _azimuth_table(combined)
    md += _coverage_table(combined)
    md += combined_markdown(combined)
    md += _provenance(combined)
    return "\n".join(md) + "\n"


def _summary_table(combined: dict[str, Any]) -> list[str]:
    """Per policy, the across-seed mean [95% CI] of every metric the seeds have (the sweep's mean over azimuths,
    its two bands, the camera moves): a blank line, then the markdown table."""
    metrics = [m for m in METRIC_TITLES if any(_block(e, m) for e in combined["across_seeds"].values())]
    heads = {
        "sweep": "orbit, mean over azimuths",
        "[0,30]": "orbit, abs(azimuth) <= 30",
        "(60,90]": "orbit, abs(azimuth) > 60",
        **{kind: heading for kind, (heading, _) in MOVE_TITLES.items()},
    }
    coverage = any("mean_coverage" in e for e in combined["across_seeds"].values())  # pusht3d
    return [
        "",
        "| policy | "
        + " | ".join(heads.get(m, m) for m in metrics)
        + (" | orbit, mean max coverage" if coverage else "")
        + " |",
        "|---" * (len(metrics) + 1 + coverage) + "|",
        *(
            f"| {policy} | "
            + " | ".join(_pct(_block(entry, m)) for m in metrics)
            + (f" | {entry['mean_coverage']:.3f}" if "mean_coverage" in entry else " | -" if coverage else "")
            + " |"
            for policy, entry in combined["across_seeds"].items()
        ),
    ]


def experiment_name(combined: dict[str, Any]) -> str:
    """The task, and for an ``lpaf-reproduce --base`` comparison the base policy type and the named button."""
    base, color = combined.get("base"), combined.get("target_color")
    return (
        combined["task"]
        + (f" with {base.upper()}" if base else "")
        + (f" (the {color} button every episode)" if color else "")
    )


def headline_markdown(combined: dict[str, Any]) -> str:
    """One table of the combined results for the README: per policy, the across-seed mean [95% CI] of every
    metric (the sweep's mean over azimuths, its two bands, the camera moves), then a link-free note on what the
    numbers are. The per-seed numbers, differences and per-azimuth table are in results.md."""
    seeds = combined["seeds"]
    b = combined["budget_settings"] or {}
    md = [
        f"## {experiment_name(combined)}: success, mean of {len(seeds)} training seed{'s' * (len(seeds) > 1)} "
        f"({', '.join(map(str, seeds))}) "
        "[95% CI]",
        *_summary_table(combined),
        "",
        f"{b.get('steps')} gradient steps per policy (a rectify chain's regressor-only steps apart); "
        f"{b.get('sweep_episodes')} episodes per azimuth and seed on the "
        "orbit"
        + (", the camera-move episodes as in results.md" if any(combined.get(k) for k in MOVE_KINDS) else "")
        + "; intervals: a bootstrap over the evaluation layouts. "
        + (
            "Not in every seed: "
            + "; ".join(
                f"{p} (seeds {', '.join(map(str, v['seeds']))})" for p, v in combined["incomplete"].items()
            )
            + ". "
            if combined["incomplete"]
            else ""
        )
        + "Per seed, paired differences and per azimuth: results.md in the same folder.",
    ]
    missed = missed_sentence(check_targets(combined))
    md += ["", missed] if missed else []
    return "\n".join(md) + "\n"


def plot_entries(combined: dict[str, Any]) -> list[dict[str, Any]]:
    """The per-azimuth means shaped like lpaf-sweep entries (``success_rate``, ``ci95_low`` / ``ci95_high`` the
    layout-bootstrap interval) for :func:`.sweep_plots.plot_success`."""
    return [
        {
            **{k: v for k, v in r.items() if k not in ("mean_success", "ci95", "per_seed", "seeds")},
            "label": policy,
            "success_rate": r["mean_success"],
            "ci95_low": r["ci95"][0],
            "ci95_high": r["ci95"][1],
        }
        for policy, rows in combined["per_azimuth"].items()
        for r in rows
    ]


def write_outputs(combined: dict[str, Any], out: Path) -> list[Path]:
    """summary.json, results.md, headline.md and success_vs_azimuth.png (the policies of ``HEADLINE_POLICIES``;
    with more policies, also success_vs_azimuth_all.png with all of them) of ``combined`` under ``out``;
    returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    paths = [
        atomic_write_json(out / SUMMARY_JSON, {**combined, "targets": check_targets(combined)}),
        atomic_write_text(out / RESULTS_MD, results_markdown(combined)),
        atomic_write_text(out / HEADLINE_MD, headline_markdown(combined)),
    ]
    seeds = ", ".join(map(str, combined["seeds"]))
    title = (
        f"{experiment_name(combined)}, budget {combined['budget']}: success vs azimuth, mean over training seeds {seeds} "
        "(shaded: 95% layout bootstrap)"
    )
    entries = plot_entries(combined)
    main = [e for e in entries if e["label"] in HEADLINE_POLICIES]
    if main and len({e["label"] for e in main}) < len({e["label"] for e in entries}):
        # the headline plot keeps a handful of lines; every policy (controls, oracle) is in its own plot
        plot_success(main, out / PLOT_PNG, title)
        plot_success(entries, out / PLOT_ALL_PNG, title.replace("success vs azimuth", "every policy"))
        paths += [out / PLOT_PNG, out / PLOT_ALL_PNG]
    else:
        plot_success(entries, out / PLOT_PNG, title)
        paths.append(out / PLOT_PNG)
    return paths

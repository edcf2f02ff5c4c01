"""The report of ``lpaf-reproduce``: ``summary.json`` and ``results.md`` from the outputs of the parts that ran.

Tables of success by azimuth group and per azimuth, of the paired-view offline error, of the paper's ablations
and of the random camera moves, and each finished part's provenance (commit, dirty flag, LeRobot version,
settings) read from its marker file (for data shared with ``--data-from``, the copy of the other folder's
markers taken when it was used). No number here is one the parts did not produce.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from lerobot_lpaf.envs.metaworld.tasks import task_list
from lerobot_lpaf.envs.pusht3d import SUCCESS_COVERAGE, initial_coverage
from lerobot_lpaf.tools.common.io import atomic_write_json, atomic_write_text
from lerobot_lpaf.tools.common.stats import wilson_interval
from lerobot_lpaf.tools.evaluate.grid import has_appearance_axis
from lerobot_lpaf.tools.evaluate.store import current_entries
from lerobot_lpaf.tools.experiments import provenance
from lerobot_lpaf.tools.experiments.parts import DONE, SHARED_DATA
from lerobot_lpaf.tools.experiments.per_task import per_task_markdown, per_task_success
from lerobot_lpaf.tools.experiments.plan import (
    APPEARANCE_MOVES,
    APPEARANCE_SET,
    EVAL_SEED_OFFSET,
    MOVE_SETS,
    MOVE_TITLES,
    Budget,
    budget_for,
    eval_seed_of,
    first_episode_seed,
    move_set,
    task_recipe,
)

TRAINING_AZIMUTHS = (-90, -45, 0, 45, 90)


def _rate(entries: list[dict]) -> str:
    """'61.0% [51.2, 70.0] (61/100)' over a set of sweep entries (pooled episodes)."""
    k = sum(e["n_success"] for e in entries)
    n = sum(e["n_episodes"] for e in entries)
    if n == 0:
        return "-"
    lo, hi = wilson_interval(k, n)
    return f"{100 * k / n:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] ({k}/{n})"


def coverage_table(
    entries: list[dict], labels: list[str], azimuths: list[float], untouched: float | None = None
) -> list[str]:
    """pusht3d: the mean over episodes of each episode's highest goal coverage, per azimuth and over all.

    The env's reward is coverage / 0.95 capped at 1, so an episode's max reward x 0.95 is its max coverage (a
    success, above 0.95, counts as 0.95). It separates policies where success is rare. ``untouched``: the mean
    coverage of the same episodes' blocks where they start (a policy that never moves the block), a last row."""
    md = [
        "",
        f"### Mean max goal coverage per azimuth (max reward x {SUCCESS_COVERAGE}; a success counts as "
        f"{SUCCESS_COVERAGE})",
        "",
        "| policy | mean over all | " + " | ".join(f"{a:+.0f}" for a in azimuths) + " |",
        "|---" * (len(azimuths) + 2) + "|",
    ]
    for lab in labels:
        by_az = {e["azimuth_deg"]: e for e in entries if e["label"] == lab}
        cov = {a: SUCCESS_COVERAGE * by_az[a]["mean_max_reward"] for a in azimuths if a in by_az}
        n = {a: by_az[a]["n_episodes"] for a in cov}
        mean = sum(cov[a] * n[a] for a in cov) / sum(n.values()) if cov else float("nan")
        md.append(
            f"| {lab} | {mean:.3f} | "
            + " | ".join(f"{cov[a]:.3f}" if a in cov else "-" for a in azimuths)
            + " |"
        )
    if untouched is not None:
        dashes = " | ".join(["-"] * len(azimuths))
        md.append(f"| block untouched (where it starts) | {untouched:.3f} | {dashes} |")
    return md


def summary_tables(
    sweep_res: dict,
    offline_res: dict | None,
    labels: list[str],
    coverage: bool = False,
    untouched: float | None = None,
) -> list[str]:
    """Markdown tables: success by group of azimuths, success per azimuth, (``coverage``: pusht3d's mean max
    goal coverage per azimuth, with the ``untouched`` row of :func:`coverage_table`), offline error per
    azimuth."""
    entries = [e for e in sweep_res["entries"] if e["label"] in labels]
    azimuths = sorted({e["azimuth_deg"] for e in entries})
    groups = {
        "reference view (0)": lambda a: a == 0,
        "mean over all": lambda a: True,
        "[0,30]": lambda a: abs(a) <= 30,
        "(30,60]": lambda a: 30 < abs(a) <= 60,
        "(60,90]": lambda a: 60 < abs(a) <= 90,
        "between training views": lambda a: a not in TRAINING_AZIMUTHS,
    }
    md = [
        "### Success rate (pooled episodes, 95% Wilson interval)",
        "",
        "| policy | " + " | ".join(groups) + " |",
        "|---" * (len(groups) + 1) + "|",
    ]
    for lab in labels:
        own = [e for e in entries if e["label"] == lab]
        md.append(
            f"| {lab} | "
            + " | ".join(_rate([e for e in own if f(e["azimuth_deg"])]) for f in groups.values())
            + " |"
        )
    md += [
        "",
        "### Success rate per azimuth",
        "",
        "| policy | " + " | ".join(f"{a:+.0f}" for a in azimuths) + " |",
        "|---" * (len(azimuths) + 1) + "|",
    ]
    for lab in labels:
        by_az = {e["azimuth_deg"]: e for e in entries if e["label"] == lab}
        md.append(
            f"| {lab} | "
            + " | ".join(f"{100 * by_az[a]['success_rate']:.0f}%" if a in by_az else "-" for a in azimuths)
            + " |"
        )
    if coverage:
        md += coverage_table(entries, labels, azimuths, untouched)
    if offline_res is None:
        return md
    off = offline_res["results"]
    off_az = sorted({float(a) for lab in labels if lab in off for a in off[lab]})
    md += [
        "",
        f"### Paired-view offline error (mean L2 over a {offline_res['horizon']}-step chunk, action units; "
        f"{offline_res['frames']} held-out frames)",
        "",
        "| policy | " + " | ".join(f"{a:+.0f}" for a in off_az) + " |",
        "|---" * (len(off_az) + 1) + "|",
    ]
    for lab in labels:
        if lab in off:
            md.append(f"| {lab} | " + " | ".join(f"{off[lab][f'{a:g}']['mean']:.1f}" for a in off_az) + " |")
    return md


# The paper's ablations (Tables 3-5 and the wrist study): variant name -> policy label, the first row the baseline.
ABLATION_TABLES = {
    "alignment loss": {"cos (lpaf_mlp)": "lpaf_mlp", "mse": "lpaf_mlp_mse"},
    "auxiliary views in stage 2": {"progressive (lpaf_mlp)": "lpaf_mlp", "one pass": "lpaf_mlp_onepass"},
    "policy in stage 3": {"trainable (lpaf_mlp)": "lpaf_mlp", "frozen": "lpaf_mlp_frozen"},
    "stage-3 learning rate": {"stage-3 config's (lpaf_mlp)": "lpaf_mlp", "stage 1's": "lpaf_mlp_s3lr"},
    "wrist camera": {
        "with (lpaf_mlp)": "lpaf_mlp",
        "without (lpaf_mlp)": "lpaf_mlp_nowrist",
        "with (reference)": "reference",
        "without (reference)": "reference_nowrist",
    },
    "alignment loss, warp": {"cos (lpaf_warp)": "lpaf_warp", "mse": "lpaf_warp_mse"},
    "auxiliary views in stage 2, warp": {
        "progressive (lpaf_warp)": "lpaf_warp",
        "one pass": "lpaf_warp_onepass",
    },
    "policy in stage 3, warp": {"trainable (lpaf_warp)": "lpaf_warp", "frozen": "lpaf_warp_frozen"},
    "synthetic turned views, warp": {"with (lpaf_warp)": "lpaf_warp", "without": "lpaf_warp_noaug"},
}


ABLATION_BASELINES = {
    "reference",
    "lpaf_mlp",
    "lpaf_warp",
}  # the main-comparison policies the ablations are compared with


def ablation_tables(sweep_res: dict, labels: list[str]) -> list[str]:
    """The paper-style ablation table: mean success over all azimuths (and the (60,90] bin) per variant."""
    rows = []
    for study, variants in ABLATION_TABLES.items():
        present = {name: lab for name, lab in variants.items() if lab in labels}
        if not set(present.values()) - ABLATION_BASELINES:  # none of this study's ablation runs was evaluated
            continue
        for name, lab in present.items():
            own = [e for e in sweep_res["entries"] if e["label"] == lab]
            far = [e for e in own if abs(e["azimuth_deg"]) > 60]
            rows.append(f"| {study} | {name} | {_rate(own)} | {_rate(far)} |")
    if not rows:
        return []
    return [
        "",
        "### Ablations (mean success over all azimuths, pooled episodes, 95% Wilson interval)",
        "",
        "| study | variant | mean over all | (60,90] |",
        "|---|---|---|---|",
        *rows,
    ]


def move_entries(out: Path, kind: str) -> list[dict] | None:
    """The current entries of the ``kind`` moves' store under ``out``, or None when not evaluated."""
    from lerobot_lpaf.tools.evaluate.store import REMOUNTS_JSON

    path = out / kind / REMOUNTS_JSON
    return current_entries(json.loads(path.read_text())["entries"]) if path.exists() else None


def move_results(entries: list[dict]) -> dict[str, dict]:
    """{policy: success, n, 95% interval} of one camera-move part's entries (:func:`move_entries`)."""
    from lerobot_lpaf.tools.evaluate.report import remount_summary

    rows = remount_summary(entries)
    return {
        r["label"]: {
            "success": r["success_rate"],
            "n": r["n_episodes"],
            "n_success": r["n_success"],
            "ci95_low": r["ci95_low"],
            "ci95_high": r["ci95_high"],
        }
        for r in rows
    }


def shared_data_of(out: Path) -> dict | None:
    """What ``out/data/SHARED_DATA`` says (``from``, ``path``, the shared datasets' ``markers``), or None when
    ``out`` uses its own recordings."""
    pointer = out / "data" / SHARED_DATA
    return json.loads(pointer.read_text()) if pointer.exists() else None


def _entry(recorded: dict) -> dict:
    code = recorded.get("code") or {"commit": "unrecorded", "dirty": None}
    return {**code, "settings": recorded.get("settings")}


def run_provenance(out: Path) -> dict[str, dict]:
    """{part: commit, dirty flag, LeRobot version, fingerprint and settings} of every finished part under ``out``
    (recordings ``data/<name>``, training runs ``train/<name>``, the sweep and the camera-move parts), read from
    their marker files.

    With data shared from another folder (``--data-from``) the ``data/<name>`` entries are that folder's
    recordings, each with ``from`` (the folder as given) in place of this folder's own (unused) data."""
    markers = {f"data/{p.parent.name}": p for p in sorted((out / "data").glob(f"*/{DONE}"))}
    markers |= {f"train/{p.parent.name}": p for p in sorted((out / "train").glob(f"*/{DONE}"))}
    markers |= {part: out / part / DONE for part in EVAL_SEED_OFFSET if (out / part / DONE).exists()}
    runs = {name: _entry(json.loads(marker.read_text())) for name, marker in markers.items()}
    shared = shared_data_of(out)
    if shared is not None:
        runs = {k: v for k, v in runs.items() if not k.startswith("data/")}
        runs = {
            **{name: {**_entry(m), "from": shared["from"]} for name, m in shared["markers"].items()},
            **runs,
        }
    return runs


def evaluated_seeds(out: Path) -> dict[str, int]:
    """{part: first episode seed} of the evaluation parts (sweep, remount, small_moves) finished under ``out``,
    as their markers recorded them."""
    seeds = {}
    for part in EVAL_SEED_OFFSET:
        marker = out / part / DONE
        if marker.exists():
            settings = json.loads(marker.read_text()).get("settings") or {}
            if "seed" in settings:
                seeds[part] = int(settings["seed"])
    return seeds


def data_line(out: Path, seed: int) -> str:
    """The report's sentence on where the training and probe data came from."""
    shared = shared_data_of(out)
    if shared is None:
        return f"Data recorded by this run (seed {seed}; probe seed {seed + 100_000})."
    settings = {name: (m.get("settings") or {}) for name, m in shared["markers"].items()}
    commit = str((shared["markers"]["data/train"].get("code") or {}).get("commit", "unrecorded"))[:7]
    return (
        f"Data shared from `{shared['from']}` (`--data-from`): recorded there with seed "
        f"{settings['data/train'].get('seed')} (probe seed {settings['data/probe'].get('seed')}, commit "
        f"{commit}), not by this run."
    )


def report(
    task: str,
    budget: str,
    out: Path,
    evaluate: dict[str, str],
    seed: int,
    ablations: str = "",
    landmark: bool | None = True,
    policies: str = "",
    budget_used: Budget | None = None,
    command_extra: str = "",
    eval_seed: int | None = None,
    base: str | None = None,
    target_color: str | None = None,
) -> Path:
    """summary.json + results.md from the outputs of the parts that ran (no number that they did not produce);
    the parts whose outputs are missing are named in both. ``eval_seed`` is ``--eval-seed`` (None: its default,
    ``seed`` + 200000); ``command_extra`` the command's other flags beyond the named arguments. The scene is
    named either way: ``landmark`` in summary.json, and ``--landmark`` / ``--no-landmark`` in the command
    (whatever the default is; ``landmark`` None: a task without one, no flag). A task without the appearance
    axis (metaworld_mv) does not list the appearance parts as missing: they do not apply to it."""
    sources = {"sweep": out / "sweep" / "results.json", "offline": out / "offline" / "offline_error.json"}
    missing = [part for part, path in sources.items() if not path.exists()]
    sweep_res = json.loads(sources["sweep"].read_text()) if "sweep" not in missing else {"entries": []}
    sweep_res["entries"] = current_entries(sweep_res["entries"])  # not a retrained policy's old checkpoint
    offline_res = json.loads(sources["offline"].read_text()) if "offline" not in missing else None
    moved = {kind: move_entries(out, kind) for kind in MOVE_SETS}
    move_res = {kind: None if entries is None else move_results(entries) for kind, entries in moved.items()}
    skipped = () if has_appearance_axis(task) else APPEARANCE_MOVES
    missing += [kind for kind, res in move_res.items() if res is None and kind not in skipped]
    timings = json.loads((out / "timings.json").read_text())
    code = provenance.code_state()
    commit = code["commit"][:7]
    b = budget_used or budget_for(task, budget)
    first_eval = eval_seed_of(seed, eval_seed)
    evaluated = evaluated_seeds(out)  # what the finished parts used, whatever this run's --eval-seed
    shared = shared_data_of(out)
    summary = {
        "task": task,
        "budget": budget,
        "budget_settings": asdict(b),
        "seed": seed,
        "eval_seed": evaluated.get("sweep", first_eval),
        "eval_seeds": evaluated,
        "data_from": None if shared is None else shared["from"],
        "commit": commit,
        "command": f"lpaf-reproduce --task {task} --budget {budget} --seed {seed}"
        + ("" if landmark is None else " --landmark" if landmark else " --no-landmark")
        + (f" --ablations {ablations}" if ablations else "")
        + (f" --policies {policies}" if policies else "")
        + command_extra,
        "landmark": landmark,
        "base": base,
        "target_color": target_color,
        "policies": evaluate,
        "code": code,
        "runs": run_provenance(out),
        "missing_parts": missing,
        "sweep": sweep_res,
        "offline": offline_res,
        **{kind: res for kind, res in move_res.items() if res is not None},
        "timings_s": timings,
    }
    tasks = task_list(task_recipe(task).metaworld_task or "")
    if len(tasks) > 1:  # a multi-task env: the outcomes split by task (episode seed s ran task s % n)
        summary["metaworld_tasks"] = tasks
        summary["per_task"] = per_task_success(sweep_res["entries"], moved, tasks)
    atomic_write_json(out / "summary.json", summary)
    md = [
        f"## {task}, budget `{budget}` (seed {seed}, commit {commit})",
        "",
        f"Command: `{summary['command']}`. {b.episodes} training episodes, {b.steps} gradient steps of batch "
        f"{b.batch_size} per policy, {b.sweep_episodes} episodes per viewpoint "
        f"(seeds {evaluated.get('sweep', first_eval)}+).",
        "",
    ]
    default = {part: first_episode_seed(part, seed) for part in evaluated}
    if shared is not None or evaluated != default:
        layouts = ", ".join(f"{part.replace('_', ' ')} {first}+" for part, first in evaluated.items())
        md += [
            data_line(out, seed)
            + (
                f" Evaluation episode seeds (layouts, set by --eval-seed): {layouts}."
                if evaluated != default
                else ""
            ),
            "",
        ]
    if missing:
        md += [f"Not in this report (their outputs are missing): {', '.join(missing)}.", ""]
    if sweep_res["entries"]:
        untouched = None
        if task == "pusht3d":  # the sweep's episode i starts from seed E + i at every azimuth
            first = evaluated.get("sweep", first_eval)
            untouched = float(np.mean([initial_coverage(first + i) for i in range(b.sweep_episodes)]))
        md += summary_tables(sweep_res, offline_res, list(evaluate), task == "pusht3d", untouched)
        md += ablation_tables(sweep_res, list(evaluate))
    for kind, res in move_res.items():
        if res is None:
            continue
        ranges = ", ".join(f"{k} {v}" for k, v in move_set(task, kind).items()) or "the reference pose"
        look = f"; appearance {APPEARANCE_SET}" if kind in APPEARANCE_MOVES else ""
        md += [
            "",
            f"### {MOVE_TITLES[kind][1].capitalize()}: camera {ranges}{look}",
            "",
            "| policy | success (95% Wilson interval) |",
            "|---|---|",
        ]
        md += [
            f"| {lab} | {100 * r['success']:.1f}% [{100 * r['ci95_low']:.1f}, {100 * r['ci95_high']:.1f}] "
            f"({r['n_success']}/{r['n']}) |"
            for lab, r in res.items()
        ]
    if "per_task" in summary:
        md += per_task_markdown(summary["per_task"], summary["metaworld_tasks"], list(evaluate))
    md += ["", "### Wall time (s)", "", "| part | seconds |", "|---|---|"]
    md += [f"| {k} | {v} |" for k, v in timings.items()]
    atomic_write_text(out / "results.md", "\n".join(md) + "\n")
    return out / "results.md"

"""Success per task of a multi-task env (metaworld_mv with several tasks: episode seed ``s`` ran task ``s % n``).

:func:`per_task_success` splits the per-episode outcomes of the evaluation parts of one lpaf-reproduce folder
(the store entries its report has read) by task (the reference view, the whole orbit, each camera-move part), :func:`per_task_markdown` makes the table of
one folder's results.md, and :func:`combine_per_task` averages the folders of several training seeds. A policy's
pooled success hides a task it never solves, and MetaWorld's tasks differ in how far their objects stand off the
table plane that the rectify fusion assumes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lerobot_lpaf.envs.metaworld.tasks import episode_task

# The breakdown's metrics -> how the table names them. ``reference_view``: the sweep's azimuth-0 cell.
METRICS = {
    "reference_view": "reference view",
    "sweep": "orbit",
    "remount": "random remounts",
    "small_moves": "small moves",
}


def _counts(entries: Sequence[dict], tasks: list[str]) -> dict[str, dict[str, dict[str, float]]]:
    """{label: {task: {n, n_success, success}}} of entries holding per-episode ``seeds`` and ``successes``."""
    tally: dict[str, dict[str, list[int]]] = {}
    for e in entries:
        own = tally.setdefault(e["label"], {t: [0, 0] for t in tasks})
        for seed, success in zip(e["seeds"], e["successes"], strict=True):
            cell = own[episode_task(tasks, int(seed))]
            cell[0] += 1
            cell[1] += int(bool(success))
    return {
        label: {t: {"n": n, "n_success": k, "success": k / n if n else None} for t, (n, k) in own.items()}
        for label, own in tally.items()
    }


def per_task_success(
    sweep_entries: Sequence[dict], move_entries: Mapping[str, Sequence[dict] | None], tasks: list[str]
) -> dict[str, dict[str, Any]]:
    """{metric: {policy: {task: {n, n_success, success}}}} of one folder's current sweep entries and camera-move
    entries (kind -> entries, None where the part did not run); a metric is absent when its part has no results."""
    result = {
        "reference_view": _counts([e for e in sweep_entries if e.get("azimuth_deg") == 0], tasks),
        "sweep": _counts(sweep_entries, tasks),
        **{kind: _counts(move_entries.get(kind) or [], tasks) for kind in ("remount", "small_moves")},
    }
    return {metric: counts for metric, counts in result.items() if counts}


FLOOR_NOTE = "the blind state-only floor of each task: examples/docs/metaworld_feasibility.md, 6.2"


def _table(
    title: str, per_task: dict[str, dict[str, Any]], tasks: list[str], policies: list[str], cell
) -> list[str]:
    """A per-task table: one row per policy and metric (those measured), one column per task, ``cell(value)``
    each task's text (value None where the task has no episode)."""
    md = ["", title, "", "| policy | metric | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 2) + "|"]
    for policy in policies:
        for metric, name in METRICS.items():
            row = per_task.get(metric, {}).get(policy)
            if row is not None:
                md.append(f"| {policy} | {name} | " + " | ".join(cell(row.get(t)) for t in tasks) + " |")
    return md


def per_task_markdown(
    per_task: dict[str, dict[str, Any]], tasks: list[str], policies: list[str]
) -> list[str]:
    """One folder's results.md table (:func:`per_task_success`'s counts): success and episodes per task."""

    def cell(c: dict | None) -> str:
        return "-" if c is None or c["success"] is None else f"{100 * c['success']:.0f}% ({c['n']})"

    title = f"### Success per task (episode seed s ran task s % {len(tasks)}; {FLOOR_NOTE})"
    return _table(title, per_task, tasks, policies, cell) if per_task else []


def combined_markdown(combined: dict[str, Any]) -> list[str]:
    """The combined results.md table (:func:`combine_per_task`'s means): the across-seed mean per task, the seeds'
    values in brackets; none for a single-task env."""
    per_task, tasks = combined.get("per_task"), combined.get("metaworld_tasks") or []
    if not per_task:
        return []

    def cell(c: dict | None) -> str:
        if c is None:
            return "-"
        return (
            f"{100 * c['mean_success']:.0f}% ("
            + ", ".join(f"{100 * v:.0f}" for v in c["per_seed"].values())
            + ")"
        )

    title = (
        f"### Success per task (episode seed s ran task s % {len(tasks)}; across-seed mean, the seeds' in "
        f"brackets; {FLOOR_NOTE})"
    )
    return _table(title, per_task, tasks, list(combined["policies"]), cell)


def combine_per_task(summaries: Sequence[dict]) -> dict[str, Any] | None:
    """Across seeds: {metric: {policy: {task: {mean_success, per_seed: {seed: success}}}}} from the seeds'
    summary.json ``per_task`` blocks (the mean over the seeds that have the cell); None when none has one."""
    have = [s for s in summaries if s.get("per_task")]
    if not have:
        return None
    out: dict[str, Any] = {}
    for s in have:
        for metric, by_policy in s["per_task"].items():
            for policy, by_task in by_policy.items():
                for task, cell in by_task.items():
                    if cell["success"] is None:
                        continue
                    slot = (
                        out.setdefault(metric, {}).setdefault(policy, {}).setdefault(task, {"per_seed": {}})
                    )
                    slot["per_seed"][str(s["seed"])] = cell["success"]
    for by_policy in out.values():
        for by_task in by_policy.values():
            for slot in by_task.values():
                slot["mean_success"] = float(np.mean(list(slot["per_seed"].values())))
    return out

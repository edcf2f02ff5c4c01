"""The project's stated targets, checked seed by seed on a combined summary (``lpaf-combine``).

Each target compares one policy's success on one metric (the orbit mean, a camera-move part) with a fixed
level, with another policy's plus a margin, or as a share of another policy's gain over a baseline. A target
holds when it holds at every training seed; :func:`check_targets` says per seed whether it held, with the
numbers, and :func:`targets_markdown` makes the table that results.md and the README's block carry, so that
"where it falls short" is generated from the same summary as the results.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

# Metric of a target -> how a table names it.
METRIC_NAMES = {
    "sweep": "orbit mean",
    "reference_view": "reference view",
    "remount": "random remounts",
    "small_moves": "small moves",
    "appearance": "appearance alone",
    "appearance_remount": "appearance + remounts",
}
SEEDS_ASKED = 3  # a target is claimed only at this many training seeds or more


@dataclass(frozen=True)
class Target:
    """``policy``'s success on ``metric`` (a key of :data:`METRIC_NAMES`) against a level or a baseline.

    - ``baseline`` None: success >= ``points`` / 100 (an absolute level, ``points`` in percent);
    - ``gain_of`` None: success >= ``baseline``'s success + ``points`` (points may be negative: "no worse than
      the baseline by more than ``-points``");
    - ``gain_of`` set: ``policy``'s gain over ``baseline`` >= ``share`` x ``gain_of``'s gain over ``baseline``.
    """

    issue: int  # the issue that set the target
    policy: str
    metric: str
    baseline: str | None = None
    points: float = 0.0
    gain_of: str | None = None
    share: float = 1.0

    @property
    def text(self) -> str:
        metric = METRIC_NAMES[self.metric]
        if self.baseline is None:
            return f"{self.policy} >= {self.points:g}% ({metric})"
        if self.gain_of is None:
            sign = "+" if self.points >= 0 else "-"
            return f"{self.policy} >= {self.baseline} {sign} {abs(self.points):g} points ({metric})"
        return f"{self.policy}'s gain over {self.baseline} >= {self.share:.0%} of {self.gain_of}'s ({metric})"

    @property
    def policies(self) -> tuple[str, ...]:
        return tuple(p for p in (self.policy, self.baseline, self.gain_of) if p is not None)


def _rect(metric: str, baseline: str | None = None, points: float = 0.0) -> Target:
    return Target(21, "lpaf_rect", metric, baseline, points)


# The targets of each task (issue 21: appearance and camera; issue 22: the augmentation controls, one camera).
TARGETS: dict[str, tuple[Target, ...]] = {
    "buttons3d": (
        _rect("appearance", "reference", -2),
        _rect("appearance_remount", "mixing", 10),
        _rect("appearance_remount", "lpaf_rect_oracle", -5),
        _rect("remount", None, 80),
        _rect("small_moves", "reference", -2),
        _rect("sweep", None, 95),
        *(
            Target(22, "lpaf_rect", metric, control, 10)
            for control in ("reference_aug", "mixing_aug")
            for metric in ("remount", "sweep")
        ),
        *(
            Target(22, "lpaf_rect_1cam", metric, "reference", gain_of="lpaf_rect", share=0.8)
            for metric in ("remount", "sweep")
        ),
    ),
    # Issue 25: the reference policy learns the tasks (success pooled over the four tasks' episodes, the same
    # number of each); the fusion beats mixing where the camera moved and costs nothing where it did not.
    "metaworld_mv": (
        Target(25, "reference", "reference_view", None, 60),
        Target(25, "lpaf_rect", "remount", "mixing", 10),
        Target(25, "lpaf_rect", "reference_view", "reference", -2),
    ),
}


def _success(entry: dict[str, Any] | None, metric: str) -> float | None:
    """A per-seed entry's mean success on ``metric`` (the sweep's is the entry's own), None if not measured."""
    if entry is None:
        return None
    block = entry if metric == "sweep" else entry.get(metric)
    return None if block is None or "mean_success" not in block else float(block["mean_success"])


def _check_seed(target: Target, per_seed: dict[str, Any]) -> dict[str, Any] | None:
    """Whether ``target`` held at one seed (``per_seed``: policy -> entry), with the numbers in percent; None
    where a policy it needs was not measured."""
    values = {p: _success(per_seed.get(p), target.metric) for p in target.policies}
    if any(v is None for v in values.values()):
        return None
    pct = {p: round(100 * v, 1) for p, v in values.items()}
    mine = 100 * values[target.policy]
    if target.baseline is None:
        need = target.points
    elif target.gain_of is None:
        need = 100 * values[target.baseline] + target.points
    else:
        base = 100 * values[target.baseline]
        need = base + target.share * (100 * values[target.gain_of] - base)
    return {"values": pct, "needed": round(need, 1), "met": bool(mine >= need - 1e-9)}


def with_reference_view(combined: dict[str, Any], seed: str) -> dict[str, Any]:
    """Seed ``seed``'s per-policy entries of ``combined``, each with a ``reference_view`` block: its success at
    the sweep's azimuth 0 (from ``per_azimuth``; absent where the sweep has no such cell)."""
    out = {}
    for policy, entry in combined["per_seed"][seed].items():
        rows = [
            r
            for r in combined.get("per_azimuth", {}).get(policy, [])
            if r.get("azimuth_deg") == 0 and seed in r.get("per_seed", {})
        ]
        extra = {"reference_view": {"mean_success": rows[0]["per_seed"][seed]}} if len(rows) == 1 else {}
        out[policy] = {**entry, **extra}
    return out


def check_targets(combined: dict[str, Any]) -> list[dict[str, Any]]:
    """Every target of ``combined``'s task whose policy was evaluated: its text, issue, the per-seed check
    (None: a policy it needs is missing at that seed) and the verdict: ``missed`` (at some seed), ``met`` (at
    every seed, :data:`SEEDS_ASKED` or more of them), ``met so far`` (at every seed, fewer than asked) or
    ``not measured``."""
    rows = []
    seeds = [str(s) for s in combined["seeds"]]
    per_seed = {s: with_reference_view(combined, s) for s in seeds}
    for target in TARGETS.get(combined["task"], ()):
        if not any(target.policy in per_seed[s] for s in seeds):
            continue
        checks = {s: _check_seed(target, per_seed[s]) for s in seeds}
        measured = [c for c in checks.values() if c is not None]
        if not measured:
            verdict = "not measured"
        elif not all(c["met"] for c in measured):
            verdict = "missed"
        else:
            verdict = "met" if len(measured) >= SEEDS_ASKED else "met so far"
        rows.append(
            {
                "issue": target.issue,
                "target": target.text,
                "per_seed": checks,
                "verdict": verdict,
                "seeds": seeds,
            }
        )
    return rows


def targets_markdown(rows: list[dict[str, Any]]) -> list[str]:
    """The targets table (a heading, the rule, one row per target), empty without targets."""
    if not rows:
        return []
    seeds = rows[0]["seeds"]

    def cell(check: dict[str, Any] | None) -> str:
        if check is None:
            return "-"
        mine = next(iter(check["values"].values()))
        return f"{'met' if check['met'] else '**missed**'}: {mine:.1f} vs {check['needed']:.1f}"

    return [
        "",
        f"### Targets (each asked at every one of {SEEDS_ASKED} training seeds; cell: the policy's success vs the "
        "level it needed, in percent)",
        "",
        "| target | issue | " + " | ".join(f"seed {s}" for s in seeds) + " | verdict |",
        "|---" * (len(seeds) + 3) + "|",
        *(
            f"| {r['target']} | {r['issue']} | "
            + " | ".join(cell(r["per_seed"][s]) for s in seeds)
            + f" | {r['verdict']} |"
            for r in rows
        ),
    ]


def missed_sentence(rows: list[dict[str, Any]]) -> str:
    """One sentence naming the missed targets (empty when none is missed), for the README's block."""
    missed = [r["target"] for r in rows if r["verdict"] == "missed"]
    if not missed:
        return ""
    return "Targets missed: " + "; ".join(missed) + "."

"""Reports of ``lpaf-sweep``: results.csv, the markdown table by |azimuth| bin, and the plots."""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path

from lerobot_lpaf.tools.io import atomic_write_text
from lerobot_lpaf.tools.stats import wilson_interval
from lerobot_lpaf.tools.sweep_plots import PLOT_PNG, plot_success

RESULTS_CSV = "results.csv"
TABLE_MD = "table.md"
# Closed upper bounds of the |azimuth| bins of the table: [0, 30], (30, 60], (60, 90].
AZIMUTH_BINS = ((0.0, 30.0), (30.0, 60.0), (60.0, 90.0))


CSV_COLUMNS = (
    "label",
    "policy_path",
    "env_type",
    "azimuth_deg",
    "elevation_deg",
    "n_episodes",
    "n_success",
    "success_rate",
    "ci95_low",
    "ci95_high",
    "mean_max_reward",
    "seed",
    "seeds",
)


def write_csv(entries: Sequence[dict], path: Path) -> None:
    rows = []
    for e in entries:
        row = {c: e[c] for c in CSV_COLUMNS if c != "seeds"}
        row["seeds"] = " ".join(str(s) for s in e["seeds"])
        rows.append(row)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(CSV_COLUMNS))
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def azimuth_bin(azimuth_deg: float) -> int | None:
    """Index of the |azimuth| bin ([0,30], (30,60], (60,90]) or None beyond 90 degrees."""
    a = abs(azimuth_deg)
    for i, (low, high) in enumerate(AZIMUTH_BINS):
        if (a >= low if i == 0 else a > low) and a <= high:
            return i
    return None


def _bin_name(i: int) -> str:
    low, high = AZIMUTH_BINS[i]
    return f"[{low:g}, {high:g}]" if i == 0 else f"({low:g}, {high:g}]"


def bin_table(entries: Sequence[dict]) -> list[dict]:
    """Pool episodes per (label, elevation, |azimuth| bin): rows with successes, episodes, rate, Wilson CI."""
    pooled: dict[tuple, list[int]] = {}
    order: list[tuple] = []
    for e in entries:
        b = azimuth_bin(e["azimuth_deg"])
        if b is None:
            continue
        k = (e["label"], e["elevation_deg"], b)
        if k not in pooled:
            pooled[k] = [0, 0, 0]
            order.append(k)
        pooled[k][0] += e["n_success"]
        pooled[k][1] += e["n_episodes"]
        pooled[k][2] += 1
    rows = []
    label_rank = {lab: i for i, lab in reversed(list(enumerate(k[0] for k in order)))}
    for k in sorted(order, key=lambda t: (label_rank[t[0]], t[1], t[2])):
        s, n, cells = pooled[k]
        low, high = wilson_interval(s, n)
        rows.append(
            {
                "label": k[0],
                "elevation_deg": k[1],
                "bin": _bin_name(k[2]),
                "n_viewpoints": cells,
                "n_episodes": n,
                "n_success": s,
                "success_rate": s / n if n else float("nan"),
                "ci95_low": low,
                "ci95_high": high,
            }
        )
    return rows


def markdown_table(entries: Sequence[dict], title: str) -> str:
    rows = bin_table(entries)
    several_elevations = len({r["elevation_deg"] for r in rows}) > 1
    head = ["policy"] + (["elevation"] if several_elevations else []) + ["\\|azimuth\\| bin", "viewpoints"]
    head += ["successes / episodes", "success rate", "95% Wilson CI"]
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["label"]] + ([f"{r['elevation_deg']:g}"] if several_elevations else [])
        cells += [r["bin"], str(r["n_viewpoints"]), f"{r['n_success']} / {r['n_episodes']}"]
        cells += [
            f"{100 * r['success_rate']:.1f}%",
            f"[{100 * r['ci95_low']:.1f}%, {100 * r['ci95_high']:.1f}%]",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def write_reports(entries: Sequence[dict], output_dir: Path, title: str) -> None:
    write_csv(entries, output_dir / RESULTS_CSV)
    atomic_write_text(output_dir / TABLE_MD, markdown_table(entries, title))
    if entries:
        plot_success(entries, output_dir / PLOT_PNG, title)

"""Reports of ``lpaf-sweep``: results.csv and the markdown table by |azimuth| bin for the viewpoint grid;
remounts.csv, remount_episodes.csv and remounts.md for the random remounts; the plots (``sweep_plots``)."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from pathlib import Path

from lerobot_lpaf.tools.common.io import atomic_write_text
from lerobot_lpaf.tools.common.stats import wilson_interval
from lerobot_lpaf.tools.evaluate.grid import APPEARANCE_DIMS, ENTRY_DIMS, dim_label, entry_value
from lerobot_lpaf.tools.evaluate.plots import (
    HEATMAP_PNG,
    PLOT_PNG,
    REMOUNT_HEATMAP_PNG,
    REMOUNT_PLOT_PNG,
    dimension_plot_name,
    plot_dimension,
    plot_heatmap,
    plot_success,
)

RESULTS_CSV = "results.csv"
TABLE_MD = "table.md"
REMOUNTS_CSV = "remounts.csv"
REMOUNT_EPISODES_CSV = "remount_episodes.csv"
REMOUNTS_MD = "remounts.md"
# Closed upper bounds of the |azimuth| bins of the table, over the full circle: [0, 30], (30, 60], ...
# (150, 180]. Azimuths are brought into [-180, 180] first (270 is -90).
AZIMUTH_BINS = tuple((float(lo), float(lo + 30)) for lo in range(0, 180, 30))

CSV_COLUMNS = (
    "label",
    "policy_path",
    "env_type",
    "azimuth_deg",
    "elevation_deg",
    "distance_m",
    "fovy_deg",
    "target_offset_x_m",
    "target_offset_y_m",
    "roll_deg",
    *APPEARANCE_DIMS,
    "n_episodes",
    "n_success",
    "success_rate",
    "ci95_low",
    "ci95_high",
    "mean_max_reward",
    "seed",
    "seeds",
)


def _write_csv_rows(path: Path, columns: Sequence[str], rows: Sequence[dict]) -> None:
    """CSV through a temp file and an atomic rename."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(columns))
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def _blank(value: float | None) -> float | str:
    return "" if value is None else value


def _appearance_cells(values: dict) -> dict:
    """CSV cells of the appearance dimensions (``n_distractors`` as an int; blank where unknown)."""
    out = {}
    for dim in APPEARANCE_DIMS:
        value = values.get(dim)
        out[dim] = "" if value is None else (int(value) if dim == "n_distractors" else float(value))
    return out


def write_csv(entries: Sequence[dict], path: Path) -> None:
    """results.csv: one row per grid entry; the appearance columns hold each cell's fixed appearance (an entry
    from before they existed: today's scene, or its ``--env.appearance.*``; per-episode draws are in the
    entry's ``appearances`` in results.json)."""
    rows = []
    for e in entries:
        row = {c: e.get(c, "") for c in CSV_COLUMNS if c != "seeds"}
        row["distance_m"], row["fovy_deg"], row["roll_deg"] = (
            _blank(e.get("distance_m")),
            _blank(e.get("fovy_deg")),
            _blank(e.get("roll_deg")),
        )
        row["target_offset_x_m"] = _blank(entry_value(e, "target_x_m"))
        row["target_offset_y_m"] = _blank(entry_value(e, "target_y_m"))
        row.update(_appearance_cells({dim: entry_value(e, dim) for dim in APPEARANCE_DIMS}))
        row["seeds"] = " ".join(str(s) for s in e["seeds"])
        rows.append(row)
    _write_csv_rows(path, CSV_COLUMNS, rows)


def wrap_azimuth(azimuth_deg: float) -> float:
    """The same azimuth in [-180, 180) (180 -> -180)."""
    return (azimuth_deg + 180.0) % 360.0 - 180.0


def azimuth_bin(azimuth_deg: float) -> int | None:
    """Index of the |azimuth| bin of ``AZIMUTH_BINS`` ([0,30], (30,60], ..., (150,180]), azimuth taken round
    the circle (270 is -90); None only for a non-finite azimuth."""
    if not math.isfinite(azimuth_deg):
        return None
    a = abs(wrap_azimuth(azimuth_deg))
    for i, (low, high) in enumerate(AZIMUTH_BINS):
        if (a >= low if i == 0 else a > low) and a <= high:
            return i
    return None


def _bin_name(i: int) -> str:
    low, high = AZIMUTH_BINS[i]
    return f"[{low:g}, {high:g}]" if i == 0 else f"({low:g}, {high:g}]"


def pose_group(entry: dict) -> tuple[float | None, ...]:
    """The entry's pose apart from the azimuth (elevation, distance, fovy, offset x, y, roll)."""
    return tuple(entry_value(entry, d) for d in ENTRY_DIMS[1:])


def varying_dims(groups: Sequence[tuple[float | None, ...]]) -> list[int]:
    """Indices (into ``ENTRY_DIMS[1:]``) of the dimensions that take several values among ``groups``."""
    return [i for i in range(len(ENTRY_DIMS) - 1) if len({g[i] for g in groups}) > 1]


def bin_table(entries: Sequence[dict]) -> list[dict]:
    """Pool episodes per (label, pose apart from azimuth, |azimuth| bin): rows with successes, episodes, rate,
    Wilson CI."""
    pooled: dict[tuple, list[int]] = {}
    order: list[tuple] = []
    for e in entries:
        b = azimuth_bin(e["azimuth_deg"])
        if b is None:
            continue
        k = (e["label"], pose_group(e), b)
        if k not in pooled:
            pooled[k] = [0, 0, 0]
            order.append(k)
        pooled[k][0] += e["n_success"]
        pooled[k][1] += e["n_episodes"]
        pooled[k][2] += 1
    rows = []
    label_rank = {lab: i for i, lab in reversed(list(enumerate(k[0] for k in order)))}

    def sort_key(t: tuple) -> tuple:
        return (label_rank[t[0]], tuple((v is None, v or 0.0) for v in t[1]), t[2])

    for k in sorted(order, key=sort_key):
        s, n, cells = pooled[k]
        low, high = wilson_interval(s, n)
        rows.append(
            {
                "label": k[0],
                "elevation_deg": k[1][0],
                "pose": dict(zip(ENTRY_DIMS[1:], k[1], strict=True)),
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


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:g}"


def _rate_cells(s: int, n: int, low: float, high: float) -> list[str]:
    return [
        f"{s} / {n}",
        f"{100 * s / n:.1f}%" if n else "-",
        f"[{100 * low:.1f}%, {100 * high:.1f}%]",
    ]


def markdown_table(entries: Sequence[dict], title: str) -> str:
    rows = bin_table(entries)
    shown = varying_dims([tuple(r["pose"].values()) for r in rows])
    dims = ENTRY_DIMS[1:]
    head = (
        ["policy"] + [dim_label(dims[i]).split(" (")[0] for i in shown] + ["\\|azimuth\\| bin", "viewpoints"]
    )
    head += ["successes / episodes", "success rate", "95% Wilson CI"]
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        values = list(r["pose"].values())
        cells = [r["label"]] + [_fmt(values[i]) for i in shown] + [r["bin"], str(r["n_viewpoints"])]
        cells += _rate_cells(r["n_success"], r["n_episodes"], r["ci95_low"], r["ci95_high"])
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    return "\n".join(lines)


def write_reports(entries: Sequence[dict], output_dir: Path, title: str) -> list[str]:
    """results.csv, table.md and the plots of the grid entries; returns the names of the files written."""
    write_csv(entries, output_dir / RESULTS_CSV)
    atomic_write_text(output_dir / TABLE_MD, markdown_table(entries, title))
    written = [RESULTS_CSV, TABLE_MD]
    if not entries:
        return written
    plot_success(entries, output_dir / PLOT_PNG, title)
    written.append(PLOT_PNG)
    for dim in ENTRY_DIMS[1:]:
        if len({entry_value(e, dim) for e in entries}) > 1:
            name = dimension_plot_name(dim)
            plot_dimension(entries, dim, output_dir / name, title)
            written.append(name)
    if len({e["azimuth_deg"] for e in entries}) > 1 and len({e["elevation_deg"] for e in entries}) > 1:
        plot_heatmap(entries, output_dir / HEATMAP_PNG, title)
        written.append(HEATMAP_PNG)
    return written


# ----------------------------------------------------------------------------------------------------------
# Random remounts
# ----------------------------------------------------------------------------------------------------------


def remount_summary(entries: Sequence[dict]) -> list[dict]:
    """Per policy: every remount episode of ``entries`` pooled (successes, episodes, rate, Wilson CI)."""
    pooled: dict[str, list[int]] = {}
    for e in entries:
        k = pooled.setdefault(e["label"], [0, 0, 0])
        k[0] += e["n_success"]
        k[1] += e["n_episodes"]
        k[2] += 1
    rows = []
    for label, (s, n, chunks) in pooled.items():
        low, high = wilson_interval(s, n)
        rows.append(
            {
                "label": label,
                "n_episodes": n,
                "n_success": s,
                "success_rate": s / n if n else float("nan"),
                "ci95_low": low,
                "ci95_high": high,
                "n_chunks": chunks,
            }
        )
    return rows


def remount_bins(entries: Sequence[dict], azimuth_step: float = 30.0, elevation_step: float | None = None):
    """Remount episodes pooled per policy and drawn-azimuth bin (and drawn-elevation bin): entries shaped like
    grid entries (bin centre as azimuth / elevation), for the plots."""
    pooled: dict[tuple, list[int]] = {}
    for e in entries:
        for pose, ok in zip(e["poses"], e["successes"], strict=True):
            az = wrap_azimuth(pose["azimuth_deg"])
            az_c = (math.floor(az / azimuth_step) + 0.5) * azimuth_step
            el = pose["elevation_deg"]
            el_c = el if elevation_step is None else (math.floor(el / elevation_step) + 0.5) * elevation_step
            k = pooled.setdefault((e["label"], az_c, None if elevation_step is None else el_c), [0, 0])
            k[0] += int(ok)
            k[1] += 1
    out = []
    for (label, az_c, el_c), (s, n) in pooled.items():
        low, high = wilson_interval(s, n)
        out.append(
            {
                "label": label,
                "azimuth_deg": az_c,
                "elevation_deg": el_c,
                "n_success": s,
                "n_episodes": n,
                "success_rate": s / n,
                "ci95_low": low,
                "ci95_high": high,
            }
        )
    return out


REMOUNT_CSV_COLUMNS = (
    "label",
    "n_episodes",
    "n_success",
    "success_rate",
    "ci95_low",
    "ci95_high",
    "ranges",
    "first_seed",
)
REMOUNT_EPISODE_COLUMNS = (
    "label",
    "seed",
    "success",
    "max_reward",
    "azimuth_deg",
    "elevation_deg",
    "distance_m",
    "fovy_deg",
    "target_offset_x_m",
    "target_offset_y_m",
    "roll_deg",
    *APPEARANCE_DIMS,
)


def remount_table(entries: Sequence[dict], title: str) -> str:
    lines = [
        f"# {title}",
        "",
        "| policy | successes / remount episodes | success rate | 95% Wilson CI |",
        "|---|---|---|---|",
    ]
    for r in remount_summary(entries):
        lines.append(
            "| "
            + " | ".join(
                [r["label"], *_rate_cells(r["n_success"], r["n_episodes"], r["ci95_low"], r["ci95_high"])]
            )
            + " |"
        )
    lines.append("")
    return "\n".join(lines)


def write_remount_reports(entries: Sequence[dict], output_dir: Path, title: str, ranges: dict) -> list[str]:
    """remounts.csv (one row per policy), remount_episodes.csv (one row per episode, its camera pose and the
    appearance it started with: drawn per episode with ``--appearance`` ranges, else the fixed one), remounts.md
    and the remount plots; returns the names of the files written."""
    first = {}
    for e in entries:
        first[e["label"]] = min(first.get(e["label"], e["start_seed"]), e["start_seed"])
    summary = [
        {**{c: r[c] for c in REMOUNT_CSV_COLUMNS[:6]}, "ranges": str(ranges), "first_seed": first[r["label"]]}
        for r in remount_summary(entries)
    ]
    _write_csv_rows(output_dir / REMOUNTS_CSV, REMOUNT_CSV_COLUMNS, summary)
    episodes = [
        {
            "label": e["label"],
            "seed": p["seed"],
            "success": int(ok),
            "max_reward": reward,
            **{k: p[k] for k in ("azimuth_deg", "elevation_deg", "distance_m", "fovy_deg", "roll_deg")},
            "target_offset_x_m": p["target_offset_m"][0],
            "target_offset_y_m": p["target_offset_m"][1],
            **_appearance_cells({**{dim: entry_value(e, dim) for dim in APPEARANCE_DIMS}, **looks}),
        }
        for e in entries
        for p, ok, reward, looks in zip(
            e["poses"],
            e["successes"],
            e["max_rewards"],
            e.get("appearances") or [{}] * len(e["poses"]),
            strict=True,
        )
    ]
    _write_csv_rows(output_dir / REMOUNT_EPISODES_CSV, REMOUNT_EPISODE_COLUMNS, episodes)
    atomic_write_text(output_dir / REMOUNTS_MD, remount_table(entries, title))
    written = [REMOUNTS_CSV, REMOUNT_EPISODES_CSV, REMOUNTS_MD]
    if entries and "azimuth_deg" in ranges:
        plot_success(remount_bins(entries), output_dir / REMOUNT_PLOT_PNG, f"{title}, by drawn azimuth")
        written.append(REMOUNT_PLOT_PNG)
        if "elevation_deg" in ranges:
            cells = remount_bins(entries, elevation_step=10.0)
            plot_heatmap(cells, output_dir / REMOUNT_HEATMAP_PNG, f"{title}, by drawn azimuth and elevation")
            written.append(REMOUNT_HEATMAP_PNG)
    return written

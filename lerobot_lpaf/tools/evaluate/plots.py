"""Plots of ``lpaf-sweep`` (matplotlib, Agg backend, written atomically).

- ``success_vs_azimuth.png``: success rate vs azimuth, one curve per policy (colour) and other pose settings
  (line style), shaded between each entry's ``ci95_low`` and ``ci95_high`` (lpaf-sweep's 95% Wilson intervals;
  lpaf-combine's layout-bootstrap intervals); the full circle [-180, 180] when the azimuths go past +-90.
- ``success_vs_<dimension>.png``: the same against each other dimension the grid sweeps (camera pose or
  appearance, e.g. ``success_vs_light_intensity.png``, ``success_vs_n_distractors.png``).
- ``heatmap_azimuth_elevation.png``: one panel per policy, success per (azimuth, elevation) cell in five
  distinct colours (20% steps), value written in each cell.
- ``remount_success_vs_azimuth.png`` / ``remount_heatmap_azimuth_elevation.png``: remount episodes binned by
  their drawn azimuth (30 degrees) / and elevation (10 degrees).

Legends and colour bars sit outside the axes, off the data.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from lerobot_lpaf.tools.common.io import atomic_save_figure
from lerobot_lpaf.tools.evaluate.grid import ENTRY_DIMS, axis_label, entry_value

PLOT_PNG = "success_vs_azimuth.png"
HEATMAP_PNG = "heatmap_azimuth_elevation.png"
REMOUNT_PLOT_PNG = "remount_success_vs_azimuth.png"
REMOUNT_HEATMAP_PNG = "remount_heatmap_azimuth_elevation.png"
# A handful of distinct colours (Okabe-Ito, colour-blind safe): one per policy, cycled beyond eight.
COLOURS = ("#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000")
LINESTYLES = ("-", "--", ":", "-.")
MARKERS = ("o", "s", "^", "D", "v")
# Heatmap: five success bands of 20 points, red (0-20%) to blue (80-100%).
HEATMAP_COLOURS = ("#D55E00", "#E69F00", "#F0E442", "#56B4E9", "#0072B2")

_SHORT = {
    "azimuth_deg": "az",
    "elevation_deg": "el",
    "distance_m": "d",
    "fovy_deg": "fovy",
    "target_x_m": "tx",
    "target_y_m": "ty",
    "roll_deg": "roll",
    "headlight_intensity": "headlight",
    "light_intensity": "light",
    "light_azimuth_deg": "light az",
    "light_elevation_deg": "light el",
    "n_distractors": "distractors",
}


def dimension_plot_name(dim: str) -> str:
    """File name of the success-vs-``dim`` plot, e.g. ``success_vs_distance_m.png``."""
    return f"success_vs_{dim}.png"


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:g}"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _curves(entries: Sequence[dict], x_dim: str) -> tuple[dict[tuple, list[dict]], list[str], list[int]]:
    """Entries per (label, the other pose dimensions); the labels in order; which other dims vary."""
    others = [d for d in ENTRY_DIMS if d != x_dim]
    curves: dict[tuple, list[dict]] = {}
    for e in entries:
        curves.setdefault((e["label"], tuple(entry_value(e, d) for d in others)), []).append(e)
    labels = list(dict.fromkeys(k[0] for k in curves))
    groups = [k[1] for k in curves]
    varying = [i for i in range(len(others)) if len({g[i] for g in groups}) > 1]
    return curves, labels, varying


def _plot_curves(entries: Sequence[dict], x_dim: str, path: Path, title: str, xlabel: str) -> None:
    plt = _pyplot()
    others = [d for d in ENTRY_DIMS if d != x_dim]
    curves, labels, varying = _curves(entries, x_dim)
    group_ids: dict[tuple, int] = {}
    fig, ax = plt.subplots(figsize=(8, 4), dpi=120)
    for (label, group), es in curves.items():
        es = sorted(es, key=lambda x: entry_value(x, x_dim))
        xs = [entry_value(x, x_dim) for x in es]
        colour = COLOURS[labels.index(label) % len(COLOURS)]
        gid = group_ids.setdefault(tuple(group[i] for i in varying), len(group_ids))
        name = label
        if varying:
            name += " (" + ", ".join(f"{_SHORT[others[i]]} {_fmt(group[i])}" for i in varying) + ")"
        ax.plot(
            xs,
            [100 * x["success_rate"] for x in es],
            color=colour,
            ls=LINESTYLES[gid % len(LINESTYLES)],
            marker=MARKERS[gid % len(MARKERS)],
            ms=3,
            label=name,
        )
        ax.fill_between(
            xs,
            [100 * x["ci95_low"] for x in es],
            [100 * x["ci95_high"] for x in es],
            color=colour,
            alpha=0.15,
            linewidth=0,
        )
    if x_dim == "azimuth_deg":
        ax.axvline(0.0, color="grey", lw=0.8, ls=":")
        if max(abs(entry_value(e, x_dim)) for e in entries) > 90:
            ax.set_xlim(-185, 185)
            ax.set_xticks(range(-180, 181, 45))
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False)
    fig.tight_layout()
    atomic_save_figure(fig, path, bbox_inches="tight")


def plot_success(entries: Sequence[dict], path: Path, title: str) -> None:
    """Success rate vs azimuth, one curve per (policy, other pose settings), shaded between the entries'
    ``ci95_low`` and ``ci95_high`` (Wilson intervals of lpaf-sweep's entries, bootstrap ones of lpaf-combine's)."""
    _plot_curves(entries, "azimuth_deg", path, title, "global camera azimuth (deg)")


def plot_dimension(entries: Sequence[dict], dim: str, path: Path, title: str) -> None:
    """Success rate vs dimension ``dim`` (e.g. ``distance_m``, ``light_intensity``), one curve per (policy,
    other settings)."""
    _plot_curves(
        [e for e in entries if entry_value(e, dim) is not None],
        dim,
        path,
        title,
        axis_label(dim),
    )


def plot_heatmap(entries: Sequence[dict], path: Path, title: str) -> None:
    """Success per (azimuth, elevation) cell, one panel per policy (episodes pooled over any other pose
    setting), in five distinct colours; the colour bar sits right of the panels."""
    import numpy as np
    from matplotlib.colors import BoundaryNorm, ListedColormap

    plt = _pyplot()
    labels = list(dict.fromkeys(e["label"] for e in entries))
    azimuths = sorted({float(e["azimuth_deg"]) for e in entries})
    elevations = sorted({float(e["elevation_deg"]) for e in entries})
    pooled: dict[tuple, list[int]] = {}
    for e in entries:
        k = pooled.setdefault((e["label"], float(e["azimuth_deg"]), float(e["elevation_deg"])), [0, 0])
        k[0] += e["n_success"]
        k[1] += e["n_episodes"]
    cmap = ListedColormap(HEATMAP_COLOURS).with_extremes(bad="#DDDDDD")  # grey: no episode in the cell
    norm = BoundaryNorm([0, 20, 40, 60, 80, 100.0001], cmap.N)
    width = min(4.0 + 0.45 * len(azimuths), 14.0)
    fig, axes = plt.subplots(
        len(labels),
        1,
        figsize=(width, 0.8 + (0.3 * len(elevations) + 1.0) * len(labels)),
        dpi=120,
        squeeze=False,
        layout="constrained",
    )
    image = None
    for ax, label in zip(axes[:, 0], labels, strict=True):
        grid = np.full((len(elevations), len(azimuths)), np.nan)
        for (lab, az, el), (s, n) in pooled.items():
            if lab == label and n:
                grid[elevations.index(el), azimuths.index(az)] = 100.0 * s / n
        image = ax.imshow(np.ma.masked_invalid(grid), cmap=cmap, norm=norm, aspect="auto", origin="lower")
        for (r, c), value in np.ndenumerate(grid):
            if not np.isnan(value):
                dark = value < 20 or value >= 80  # the darkest two bands
                ax.text(
                    c,
                    r,
                    f"{value:.0f}",
                    ha="center",
                    va="center",
                    fontsize=6,
                    color="white" if dark else "black",
                )
        rotation = 0 if len(azimuths) <= 13 else 90
        ax.set_xticks(range(len(azimuths)), [f"{a:g}" for a in azimuths], fontsize=6, rotation=rotation)
        ax.set_yticks(range(len(elevations)), [f"{e:g}" for e in elevations], fontsize=6)
        ax.set_ylabel("elevation (deg)", fontsize=7)
        ax.set_title(label, fontsize=8)
    axes[-1, 0].set_xlabel("azimuth (deg)", fontsize=7)
    fig.suptitle(title, fontsize=9)
    bar = fig.colorbar(
        image, ax=axes[:, 0].tolist(), location="right", pad=0.02, ticks=[0, 20, 40, 60, 80, 100]
    )
    bar.ax.tick_params(labelsize=7)
    bar.set_label("success rate (%)", fontsize=7)
    atomic_save_figure(fig, path)

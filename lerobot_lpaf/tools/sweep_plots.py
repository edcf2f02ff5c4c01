"""Plots of ``lpaf-sweep`` (matplotlib, Agg backend, written atomically)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from lerobot_lpaf.tools.io import atomic_save_figure

PLOT_PNG = "success_vs_azimuth.png"


def plot_success(entries: Sequence[dict], path: Path, title: str) -> None:
    """Success rate vs azimuth, one curve per (policy, elevation), shaded 95% Wilson intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves: dict[tuple, list[dict]] = {}
    for e in entries:
        curves.setdefault((e["label"], e["elevation_deg"]), []).append(e)
    several_elevations = len({k[1] for k in curves}) > 1
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    for (label, elevation), es in curves.items():
        es = sorted(es, key=lambda x: x["azimuth_deg"])
        az = [x["azimuth_deg"] for x in es]
        name = f"{label} (el {elevation:g})" if several_elevations else label
        (line,) = ax.plot(az, [100 * x["success_rate"] for x in es], marker="o", ms=3, label=name)
        ax.fill_between(
            az,
            [100 * x["ci95_low"] for x in es],
            [100 * x["ci95_high"] for x in es],
            color=line.get_color(),
            alpha=0.2,
            linewidth=0,
        )
    ax.axvline(0.0, color="grey", lw=0.8, ls=":")
    ax.set_xlabel("global camera azimuth (deg)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_save_figure(fig, path)

"""``lpaf-reproduce --publish``: the result data and plots of a run, copied next to the code, and its README block.

(``--ship``, the final checkpoints with model cards, lives in :mod:`.ship`.)
"""

from __future__ import annotations

import shutil
from pathlib import Path

from lerobot_lpaf.tools.experiment_plan import MOVE_SETS
from lerobot_lpaf.tools.io import atomic_write_text


def publish(out: Path, dest: Path, readme: Path | None) -> None:
    """Copy the result data and plots to ``dest`` (committed with the repo) and, with ``readme``, replace the
    README's results block of this folder (between ``<!-- RESULTS:<dest name>:START -->`` and
    ``<!-- RESULTS:<dest name>:END -->``, so that one README can show several runs) by results.md."""
    dest.mkdir(parents=True, exist_ok=True)
    copies = {
        "summary.json": out / "summary.json",
        "results.md": out / "results.md",
        "results.csv": out / "sweep" / "results.csv",
        "success_vs_azimuth.png": out / "sweep" / "success_vs_azimuth.png",
        "offline_error.png": out / "offline" / "offline_error.png",
        **{f"{kind}.csv": out / kind / "remounts.csv" for kind in MOVE_SETS},
        **{f"{kind}_episodes.csv": out / kind / "remount_episodes.csv" for kind in MOVE_SETS},
    }
    for name, src in copies.items():
        if src.exists():  # the parts that ran (results.md names the missing ones)
            shutil.copy2(src, dest / name)
    # <policy>/heatmap_frame_000000.png -> heatmap_<policy>_frame_000000.png
    figures = {
        f"heatmap_{src.parent.name}_{src.name.removeprefix('heatmap_')}": src
        for src in sorted((out / "heatmap").glob("*/heatmap_frame_*.png"))
    }
    for name, src in figures.items():
        shutil.copy2(src, dest / name)
    if readme is None:
        return
    text = readme.read_text()
    startm, endm = f"<!-- RESULTS:{dest.name}:START -->", f"<!-- RESULTS:{dest.name}:END -->"
    if startm not in text or endm not in text:
        raise ValueError(
            f"{readme} has no {startm} ... {endm} block to replace: add the two markers where the results of "
            f"{dest.name} should go"
        )
    rel = dest.resolve().relative_to(readme.resolve().parent)
    body = (out / "results.md").read_text().replace("## ", "### ", 1)
    heat = "".join(
        f"![latent similarity, {src.parent.name}]({rel}/{name})\n" for name, src in figures.items()
    )
    if heat:
        heat = (
            "\nLatent similarity between the reference view's tokens and each auxiliary view's tokens, without "
            "and with the fusion (held-out frame; `lpaf-heatmap`):\n\n" + heat
        )
    plots = "".join(
        f"![{alt}]({rel}/{name})\n"
        for name, alt in (
            ("success_vs_azimuth.png", "success vs azimuth"),
            ("offline_error.png", "offline error"),
        )
        if (dest / name).exists() and copies[name].exists()
    )
    block = f"{startm}\n{body}\n{plots}{heat}{endm}"
    atomic_write_text(readme, text[: text.index(startm)] + block + text[text.index(endm) + len(endm) :])

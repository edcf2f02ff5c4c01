"""``--publish`` of ``lpaf-reproduce`` and ``lpaf-combine``: the result data and plots of a run (or of several
seeds combined) copied next to the code, and its README block.

Both go through :func:`copy_results` and :func:`fill_readme_block` (the ``<!-- RESULTS:<name>:START/END -->``
block mechanism). (``--ship``, the final checkpoints with model cards, lives in :mod:`.ship`.)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from lerobot_lpaf.tools.common.io import atomic_write_text
from lerobot_lpaf.tools.common.portable import copy_portable, portable_text
from lerobot_lpaf.tools.experiments.plan import MOVE_SETS

HEATMAP_CAPTION = (
    "Latent similarity between the reference view's tokens and each auxiliary view's tokens, without "
    "and with the fusion (held-out frame; `lpaf-heatmap`):"
)
# A figure in a README block: (alt text, file name in the published folder).
Figure = tuple[str, str]


def copy_results(copies: Mapping[str, Path], dest: Path, run_dir: Path | None = None) -> list[str]:
    """Copy every source of ``copies`` (published file name -> source path) that exists into ``dest``, the text
    files with their absolute paths made relative to the repository or the run folder ``run_dir``
    (:func:`~lerobot_lpaf.tools.common.portable.portable_text`).

    Returns:
        the published names copied, in the order of ``copies`` (the others' parts did not run).
    """
    dest.mkdir(parents=True, exist_ok=True)
    copied = []
    for name, src in copies.items():
        if src.exists():
            copy_portable(src, dest / name, run_dir)
            copied.append(name)
    return copied


def fill_readme_block(
    readme: Path,
    dest: Path,
    results_md: Path,
    figures: Sequence[Figure] = (),
    captioned: Sequence[tuple[str, Sequence[Figure]]] = (),
) -> None:
    """Replace the README's results block of the published folder ``dest`` (between
    ``<!-- RESULTS:<dest name>:START -->`` and ``<!-- RESULTS:<dest name>:END -->``, so that one README can
    show several runs) by ``results_md`` (its first ``## `` heading demoted to ``### ``), then links to
    ``figures``, then each captioned group of figures (skipped when it has none). Links are relative to the
    README's folder.

    Raises:
        ValueError: the README has no such block, naming the two markers to add.
    """
    text = readme.read_text()
    startm, endm = f"<!-- RESULTS:{dest.name}:START -->", f"<!-- RESULTS:{dest.name}:END -->"
    if startm not in text or endm not in text:
        raise ValueError(
            f"{readme} has no {startm} ... {endm} block to replace: add the two markers where the results of "
            f"{dest.name} should go"
        )
    rel = dest.resolve().relative_to(readme.resolve().parent)

    def links(group: Sequence[Figure]) -> str:
        return "".join(f"![{alt}]({rel}/{name})\n" for alt, name in group)

    body = portable_text(results_md.read_text()).replace("## ", "### ", 1)
    extra = "".join(f"\n{caption}\n\n{links(group)}" for caption, group in captioned if group)
    block = f"{startm}\n{body}\n{links(figures)}{extra}{endm}"
    atomic_write_text(readme, text[: text.index(startm)] + block + text[text.index(endm) + len(endm) :])


def publish(out: Path, dest: Path, readme: Path | None) -> None:
    """Copy the result data and plots of the ``lpaf-reproduce`` folder ``out`` to ``dest`` (committed with the
    repo) and, with ``readme``, fill its README block (:func:`fill_readme_block`) with results.md, the plots
    and the latent-similarity heatmaps."""
    copies = {
        "summary.json": out / "summary.json",
        "results.md": out / "results.md",
        "results.csv": out / "sweep" / "results.csv",
        "success_vs_azimuth.png": out / "sweep" / "success_vs_azimuth.png",
        "offline_error.png": out / "offline" / "offline_error.png",
        **{f"{kind}.csv": out / kind / "remounts.csv" for kind in MOVE_SETS},
        **{f"{kind}_episodes.csv": out / kind / "remount_episodes.csv" for kind in MOVE_SETS},
    }
    copied = copy_results(copies, dest, out)  # the parts that ran (results.md names the missing ones)
    # <policy>/heatmap_frame_000000.png -> heatmap_<policy>_frame_000000.png
    heatmaps = {
        f"heatmap_{src.parent.name}_{src.name.removeprefix('heatmap_')}": src
        for src in sorted((out / "heatmap").glob("*/heatmap_frame_*.png"))
    }
    copy_results(heatmaps, dest, out)
    if readme is None:
        return
    plots = [
        (alt, name)
        for name, alt in (
            ("success_vs_azimuth.png", "success vs azimuth"),
            ("offline_error.png", "offline error"),
        )
        if name in copied
    ]
    heat = [(f"latent similarity, {src.parent.name}", name) for name, src in heatmaps.items()]
    fill_readme_block(readme, dest, out / "results.md", plots, [(HEATMAP_CAPTION, heat)])


def publish_combined(out: Path, dest: Path, readme: Path | None) -> None:
    """Copy the ``lpaf-combine`` outputs under ``out`` (summary.json, results.md, headline.md, the plot) to
    ``dest`` and, with ``readme``, fill its README block (:func:`fill_readme_block`) with headline.md (the
    one-table summary; results.md where there is none) and the plot."""
    names = (
        "summary.json",
        "results.md",
        "headline.md",
        "success_vs_azimuth.png",
        "success_vs_azimuth_all.png",
    )
    copied = copy_results({name: out / name for name in names}, dest, out)
    if readme is None:
        return
    figures = [
        ("success vs azimuth, mean over the training seeds", "success_vs_azimuth.png"),
        ("every policy, the controls and the oracle included", "success_vs_azimuth_all.png"),
    ]
    table = out / "headline.md" if (out / "headline.md").exists() else out / "results.md"
    fill_readme_block(readme, dest, table, [f for f in figures if f[1] in copied])

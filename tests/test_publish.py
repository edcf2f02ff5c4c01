"""``--publish`` of lpaf-reproduce through the block mechanism it shares with lpaf-combine
(:func:`experiment_publish.fill_readme_block`): the block it writes for a committed results folder is that
folder's results.md and plot, heatmaps go under their caption, and a README without the block is refused by
name."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from lerobot_lpaf.tools.experiments.publish import HEATMAP_CAPTION, publish

ROOT = Path(__file__).resolve().parents[1]
NAME = "buttons3d_landmark_07"


def _reproduce_folder(published: Path, out: Path) -> Path:
    """An lpaf-reproduce output folder holding what ``published`` was copied from."""
    layout = {
        "summary.json": "summary.json",
        "results.md": "results.md",
        "results.csv": "sweep/results.csv",
        "success_vs_azimuth.png": "sweep/success_vs_azimuth.png",
        "remount.csv": "remount/remounts.csv",
        "remount_episodes.csv": "remount/remount_episodes.csv",
        "small_moves.csv": "small_moves/remounts.csv",
        "small_moves_episodes.csv": "small_moves/remount_episodes.csv",
    }
    for name, rel in layout.items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(published / name, out / rel)
    return out


def _block(text: str, name: str) -> str:
    start, end = f"<!-- RESULTS:{name}:START -->", f"<!-- RESULTS:{name}:END -->"
    return text[text.index(start) : text.index(end) + len(end)]


def test_publish_rewrites_the_committed_results_block_unchanged(tmp_path):
    # The block that the README held for this run (it now lives in examples/docs/results.md's list of earlier
    # results): results.md, its first heading demoted, then the plot linked from the README's folder.
    results = (ROOT / "examples" / "results" / NAME / "results.md").read_text()
    committed = (
        f"<!-- RESULTS:{NAME}:START -->\n{results.replace('## ', '### ', 1)}\n"
        f"![success vs azimuth](examples/results/{NAME}/success_vs_azimuth.png)\n<!-- RESULTS:{NAME}:END -->"
    )
    out = _reproduce_folder(ROOT / "examples" / "results" / NAME, tmp_path / "run")
    readme = tmp_path / "README.md"
    readme.write_text(f"head\n<!-- RESULTS:{NAME}:START -->\nold\n<!-- RESULTS:{NAME}:END -->\ntail\n")
    dest = tmp_path / "examples" / "results" / NAME
    publish(out, dest, readme)
    assert _block(readme.read_text(), NAME) == _block(committed, NAME)
    assert readme.read_text().startswith("head\n") and readme.read_text().endswith("\ntail\n")
    assert (dest / "remount_episodes.csv").read_bytes() == (out / "remount/remount_episodes.csv").read_bytes()


def test_publish_puts_the_heatmaps_under_their_caption_and_names_a_missing_block(tmp_path):
    out = tmp_path / "run"
    (out / "heatmap" / "lpaf_mlp").mkdir(parents=True)
    (out / "heatmap" / "lpaf_mlp" / "heatmap_frame_000007.png").write_bytes(b"png")
    (out / "results.md").write_text("## title\n\nbody\n")
    readme = tmp_path / "README.md"
    readme.write_text("<!-- RESULTS:pub:START -->\n<!-- RESULTS:pub:END -->\n")
    publish(out, tmp_path / "pub", readme)
    assert readme.read_text() == (
        "<!-- RESULTS:pub:START -->\n### title\n\nbody\n\n"
        f"\n{HEATMAP_CAPTION}\n\n![latent similarity, lpaf_mlp](pub/heatmap_lpaf_mlp_frame_000007.png)\n"
        "<!-- RESULTS:pub:END -->\n"
    )
    assert (tmp_path / "pub" / "heatmap_lpaf_mlp_frame_000007.png").read_bytes() == b"png"
    readme.write_text("no block\n")
    with pytest.raises(ValueError, match=r"no <!-- RESULTS:pub:START --> \.\.\. <!-- RESULTS:pub:END -->"):
        publish(out, tmp_path / "pub", readme)


"""``--publish`` of lpaf-reproduce through the block mechanism it shares with lpaf-combine
(:func:`experiment_publish.fill_readme_block`): the block it writes for a committed results folder is that
folder's results.md and plot, heatmaps go under their caption, and a README without the block is refused by
name."""

from __future__ import annotations

import json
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


# ----------------------------------------------------------------------------------------------------------
# Nothing of the build machine in what ships or is published
# ----------------------------------------------------------------------------------------------------------
def test_portable_text_names_paths_relative_to_the_repository_or_the_run_folder(tmp_path):
    from lerobot_lpaf.paths import REPO_ROOT
    from lerobot_lpaf.tools.common.portable import absolute_paths, portable_text

    run = tmp_path / "exp1"
    text = (
        f'{{"root": "{REPO_ROOT}/runs/x/data/train", "ckpt": "{run}/train/ref/checkpoints/last", '
        f'"cache": "{Path.home()}/.cache/lerobot", "url": "https://huggingface.co/lerobot/act", "log": "/dev/null"}}'
    )
    # A checkpoint of another run, outside the repository and this run (another worktree's runs/ folder).
    other = "/srv/other-checkout/runs/seed1/train/ref/checkpoints/last"
    text = text[:-1] + f', "other": "{other}", "home_run": "{Path.home()}/x/runs/r2/train"}}'
    out = portable_text(text, run)
    assert '"other": "runs/seed1/train/ref/checkpoints/last"' in out
    assert '"home_run": "runs/r2/train"' in out
    assert '"root": "runs/x/data/train"' in out
    assert '"ckpt": "exp1/train/ref/checkpoints/last"' in out
    assert '"cache": "~/.cache/lerobot"' in out
    assert "https://huggingface.co/lerobot/act" in out and absolute_paths(out) == []


def test_publish_copies_text_results_without_absolute_paths(tmp_path):
    from lerobot_lpaf.tools.common.portable import absolute_paths
    from lerobot_lpaf.tools.experiments.publish import copy_results

    run = tmp_path / "runs" / "exp"
    run.mkdir(parents=True)
    (run / "summary.json").write_text(json.dumps({"commands": [f"lpaf-sweep --output-dir={run}/sweep"]}))
    (run / "results.csv").write_text(f"policy,path\nref,{run}/train/ref\n")
    copied = copy_results({n: run / n for n in ("summary.json", "results.csv")}, tmp_path / "pub", run)
    assert copied == ["summary.json", "results.csv"]
    for name in copied:
        text = (tmp_path / "pub" / name).read_text()
        assert absolute_paths(text) == [] and "exp/" in text, text


def test_nothing_under_examples_names_an_absolute_path():
    """Published results, shipped checkpoints (config.json, train_config.json, model cards), docs and scripts
    under examples/ and the README name no absolute path of the machine that made them."""
    import subprocess

    from lerobot_lpaf.paths import REPO_ROOT
    from lerobot_lpaf.tools.common.portable import absolute_paths

    tracked = subprocess.run(
        ["git", "ls-files", "examples", "README.md"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    suffixes = (".json", ".md", ".csv", ".txt", ".py", ".sh")
    files = [REPO_ROOT / f for f in tracked if f.endswith(suffixes)]
    assert any("checkpoints" in str(f) for f in files) and any("results" in str(f) for f in files)
    found = {str(f.relative_to(REPO_ROOT)): absolute_paths(f.read_text()) for f in files}
    assert {f: p for f, p in found.items() if p} == {}


@pytest.mark.parametrize(("image_size", "flag"), [(96, None), (64, "--env.image_size=64")])
def test_model_card_evaluates_at_the_runs_image_size(image_size, flag):
    """A checkpoint shipped from a run at another image size (lpaf-reproduce --image-size) gets a card whose
    lerobot-eval command renders at that size; at the envs' default the flag is left out."""
    from lerobot_lpaf.tools.experiments.ship import model_card

    summary = {"task": "pusht3d", "command": "lpaf-reproduce --task pusht3d", "landmark": True}
    card = model_card("reference", summary, {}, {}, "lpaf-reproduce --parts report", image_size)
    use = next(
        line for line in card.splitlines() if line.startswith("lerobot-eval --policy.path=<this folder>")
    )
    assert (flag in use) if flag else ("--env.image_size" not in use), use

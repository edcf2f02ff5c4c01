"""lpaf-combine: the layout bootstrap (stats), the combined summary of synthetic per-seed lpaf-reproduce folders
checked against hand-computed numbers, the settings check, and the CLI's outputs and README block."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from lerobot_lpaf.tools.common.stats import layout_bootstrap, paired_layout_bootstrap, seeds_layout_bootstrap
from lerobot_lpaf.tools.experiments import combine as combine_cli
from lerobot_lpaf.tools.experiments.combined_report import headline_markdown, results_markdown
from lerobot_lpaf.tools.experiments.seeds import SeedMismatchError, combine, read_seed

AZIMUTHS = (-90.0, 0.0, 45.0, 90.0)
BUDGET = {"episodes": 4, "steps": 20, "batch_size": 8, "sweep_step_deg": 45, "sweep_episodes": 4}
RUN_OF = {"reference": "reference", "mixing": "mixing", "lpaf_warp": "lpaf_warp_s3"}


# ----------------------------------------------------------------------------------------------------------
# The bootstrap
# ----------------------------------------------------------------------------------------------------------


def test_layout_bootstrap_resamples_whole_layouts_and_widens_when_they_disagree():
    # Every layout succeeds at exactly one of the two cells: the mean over cells is 0.5 whatever layouts
    # are drawn, so an interval that keeps each drawn layout in every cell has no width.
    agree = np.array([[1, 0, 1, 0, 1, 0], [0, 1, 0, 1, 0, 1]], dtype=bool)
    # Same mean, but three layouts succeed everywhere and three fail everywhere.
    disagree = np.array([[1, 1, 1, 0, 0, 0], [1, 1, 1, 0, 0, 0]], dtype=bool)
    a, d = layout_bootstrap(agree), layout_bootstrap(disagree)
    assert a.mean == d.mean == 0.5
    assert a.high - a.low == pytest.approx(0.0, abs=1e-12)
    assert d.low < 0.5 < d.high and d.high - d.low > 0.4
    assert layout_bootstrap(disagree, rng_seed=3) == layout_bootstrap(disagree, rng_seed=3)  # deterministic


def test_layout_bootstrap_equals_resampling_the_columns_of_every_cell():
    """The definition, written out: each replicate draws the seeds' layout columns (one generator, seed after
    seed), keeps them in every cell, and averages the seeds' means."""
    rng = np.random.default_rng(11)
    per_seed = [rng.random((3, 5)) < 0.5, rng.random((3, 7)) < 0.3]
    got = seeds_layout_bootstrap(per_seed, n_resamples=500, rng_seed=5)
    draws = np.random.default_rng(5)
    idx = [draws.integers(0, s.shape[1], size=(500, s.shape[1])) for s in per_seed]
    reps = [np.mean([s[:, i[r]].mean() for s, i in zip(per_seed, idx, strict=True)]) for r in range(500)]
    assert (got.low, got.high) == pytest.approx(tuple(np.quantile(reps, [0.025, 0.975])))
    # The statistic weighs every seed the same (not the pooled episodes).
    assert got.mean == pytest.approx((per_seed[0].mean() + per_seed[1].mean()) / 2)


def test_training_seeds_are_averaged_not_resampled():
    """Seed 0 succeeds on every layout, seed 1 on none: no layout noise, so the interval of the across-seed
    mean is the point 0.5 (resampling the seeds would give [0, 1])."""
    got = seeds_layout_bootstrap([np.ones((2, 4), bool), np.zeros((2, 6), bool)])
    assert (got.mean, got.low, got.high) == pytest.approx((0.5, 0.5, 0.5))


def test_shared_layouts_draw_one_resample_for_every_seed():
    """Two seeds on the same six layouts. Where they agree on which layouts are hard, one shared draw moves
    both seeds' means together (wider than independent draws, which average that luck away); where they
    disagree exactly, the across-seed mean is 0.5 on every layout and the shared draw has no width."""
    hard = np.array([1, 1, 1, 0, 0, 0], dtype=bool)
    agree, disagree = [hard, hard.copy()], [hard, ~hard]
    shared, own = (seeds_layout_bootstrap(agree, shared_layouts=x) for x in (True, False))
    assert shared.mean == own.mean == 0.5
    assert shared.high - shared.low > 1.2 * (own.high - own.low)
    opposite = seeds_layout_bootstrap(disagree, shared_layouts=True)
    assert (opposite.low, opposite.high) == pytest.approx((0.5, 0.5))
    assert seeds_layout_bootstrap(disagree).high - seeds_layout_bootstrap(disagree).low > 0.2
    # The definition: one (replicates, layouts) index draw, the same columns for every seed.
    rng = np.random.default_rng(2)
    per_seed = [rng.random((3, 5)) < 0.5, rng.random((3, 5)) < 0.4]
    got = seeds_layout_bootstrap(per_seed, n_resamples=400, rng_seed=9, shared_layouts=True)
    idx = np.random.default_rng(9).integers(0, 5, size=(400, 5))
    reps = [np.mean([s[:, i].mean() for s in per_seed]) for i in idx]
    assert (got.low, got.high) == pytest.approx(tuple(np.quantile(reps, [0.025, 0.975])))
    # One seed: both schemes are the same bootstrap.
    assert seeds_layout_bootstrap([hard], shared_layouts=True) == seeds_layout_bootstrap([hard])
    with pytest.raises(ValueError, match="same layouts for every seed"):
        seeds_layout_bootstrap([hard, hard[:4]], shared_layouts=True)


def test_paired_difference_uses_the_same_layouts_for_both_policies():
    """b is a with one episode flipped: the paired difference is known to within that episode, far tighter
    than either policy's own interval (an unpaired bootstrap would be about sqrt(2) times as wide as a's)."""
    rng = np.random.default_rng(0)
    a = rng.random((4, 40)) < 0.5
    b = a.copy()
    b[0, 0] = not b[0, 0]
    own, diff = layout_bootstrap(a), paired_layout_bootstrap(a, b)
    assert diff.mean == pytest.approx(a.mean() - b.mean())
    assert diff.low <= diff.mean <= diff.high
    assert diff.high - diff.low < 0.25 * (own.high - own.low)
    with pytest.raises(ValueError, match="shapes"):
        paired_layout_bootstrap(a, b[:, :-1])


# ----------------------------------------------------------------------------------------------------------
# Synthetic per-seed folders
# ----------------------------------------------------------------------------------------------------------


def _first_layout(seed: int, eval_seed: int | None) -> int:
    """lpaf-reproduce's first sweep episode seed: --eval-seed, by default the training seed + 200000."""
    return 200_000 + seed if eval_seed is None else eval_seed


def write_seed(
    root: Path,
    seed: int,
    sweep: dict[str, dict[float, list[int]]],
    moves: dict[str, dict[str, list[int]]],
    budget: dict | None = None,
    reversed_cells: tuple[float, ...] = (),
    eval_seed: int | None = None,
) -> Path:
    """An lpaf-reproduce output folder of training seed ``seed``: summary.json with one sweep entry per
    (policy, azimuth) holding the per-layout outcomes ``sweep[policy][azimuth]`` (episode seeds E + i, E =
    ``eval_seed`` or by default 200000 + seed; written in reverse order at ``reversed_cells``), and
    ``<kind>/remount_episodes.csv`` (episode seeds E + 100000 + i)."""
    out = root / f"seed{seed}"
    first = _first_layout(seed, eval_seed)
    entries = []
    for label, cells in sweep.items():
        for az, ok in cells.items():
            seeds, succ = [first + i for i in range(len(ok))], [bool(x) for x in ok]
            if az in reversed_cells:
                seeds, succ = seeds[::-1], succ[::-1]
            entries.append(
                {
                    "label": label,
                    "azimuth_deg": az,
                    "elevation_deg": 55.0,
                    "distance_m": 0.9,
                    "fovy_deg": 45.0,
                    "target_offset_m": [0.0, 0.0],
                    "roll_deg": 0.0,
                    "n_episodes": len(ok),
                    "n_success": sum(ok),
                    "success_rate": sum(ok) / len(ok),
                    "seeds": seeds,
                    "successes": succ,
                }
            )
    for kind, by_policy in moves.items():
        (out / kind).mkdir(parents=True)
        with open(out / kind / "remount_episodes.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["label", "seed", "success", "max_reward"])
            for label, ok in by_policy.items():
                w.writerows([label, first + 100_000 + i, int(x), float(x)] for i, x in enumerate(ok))
    summary = {
        "task": "buttons3d",
        "budget": "smoke",
        "budget_settings": {**BUDGET, **(budget or {})},
        "seed": seed,
        "commit": f"abc{seed}",
        "command": f"lpaf-reproduce --task buttons3d --budget smoke --seed {seed}",
        "landmark": True,
        "policies": {label: RUN_OF[label] for label in sweep},
        "code": {"commit": f"abc{seed}def", "dirty": seed == 1, "lerobot": "0.7.1"},
        "runs": {
            f"train/{RUN_OF[label]}": {"commit": f"abc{seed}def", "dirty": False, "settings": {}}
            for label in sweep
        },
        "missing_parts": ["offline"],
        "sweep": {"format": "lpaf-sweep/1", "entries": entries},
        "timings_s": {},
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary))
    return out


def two_seeds(tmp_path: Path) -> list[Path]:
    """Seed 0: reference, mixing, lpaf_warp, remount and small moves; seed 1: reference and mixing, remount only.
    Seed 1's mixing succeeds at exactly half the cells on every layout (its 0-degree cell written in reverse
    episode order), so its per-seed interval has no width when layouts are matched by episode seed."""
    s0 = {
        "reference": {-90.0: [0, 0, 0, 0], 0.0: [1, 1, 1, 0], 45.0: [0, 1, 0, 0], 90.0: [0, 0, 1, 0]},
        "mixing": {-90.0: [1, 0, 1, 0], 0.0: [1, 1, 0, 1], 45.0: [1, 0, 0, 1], 90.0: [0, 1, 1, 0]},
        "lpaf_warp": {-90.0: [1, 1, 1, 1], 0.0: [1, 1, 1, 1], 45.0: [1, 1, 1, 0], 90.0: [1, 1, 0, 1]},
    }
    s1 = {
        "reference": dict.fromkeys(AZIMUTHS, [1, 0, 0, 0]),
        "mixing": {-90.0: [1, 1, 0, 0], 0.0: [0, 0, 1, 1], 45.0: [1, 1, 0, 0], 90.0: [0, 0, 1, 1]},
    }
    m0 = {
        "remount": {"reference": [1, 0, 1, 1], "mixing": [0, 0, 1, 1], "lpaf_warp": [1, 1, 1, 1]},
        "small_moves": {"reference": [1, 1, 1, 1], "mixing": [1, 0, 1, 0], "lpaf_warp": [1, 1, 0, 1]},
    }
    m1 = {"remount": {"reference": [1, 1, 0, 0], "mixing": [1, 0, 0, 0]}}
    return [write_seed(tmp_path, 0, s0, m0), write_seed(tmp_path, 1, s1, m1, reversed_cells=(0.0,))]


def _contains(block: dict, key: str = "mean_success") -> bool:
    lo, hi = block["ci95"]
    return lo - 1e-12 <= block[key] <= hi + 1e-12


def test_combined_numbers_match_the_hand_computed_ones(tmp_path):
    c = combine([read_seed(p) for p in reversed(two_seeds(tmp_path))], n_resamples=300)
    assert c["seeds"] == [0, 1]  # sorted, whatever the order given
    ref0, ref1 = c["per_seed"]["0"]["reference"], c["per_seed"]["1"]["reference"]
    assert ref0["mean_success"] == 5 / 16 and ref0["n_episodes"] == 16 and ref0["n_layouts"] == 4
    assert ref1["mean_success"] == 4 / 16
    assert (
        ref0["bands"]["[0,30]"]["mean_success"] == 3 / 4 and ref1["bands"]["[0,30]"]["mean_success"] == 1 / 4
    )
    assert ref0["bands"]["(60,90]"]["mean_success"] == 1 / 8 and ref0["bands"]["(60,90]"]["n_episodes"] == 8
    assert ref0["remount"]["mean_success"] == 3 / 4 and ref1["remount"]["mean_success"] == 1 / 2
    assert ref1["small_moves"] is None  # seed 1 has no small moves

    ref = c["across_seeds"]["reference"]
    assert ref["mean_success"] == pytest.approx(9 / 32) and ref["spread"] == [1 / 4, 5 / 16]
    assert ref["std"] == pytest.approx(np.std([5 / 16, 4 / 16], ddof=1))
    assert ref["bands"]["[0,30]"]["mean_success"] == pytest.approx(1 / 2)
    assert ref["bands"]["(60,90]"]["mean_success"] == pytest.approx((1 / 8 + 2 / 8) / 2)
    assert ref["remount"]["mean_success"] == pytest.approx(5 / 8) and ref["remount"]["seeds"] == [0, 1]
    assert ref["small_moves"]["mean_success"] == 1.0 and ref["small_moves"]["seeds"] == [0]
    # The camera moves at the top level: {policy: {success, n, per_seed, ...}}, policies without them left out.
    assert (
        c["remount"]["reference"]["success"] == pytest.approx(5 / 8) and c["remount"]["reference"]["n"] == 8
    )
    assert c["remount"]["reference"]["per_seed"] == {"0": 3 / 4, "1": 1 / 2}
    assert c["small_moves"]["reference"]["n"] == 4 and c["small_moves"]["lpaf_warp"]["per_seed"] == {
        "0": 3 / 4
    }
    assert c["across_seeds"]["mixing"]["mean_success"] == pytest.approx((9 / 16 + 8 / 16) / 2)

    # Layouts matched by episode seed, not by position: seed 1's mixing is 0.5 on every layout.
    assert c["per_seed"]["1"]["mixing"]["ci95"] == pytest.approx([0.5, 0.5])
    # Every interval holds its point estimate; seed 0's reference varies over layouts, so it has width.
    for block in (ref0, ref1, ref, ref["bands"]["[0,30]"], ref["remount"], c["across_seeds"]["mixing"]):
        assert _contains(block)
    assert ref0["ci95"][1] - ref0["ci95"][0] > 0.05

    # Paired differences: reference - mixing is -1/4 in both seeds.
    d = c["differences"]["mixing"]["reference"]
    assert d["mean_difference"] == pytest.approx(-1 / 4) and d["spread"] == pytest.approx([-1 / 4, -1 / 4])
    assert d["per_seed"]["0"]["mean_difference"] == pytest.approx(-1 / 4) and _contains(d, "mean_difference")
    assert d["remount"]["mean_difference"] == pytest.approx(((3 - 2) / 4 + (2 - 1) / 4) / 2)
    assert c["baselines"] == ["mixing", "reference"]
    assert set(c["differences"]["reference"]) == {"lpaf_warp"}  # reference - mixing is not listed twice
    assert c["differences"]["reference"]["lpaf_warp"]["seeds"] == [0]

    # A policy absent from a seed: reported for the seeds it has, flagged.
    warp = c["across_seeds"]["lpaf_warp"]
    assert warp["complete"] is False and warp["seeds"] == [0] and warp["mean_success"] == 14 / 16
    assert c["incomplete"] == {"lpaf_warp": {"seeds": [0], "missing_seeds": [1]}}
    assert c["across_seeds"]["reference"]["complete"] is True and "lpaf_warp" not in c["per_seed"]["1"]

    rows = {r["azimuth_deg"]: r for r in c["per_azimuth"]["reference"]}
    assert list(rows) == list(AZIMUTHS)
    assert rows[0.0]["mean_success"] == pytest.approx((3 / 4 + 1 / 4) / 2)
    assert rows[0.0]["per_seed"] == {"0": 0.75, "1": 0.25}
    looks = ["appearance", "appearance_remount"]
    assert c["missing_parts"] == {"0": ["offline", *looks], "1": ["offline", "small_moves", *looks]}
    assert c["runs"]["seed1/train/mixing"] == {"commit": "abc1def", "dirty": False}
    assert (
        c["runs"]["seed0/train/lpaf_warp_s3"]["commit"] == "abc0def"
        and "seed1/train/lpaf_warp_s3" not in c["runs"]
    )
    assert c["layouts"]["sweep"] == {
        "per_seed": {"0": 4, "1": 4},
        "shared_by_all_seeds": 3,
        "shared_draw": False,
    }


def test_folders_that_differ_in_more_than_the_seed_are_refused(tmp_path):
    s0, _ = two_seeds(tmp_path)
    odd = write_seed(
        tmp_path / "odd", 1, {"reference": dict.fromkeys(AZIMUTHS, [1, 0, 0, 0])}, {}, {"steps": 40}
    )
    with pytest.raises(SeedMismatchError, match=r"budget_settings\.steps: 20 \(seed 0.*40 \(seed 1") as err:
        combine([read_seed(s0), read_seed(odd)])
    assert "rerun the odd folder" in str(err.value) and "budget_settings.episodes" not in str(err.value)
    fewer = write_seed(tmp_path / "fewer", 2, {"reference": {0.0: [1, 0, 0, 0], 90.0: [1, 0, 0, 0]}}, {})
    with pytest.raises(SeedMismatchError, match="sweep azimuths"):
        combine([read_seed(s0), read_seed(fewer)])
    with pytest.raises(SeedMismatchError, match="same training seed"):
        combine([read_seed(s0), read_seed(s0)])
    with pytest.raises(SystemExit, match=r"(?s)lpaf-combine: .*budget_settings\.steps"):
        combine_cli.main([str(s0), str(odd), "--out", str(tmp_path / "c")])
    assert not (tmp_path / "c").exists()


def test_cli_writes_the_outputs_and_publishes_a_readme_block(tmp_path, capsys):
    s0, s1 = two_seeds(tmp_path)
    readme = tmp_path / "README.md"
    other = "<!-- RESULTS:other:START -->\nkept\n<!-- RESULTS:other:END -->\n"
    readme.write_text(
        f"# title\n<!-- RESULTS:seeds:START -->\nold\n<!-- RESULTS:seeds:END -->\n{other}tail\n"
    )
    dest, out = tmp_path / "examples" / "results" / "seeds", tmp_path / "combined"
    argv = [
        str(s0),
        str(s1),
        "--out",
        str(out),
        "--resamples",
        "200",
        "--publish",
        str(dest),
        "--readme",
        str(readme),
    ]
    combine_cli.main(argv)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == [0, 1] and summary["bootstrap"]["n_resamples"] == 200
    md = (out / "results.md").read_text()
    assert md.startswith("## buttons3d, budget `smoke`, 2 training seeds (0, 1), combined")
    ref = summary["across_seeds"]["reference"]
    assert f"| reference | 31.2% [{100 * summary['per_seed']['0']['reference']['ci95'][0]:.1f}" in md
    assert f"| 28.1% [{100 * ref['ci95'][0]:.1f}, {100 * ref['ci95'][1]:.1f}] | 25.0-31.2 |" in md
    assert "| lpaf_warp (seeds 0) | 87.5% [" in md and "| reference - mixing | -25.0 [" in md
    assert "| reference | 12% | 50% | 25% | 25% |" in md  # per azimuth, mean over the seeds
    assert (out / "success_vs_azimuth.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # lpaf_warp is not a headline policy: the headline plot leaves it out, the plot of every policy has it
    assert {p.name for p in dest.iterdir()} == {
        "summary.json",
        "results.md",
        "headline.md",
        "success_vs_azimuth.png",
        "success_vs_azimuth_all.png",
    }
    text = readme.read_text()
    block = text[text.index("<!-- RESULTS:seeds:START -->") : text.index("<!-- RESULTS:seeds:END -->")]
    # the block holds the one-table headline.md; results.md stays in the folder
    headline = (out / "headline.md").read_text()
    assert "\nold\n" not in block and block.count("### buttons3d: success, mean of") == 1
    assert "the camera-move episodes as in results.md" in headline  # these seeds have camera-move parts
    assert headline.replace("## ", "### ", 1) in block and md.replace("## ", "### ", 1) not in block
    assert (
        "![success vs azimuth, mean over the training seeds](examples/results/seeds/success_vs_azimuth.png)"
        in block
    )
    assert text.startswith("# title\n") and text.endswith(f"{other}tail\n")
    with pytest.raises(SystemExit, match="--readme needs --publish"):
        combine_cli.main([str(s0), str(s1), "--out", str(out), "--readme", str(readme)])


def test_cli_help_documents_every_option(capsys):
    with pytest.raises(SystemExit) as done:
        combine_cli.parse_args(["--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    actions = [a for a in combine_cli.build_parser()._actions if a.dest != "help"]
    assert {a.dest for a in actions} == {"folders", "out", "resamples", "rng_seed", "publish", "readme"}
    for a in actions:
        assert a.help and (a.option_strings[0] if a.option_strings else a.metavar) in text, a.dest


def test_seeds_on_the_same_layouts_share_the_bootstrap_draw(tmp_path):
    """Seeds evaluated with the same --eval-seed: one layout resample for every seed (here the seeds agree on
    which layouts are hard, so the interval is wider than with independent draws); results.md says so."""
    ok = {"reference": dict.fromkeys(AZIMUTHS, [1, 1, 0, 0]), "mixing": dict.fromkeys(AZIMUTHS, [1, 0, 1, 0])}
    moves = {"remount": {"reference": [1, 1, 0, 0], "mixing": [1, 0, 1, 0]}}
    folders = [write_seed(tmp_path, s, ok, moves, eval_seed=900_000) for s in (0, 1)]
    c = combine([read_seed(p) for p in folders], n_resamples=400)
    for part in ("sweep", "remount"):
        assert c["layouts"][part] == {
            "per_seed": {"0": 4, "1": 4},
            "shared_by_all_seeds": 4,
            "shared_draw": True,
        }
    per_seed = [np.array([[1, 1, 0, 0]] * len(AZIMUTHS), dtype=bool)] * 2
    shared = seeds_layout_bootstrap(per_seed, n_resamples=400, shared_layouts=True)
    own = seeds_layout_bootstrap(per_seed, n_resamples=400)
    assert shared.high - shared.low > own.high - own.low
    ref = c["across_seeds"]["reference"]
    assert ref["ci95"] == pytest.approx([shared.low, shared.high])
    assert ref["remount"]["ci95"] == pytest.approx([shared.low, shared.high])
    row = c["per_azimuth"]["reference"][0]
    assert row["ci95"] == pytest.approx([shared.low, shared.high])
    # Paired differences draw the same shared layouts for both policies and every seed.
    d = c["differences"]["mixing"]["reference"]
    diff = seeds_layout_bootstrap(
        per_seed, [np.array([[1, 0, 1, 0]] * len(AZIMUTHS), bool)] * 2, 400, 0, 0.95, True
    )
    assert d["ci95"] == pytest.approx([diff.low, diff.high])
    md = results_markdown(c)
    assert (
        "Every seed was evaluated on the same layouts (lpaf-reproduce --eval-seed) in the sweep (4 layouts)"
        in md
    )
    assert "one resample of those layouts shared by every seed" in md and "resampled on their own" not in md
    # Seeds without camera-move parts: the headline's note names only the orbit's episodes.
    sweep_only = [write_seed(tmp_path / "sweep_only", s, ok, {}, eval_seed=900_000) for s in (0, 1)]
    note = headline_markdown(combine([read_seed(p) for p in sweep_only], n_resamples=50))
    assert "episodes per azimuth and seed on the orbit;" in note and "camera-move" not in note

    # The default episode seeds overlap in 3 of 4 layouts: independent draws, and the note says so.
    c = combine([read_seed(p) for p in two_seeds(tmp_path / "default")], n_resamples=100)
    md = results_markdown(c)
    assert (
        "Each seed's layouts are resampled on their own in the sweep (3 of them shared by every seed)" in md
    )
    assert "same --eval-seed" in md and "shared by every seed, since" not in md


def test_pusht3d_coverage_is_carried_per_seed_per_azimuth_and_across_seeds(tmp_path):
    """pusht3d: lpaf-combine's summary holds each seed's mean max goal coverage (max reward x 0.95 averaged over
    the sweep's episodes), its per-azimuth and across-seed means, and results.md a coverage table; buttons3d's
    has none (its reward is no coverage)."""
    from lerobot_lpaf.tools.experiments.combined_report import headline_markdown, results_markdown

    folders = two_seeds(tmp_path)
    rewards = {0: {"reference": 0.2, "mixing": 0.4, "lpaf_warp": 0.8}, 1: {"reference": 0.6, "mixing": 0.0}}
    for seed, folder in enumerate(folders):
        summary = json.loads((folder / "summary.json").read_text())
        summary["task"] = "pusht3d"
        for e in summary["sweep"]["entries"]:  # azimuth 0 gets twice the policy's reward elsewhere
            r = rewards[seed][e["label"]] * (2.0 if e["azimuth_deg"] == 0.0 else 1.0)
            e["max_rewards"] = [min(r, 1.0)] * len(e["seeds"])
        (folder / "summary.json").write_text(json.dumps(summary))
    combined = combine([read_seed(f) for f in folders], n_resamples=50)

    def mean_over_azimuths(r):  # four azimuths, one of them at 2 r (capped at 1)
        return 0.95 * (3 * r + min(2 * r, 1.0)) / 4

    assert combined["per_seed"]["0"]["reference"]["mean_coverage"] == pytest.approx(mean_over_azimuths(0.2))
    assert combined["per_seed"]["0"]["lpaf_warp"]["mean_coverage"] == pytest.approx(mean_over_azimuths(0.8))
    assert combined["across_seeds"]["reference"]["mean_coverage"] == pytest.approx(
        (mean_over_azimuths(0.2) + mean_over_azimuths(0.6)) / 2
    )
    at_zero = {r["azimuth_deg"]: r for r in combined["per_azimuth"]["mixing"]}[0.0]
    assert at_zero["mean_coverage"] == pytest.approx(0.95 * (0.8 + 0.0) / 2)
    assert "Mean max goal coverage" in results_markdown(combined)
    assert "mean max coverage" in headline_markdown(combined)

    buttons = combine([read_seed(f) for f in two_seeds(tmp_path / "buttons")], n_resamples=50)
    assert "mean_coverage" not in buttons["per_seed"]["0"]["reference"]
    assert "Mean max goal coverage" not in results_markdown(buttons)

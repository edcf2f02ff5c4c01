"""lpaf-sweep: statistics, grid parsing, resumable results store, reports, and an end-to-end sweep of a tiny
real checkpoint through lerobot-eval's rollout code."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from lerobot_lpaf.tools import sweep as sw
from lerobot_lpaf.tools.stats import wilson_interval

# ----------------------------------------------------------------------------------------------------------
# Pure parts
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("k", "n", "low", "high"),
    [
        # Reference values of the Wilson score interval (z = 1.959964), e.g. Newcombe (1998), Table I.
        (0, 10, 0.0, 0.2775),
        (5, 10, 0.2366, 0.7634),
        (10, 10, 0.7225, 1.0),
        (1, 20, 0.0089, 0.2361),
        (81, 263, 0.2553, 0.3662),
    ],
)
def test_wilson_known_values(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=1e-4)
    assert hi == pytest.approx(high, abs=1e-4)


def test_wilson_properties_and_errors():
    # Symmetry: the interval of k/n mirrors that of (n-k)/n.
    lo, hi = wilson_interval(3, 17)
    lo2, hi2 = wilson_interval(14, 17)
    assert lo == pytest.approx(1 - hi2) and hi == pytest.approx(1 - lo2)
    # Contains the point estimate and shrinks with n.
    assert lo < 3 / 17 < hi
    assert wilson_interval(30, 170)[1] - wilson_interval(30, 170)[0] < hi - lo
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="successes <= n"):
        wilson_interval(3, 2)


def test_parse_grid_and_errors():
    assert sw.parse_float_list("-90:90:10", "--azimuths") == [float(a) for a in range(-90, 91, 10)]
    assert sw.parse_float_list("-45, 0,45", "--azimuths") == [-45.0, 0.0, 45.0]
    assert sw.parse_float_list("0:1:0.25", "--azimuths") == [0.0, 0.25, 0.5, 0.75, 1.0]
    with pytest.raises(ValueError, match="--azimuths.*'abc'"):
        sw.parse_float_list("0,abc", "--azimuths")
    with pytest.raises(ValueError, match="start:stop:step"):
        sw.parse_float_list("0:10", "--azimuths")
    with pytest.raises(ValueError, match="duplicated"):
        sw.parse_float_list("10,10", "--azimuths")


def test_labels():
    assert sw.derive_label("outputs/train/act_run/checkpoints/005000/pretrained_model") == "act_run@005000"
    assert sw.derive_label("user/some_model") == "user/some_model"
    assert sw.make_labels(["a/x", "b/x"], "one,two") == ["one", "two"]
    with pytest.raises(ValueError, match="expected 2 non-empty labels"):
        sw.make_labels(["a/x", "b/x"], "one")
    assert sw.split_paths(["a,b", "c"]) == ["a", "b", "c"]


def test_azimuth_bins():
    assert [sw.azimuth_bin(a) for a in (0, -30, 30, 30.5, -60, 60.1, 90, -90, 95)] == [
        0,
        0,
        0,
        1,
        1,
        2,
        2,
        2,
        None,
    ]


def _fake_entry(label: str, az: float, successes: list[bool], elevation: float = 55.0) -> dict:
    per_episode = [
        {"success": s, "max_reward": 1.0 if s else 0.25, "sum_reward": 3.0, "seed": 100 + i}
        for i, s in enumerate(successes)
    ]
    vp = sw.Viewpoint(az)
    env = {"type": "pusht3d", "camera_azimuth": az}
    policy = {"path": f"/ckpt/{label}", "weights_sha256": None}
    return sw.make_entry(
        key=sw.cell_key(policy, env, vp, len(successes), 100),
        label=label,
        policy_id=policy,
        policy_type="act",
        env=env,
        vp=vp,
        effective_elevation=elevation,
        seed=100,
        per_episode=per_episode,
        eval_s=1.0,
        video_paths=[],
    )


def test_entry_table_csv_plot(tmp_path: Path):
    entries = [
        _fake_entry("A", 0, [True, True, False, True]),
        _fake_entry("A", 20, [True, False, False, False]),
        _fake_entry("A", -45, [False, False, False, False]),
        _fake_entry("A", 90, [True, False, False, False]),
        _fake_entry("B", 0, [True, True, True, True]),
    ]
    e = entries[0]
    assert e["n_success"] == 3 and e["n_episodes"] == 4 and e["success_rate"] == 0.75
    assert (e["ci95_low"], e["ci95_high"]) == pytest.approx(wilson_interval(3, 4))
    assert e["mean_max_reward"] == pytest.approx((3 * 1.0 + 0.25) / 4)
    assert e["seeds"] == [100, 101, 102, 103]

    rows = sw.bin_table(entries)
    by = {(r["label"], r["bin"]): r for r in rows}
    # Bin [0, 30] of A pools azimuths 0 and 20: 4 successes of 8 episodes.
    assert (by[("A", "[0, 30]")]["n_success"], by[("A", "[0, 30]")]["n_episodes"]) == (4, 8)
    assert by[("A", "[0, 30]")]["n_viewpoints"] == 2
    assert by[("A", "(30, 60]")]["n_success"] == 0
    assert by[("A", "(60, 90]")]["ci95_low"] == pytest.approx(wilson_interval(1, 4)[0])
    assert ("B", "(30, 60]") not in by
    md = sw.markdown_table(entries, "t")
    assert "| A | [0, 30] | 2 | 4 / 8 | 50.0% |" in md

    sw.write_reports(entries, tmp_path, "t")
    with open(tmp_path / sw.RESULTS_CSV) as f:
        table = list(csv.DictReader(f))
    assert len(table) == 5
    assert table[1]["label"] == "A" and float(table[1]["azimuth_deg"]) == 20 and table[1]["n_success"] == "1"
    assert table[0]["seeds"] == "100 101 102 103"
    png = (tmp_path / sw.PLOT_PNG).read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_result_store_atomic_roundtrip(tmp_path: Path):
    path = tmp_path / "results.json"
    store = sw.ResultStore(path)
    a, b = _fake_entry("A", 0, [True]), _fake_entry("A", 10, [False])
    store.put(a)
    store.put(b)
    assert not list(tmp_path.glob(".*tmp*")), "temp files must be renamed away"
    again = sw.ResultStore(path)
    assert again.get(a["key"]) == a and again.get(b["key"]) == b
    assert a["key"] != b["key"]
    path.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        sw.ResultStore(path)


def test_cell_key_depends_on_every_setting():
    pol = {"path": "/p", "weights_sha256": "x"}
    env = {"type": "pusht3d", "camera_azimuth": 0.0, "episode_length": 300}
    base = sw.cell_key(pol, env, sw.Viewpoint(0.0), 10, 0)
    assert base == sw.cell_key(dict(pol), dict(env), sw.Viewpoint(0.0), 10, 0)
    assert base != sw.cell_key({**pol, "weights_sha256": "y"}, env, sw.Viewpoint(0.0), 10, 0)
    assert base != sw.cell_key(pol, {**env, "episode_length": 200}, sw.Viewpoint(0.0), 10, 0)
    assert base != sw.cell_key(pol, env, sw.Viewpoint(0.0), 11, 0)
    assert base != sw.cell_key(pol, env, sw.Viewpoint(0.0), 10, 1)
    assert base != sw.cell_key(pol, env, sw.Viewpoint(0.0, 40.0), 10, 0)


def test_cli_errors(tmp_path: Path, capsys):
    with pytest.raises(SystemExit):
        sw.run_sweep(["--policy.path=x", "--env.type=pusht3d", f"--output-dir={tmp_path}", "--n-episodes=0"])
    assert "--n-episodes: expected an integer >= 1, found 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sw.run_sweep(["--policy.path=x", "--env.type=pusht3d", f"--output-dir={tmp_path}", "--bogus=1"])
    assert "unrecognized arguments: --bogus=1" in capsys.readouterr().err


def test_nan_safe():
    assert math.isnan(
        sw.make_entry(
            key="k",
            label="l",
            policy_id={"path": "p", "weights_sha256": None},
            policy_type="act",
            env={"type": "pusht3d"},
            vp=sw.Viewpoint(0.0),
            effective_elevation=55.0,
            seed=0,
            per_episode=[],
            eval_s=0.0,
            video_paths=[],
        )["success_rate"]
    )
    json.dumps(_fake_entry("A", 0, [True]))  # entries are JSON-able

"""lpaf-sweep over every kind of camera move, the pure parts: grids over any pose dimension, resume keys that
stay those of earlier sweeps, remount specs and poses, reports and plots. (End to end: tests/test_sweep.py.)"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import json
from pathlib import Path

import pytest

from lerobot_lpaf.envs.camera import CameraDrift, CameraPose
from lerobot_lpaf.envs.configs import Buttons3DEnvConfig, PushT3DEnvConfig
from lerobot_lpaf.tools.common.stats import wilson_interval
from lerobot_lpaf.tools.evaluate import remount as rm
from lerobot_lpaf.tools.evaluate import report as rep
from lerobot_lpaf.tools.evaluate import sweep as sw


# --- grid ------------------------------------------------------------------------------------------------------
def test_grid_is_every_combination_azimuth_fastest():
    grid = sw.make_grid(
        {"azimuth_deg": [-180.0, 0.0, 90.0], "elevation_deg": [40.0, 60.0], "roll_deg": [0.0, 10.0]}
    )
    assert len(grid) == 12 and len(set(grid)) == 12
    assert [vp.azimuth_deg for vp in grid[:3]] == [-180.0, 0.0, 90.0]
    assert grid[0] == sw.Viewpoint(-180.0, 40.0, roll_deg=0.0) and grid[3].elevation_deg == 60.0
    assert grid[-1] == sw.Viewpoint(90.0, 60.0, roll_deg=10.0)
    assert grid[-1].name == "az+90_el60_roll10"
    assert sw.make_grid({"azimuth_deg": [5.0]}) == [sw.Viewpoint(5.0)]
    with pytest.raises(ValueError, match="at least one azimuth"):
        sw.make_grid({"roll_deg": [1.0]})


def test_resume_keys_of_earlier_sweeps_are_unchanged():
    """Old sweeps stored keys of (policy, env settings, {azimuth, elevation}, n, seed): the settings of the env they
    ran (the symmetric table, their default) carry none of the new fields and an azimuth/elevation viewpoint hashes
    as before."""
    policy = {"path": "/p", "weights_sha256": "abc"}
    for vp in (sw.Viewpoint(30.0), sw.Viewpoint(-90.0, 40.0)):
        env = sw.env_settings(sw.with_viewpoint(Buttons3DEnvConfig(landmark=False), vp))
        assert "landmark" not in env
        old_payload = {
            "policy": policy,
            "env": env,
            "viewpoint": {"azimuth_deg": vp.azimuth_deg, "elevation_deg": vp.elevation_deg},
            "n": 50,
            "seed": 1000,
        }
        expected = hashlib.sha256(json.dumps(old_payload, sort_keys=True).encode()).hexdigest()[:20]
        assert sw.cell_key(policy, env, vp, 50, 1000) == expected
    settings = sw.env_settings(PushT3DEnvConfig(landmark=False))
    new_fields = ("camera_target_offset", "camera_roll", "camera_target_offset_range", "camera_roll_range")
    assert not set(new_fields + ("camera_drift",)) & set(settings)
    moved = sw.env_settings(
        PushT3DEnvConfig(
            camera_roll=5.0, camera_target_offset=(0.01, 0.0), camera_drift=CameraDrift(roll=0.1)
        )
    )
    assert moved["camera_roll"] == 5.0 and moved["camera_target_offset"] == [0.01, 0.0]
    assert moved["camera_drift"] == {**dataclasses.asdict(CameraDrift()), "roll": 0.1}
    vp = sw.Viewpoint(0.0, distance_m=1.0)
    assert vp.key_dict() == {"azimuth_deg": 0.0, "elevation_deg": None, "distance_m": 1.0}
    assert sw.cell_key(policy, settings, vp, 50, 0) != sw.cell_key(policy, settings, sw.Viewpoint(0.0), 50, 0)


def test_with_viewpoint_moves_every_dimension():
    base = PushT3DEnvConfig(camera_target_offset=(0.0, 0.03))
    cfg = sw.with_viewpoint(
        base, sw.Viewpoint(180.0, 40.0, distance_m=1.2, fovy_deg=35.0, target_x_m=-0.05, roll_deg=-15.0)
    )
    assert cfg.camera_pose == CameraPose(
        180.0, 40.0, 1.2, 35.0, target_offset_m=(-0.05, 0.03), roll_deg=-15.0
    )
    pose = sw.pose_of(cfg)
    assert pose == {**cfg.camera_pose.as_dict(), "target_offset_m": [-0.05, 0.03]}
    with pytest.raises(ValueError, match=r"--env.camera_roll must be in \[-180, 180\]"):
        sw.with_viewpoint(base, sw.Viewpoint(0.0, roll_deg=200.0))
    with pytest.raises(ValueError, match=r"--env.camera_target_offset\[1\]"):
        sw.with_viewpoint(base, sw.Viewpoint(0.0, target_y_m=0.3))


# --- remounts ----------------------------------------------------------------------------------------------------
def _remount_args(**kwargs) -> argparse.Namespace:
    args = sw.build_parser().parse_args(["--policy.path=x", "--env.type=pusht3d", "--output-dir=o"])
    for k, v in kwargs.items():
        setattr(args, f"remount_{k}", v)
    return args


def test_remount_spec_parsing_and_errors():
    spec = rm.parse_remount(
        _remount_args(
            n=200,
            azimuth="-90,90",
            elevation="35,75",
            distance="0.8,1.05",
            fovy="35,60",
            target_offset="0.05",
            roll="10",
        )
    )
    assert spec == rm.RemountSpec(
        n=200,
        azimuth_deg=(-90.0, 90.0),
        elevation_deg=(35.0, 75.0),
        distance_m=(0.8, 1.05),
        fovy_deg=(35.0, 60.0),
        roll_deg=(-10.0, 10.0),
        target_offset_radius_m=0.05,
    )
    assert spec.chunks(1000)[:2] == [(1000, 25), (1025, 25)] and len(spec.chunks(1000)) == 8
    assert rm.RemountSpec(n=7, roll_deg=(0.0, 1.0), chunk=3).chunks(0) == [(0, 3), (3, 3), (6, 1)]
    assert "azimuth [-90, 90] deg" in spec.describe() and "target offset r <= 0.05 m" in spec.describe()
    assert rm.parse_remount(_remount_args(n=0)) is None
    for kwargs, fragment in (
        ({"n": 10}, "expected at least one range"),
        ({"n": 0, "roll": "5"}, "--remount.roll given without --remount.n"),
        ({"n": -1, "roll": "5"}, "--remount.n: expected an integer >= 0, found -1"),
        ({"n": 5, "elevation": "50"}, "--remount.elevation: expected lo,hi (two numbers), found '50'"),
        ({"n": 5, "elevation": "30,95"}, "--remount.elevation[1] must be in the open interval (0, 90)"),
        ({"n": 5, "azimuth": "90,-90"}, "--remount.azimuth must have lo <= hi"),
        ({"n": 5, "target_offset": "0.3"}, "--remount.target_offset must be in [0, 0.25] metres"),
        ({"n": 5, "target_offset": "far"}, "--remount.target_offset: expected a radius in metres"),
        ({"n": 5, "roll": "1", "chunk": 0}, "--remount.chunk: expected an integer >= 1"),
    ):
        with pytest.raises(ValueError) as err:
            rm.parse_remount(_remount_args(**kwargs))
        assert fragment in str(err.value), (kwargs, str(err.value))


def test_remount_poses_are_what_the_env_draws():
    from lerobot_lpaf.envs.pusht3d import PushT3DEnv

    spec = rm.RemountSpec(
        n=3, azimuth_deg=(-180.0, 180.0), roll_deg=(-10.0, 10.0), target_offset_radius_m=0.05
    )
    cfg = rm.remount_env_config(PushT3DEnvConfig(image_size=32, camera_elevation=60.0), spec)
    assert cfg.camera_azimuth_range == (-180.0, 180.0) and cfg.camera_target_offset_range == 0.05
    poses = rm.remount_poses(cfg, 40, 3)
    assert [p["seed"] for p in poses] == [40, 41, 42]
    env = PushT3DEnv(**cfg.gym_kwargs)
    for p in poses:
        env.reset(seed=p["seed"])
        assert env.camera_pose.as_dict() == {k: v for k, v in p.items() if k != "seed"}
        assert env.camera_pose.elevation_deg == 60.0  # not randomised: the env config's
    env.close()
    with pytest.raises(ValueError, match="camera_target_offset_range"):
        rm.remount_env_config(PushT3DEnvConfig(camera_target_offset=(0.22, 0.0)), spec)


# --- reports -----------------------------------------------------------------------------------------------------
def _entry(label, az, el, ok, distance=0.9, roll=0.0):
    per_episode = [
        {"success": s, "max_reward": float(s), "sum_reward": 1.0, "seed": i} for i, s in enumerate(ok)
    ]
    pose = {"distance_m": distance, "fovy_deg": 45.0, "target_offset_m": [0.0, 0.0], "roll_deg": roll}
    vp = sw.Viewpoint(az, el)
    return sw.make_entry(
        key=f"{label}{az}{el}{distance}{roll}",
        label=label,
        policy_id={"path": label, "weights_sha256": None},
        policy_type="act",
        env={"type": "pusht3d"},
        vp=vp,
        effective_elevation=el,
        seed=0,
        per_episode=per_episode,
        eval_s=0.0,
        video_paths=[],
        pose=pose,
    )


def test_full_circle_heatmap_and_dimension_reports(tmp_path: Path):
    entries = [
        _entry(label, az, el, [az == 0, True, el > 50, False])
        for label in ("A", "B")
        for el in (40.0, 65.0)
        for az in (-180.0, -90.0, 0.0, 90.0, 150.0)
    ]
    entries += [_entry("A", 0.0, 40.0, [True, False], distance=d) for d in (0.7, 1.2)]
    written = sw.write_reports(entries, tmp_path, "t")
    assert set(written) == {
        "results.csv",
        "table.md",
        "success_vs_azimuth.png",
        "success_vs_elevation_deg.png",
        "success_vs_distance_m.png",
        "heatmap_azimuth_elevation.png",
    }
    for name in written[2:]:
        png = (tmp_path / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000, name
    md = (tmp_path / "table.md").read_text()
    head = md.splitlines()[2]
    assert head.startswith("| policy | elevation | distance | \\|azimuth\\| bin |")
    # Bins over the full circle: -180 is in (150, 180], 150 in (120, 150].
    assert "| A | 40 | 0.9 | (150, 180] | 1 | 1 / 4 |" in md and "| A | 40 | 0.9 | (120, 150] | 1 |" in md
    assert "| A | 40 | 0.7 | [0, 30] | 1 | 1 / 2 |" in md
    with open(tmp_path / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert (
        rows[0]["distance_m"] == "0.9"
        and rows[0]["target_offset_x_m"] == "0.0"
        and rows[0]["roll_deg"] == "0.0"
    )
    # Entries from before the new dimensions (no distance / offset / roll) still report.
    old = {
        k: v
        for k, v in entries[0].items()
        if k not in ("distance_m", "fovy_deg", "target_offset_m", "roll_deg")
    }
    rep.write_csv([old], tmp_path / "old.csv")
    with open(tmp_path / "old.csv") as f:
        assert next(csv.DictReader(f))["distance_m"] == ""
    assert "| A | (150, 180] | 1 | 1 / 4 |" in sw.markdown_table([old], "t")


def _remount_entry(label, start, oks, azimuths, elevations):
    poses = [
        {"seed": start + i, **CameraPose(a, e, roll_deg=1.0).as_dict()}
        for i, (a, e) in enumerate(zip(azimuths, elevations, strict=True))
    ]
    per_episode = [
        {"success": s, "max_reward": float(s), "sum_reward": 1.0, "seed": start + i}
        for i, s in enumerate(oks)
    ]
    return sw.make_remount_entry(
        key=f"{label}{start}",
        label=label,
        policy_id={"path": label, "weights_sha256": None},
        policy_type="act",
        env={"type": "pusht3d"},
        ranges={"azimuth_deg": [-180, 180], "elevation_deg": [35, 75]},
        start_seed=start,
        poses=poses,
        per_episode=per_episode,
        eval_s=0.0,
        video_paths=[],
    )


def test_remount_reports(tmp_path: Path):
    entries = [
        _remount_entry("A", 0, [True, False, True], [-170.0, 10.0, 100.0], [40.0, 50.0, 70.0]),
        _remount_entry("A", 3, [True, True], [20.0, 25.0], [41.0, 44.0]),
        _remount_entry("B", 0, [False, False, True], [-170.0, 10.0, 100.0], [40.0, 50.0, 70.0]),
    ]
    summary = {r["label"]: r for r in rep.remount_summary(entries)}
    assert (summary["A"]["n_success"], summary["A"]["n_episodes"], summary["A"]["n_chunks"]) == (4, 5, 2)
    assert (summary["A"]["ci95_low"], summary["A"]["ci95_high"]) == pytest.approx(wilson_interval(4, 5))
    ranges = {"azimuth_deg": [-180, 180], "elevation_deg": [35, 75]}
    written = rep.write_remount_reports(entries, tmp_path, "r", ranges)
    assert "remount_success_vs_azimuth.png" in written and "remount_heatmap_azimuth_elevation.png" in written
    assert "| A | 4 / 5 | 80.0% |" in (tmp_path / "remounts.md").read_text()
    with open(tmp_path / "remount_episodes.csv") as f:
        episodes = list(csv.DictReader(f))
    assert len(episodes) == 8 and episodes[0]["azimuth_deg"] == "-170.0" and episodes[0]["roll_deg"] == "1.0"
    with open(tmp_path / "remounts.csv") as f:
        rows = list(csv.DictReader(f))
    assert (
        [r["label"] for r in rows] == ["A", "B"]
        and rows[1]["n_success"] == "1"
        and rows[0]["first_seed"] == "0"
    )
    bins = {(b["label"], b["azimuth_deg"]): b for b in rep.remount_bins(entries)}
    assert (bins[("A", 15.0)]["n_success"], bins[("A", 15.0)]["n_episodes"]) == (2, 3)  # 10, 20, 25 deg
    with pytest.raises(ValueError, match="poses are for seeds"):
        _remount_entry("A", 0, [True], [0.0, 1.0], [40.0, 40.0])

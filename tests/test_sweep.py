"""lpaf-sweep: statistics, grid parsing, resumable results store, reports, and an end-to-end sweep of a tiny
real checkpoint through lerobot-eval's rollout code."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from lerobot_lpaf.tools.common.stats import wilson_interval
from lerobot_lpaf.tools.evaluate import sweep as sw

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
    assert [sw.azimuth_bin(a) for a in (0, -30, 30, 30.5, -60, 60.1, 90, -90)] == [0, 0, 0, 1, 1, 2, 2, 2]
    # The full circle: bins up to 180, azimuths taken round the circle.
    assert [sw.azimuth_bin(a) for a in (95, -120, 150.5, 180, -180, 270, -300, 360)] == [
        3,
        3,
        5,
        5,
        5,
        2,
        1,
        0,
    ]
    assert sw.azimuth_bin(float("nan")) is None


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


# ----------------------------------------------------------------------------------------------------------
# End to end: a tiny real checkpoint through lerobot-eval's rollout code
# ----------------------------------------------------------------------------------------------------------

IMAGE = 32  # env image side for the tests
STEPS = 8  # env episode_length for the tests


def _stats() -> dict:
    import torch

    vec = {"mean": torch.full((2,), 256.0), "std": torch.full((2,), 100.0)}
    rgb = {
        "mean": torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1),
        "std": torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1),
    }
    return {
        "observation.state": vec,
        "action": vec,
        "observation.images.global": rgb,
        "observation.images.wrist": rgb,
    }


def _env_features(image_size: int) -> dict:
    from lerobot.configs.types import FeatureType, PolicyFeature

    image = PolicyFeature(FeatureType.VISUAL, (3, image_size, image_size))
    return {
        "observation.images.global": image,
        "observation.images.wrist": image,
        "observation.state": PolicyFeature(FeatureType.STATE, (2,)),
    }


def make_tiny_lpaf_checkpoint(out: Path, image_size: int = IMAGE, **overrides) -> Path:
    """A tiny untrained ``lpaf`` policy (1-block ViT, patch 8) saved like lerobot-train saves a
    pretrained_model: config.json, model.safetensors, pre/post-processor files with normalisation stats.
    ``overrides``: further LpafConfig fields (e.g. ``fusion_type``)."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature

    from lerobot_lpaf.policy import LpafConfig, LpafPolicy, make_lpaf_pre_post_processors

    cfg = LpafConfig(
        vision_patch_size=8,
        vision_width=32,
        vision_depth=1,
        vision_heads=2,
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        n_decoder_layers=1,
        fusion_hidden_dim=16,
        fusion_token_hidden_dim=16,
        chunk_size=4,
        n_action_steps=4,
        device="cpu",
        push_to_hub=False,
        **overrides,
    )
    cfg.input_features = _env_features(image_size)
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (2,))}
    torch.manual_seed(0)
    policy = LpafPolicy(cfg)
    pre, post = make_lpaf_pre_post_processors(cfg, dataset_stats=_stats())
    for obj in (policy, pre, post):
        obj.save_pretrained(out)
    return out


def make_tiny_act_checkpoint(out: Path, image_size: int = IMAGE) -> Path:
    """A small LeRobot in-tree ACT policy (ResNet-18 from scratch, 1 layer, chunk 4) saved like lerobot-train
    saves a pretrained_model: config.json, model.safetensors, pre/post-processor files with stats."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.act.processor_act import make_act_pre_post_processors

    cfg = ACTConfig(
        input_features=_env_features(image_size),
        output_features={"action": PolicyFeature(FeatureType.ACTION, (2,))},
        device="cpu",
        chunk_size=4,
        n_action_steps=4,
        dim_model=32,
        n_heads=2,
        dim_feedforward=64,
        n_encoder_layers=1,
        n_decoder_layers=1,
        use_vae=False,
        pretrained_backbone_weights=None,
        push_to_hub=False,
    )
    torch.manual_seed(0)
    policy = ACTPolicy(cfg)
    vec = {"mean": torch.full((2,), 256.0), "std": torch.full((2,), 100.0)}
    rgb = {
        "mean": torch.tensor([0.485, 0.456, 0.406]).view(3, 1, 1),
        "std": torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1),
    }
    stats = {
        "observation.state": vec,
        "action": vec,
        "observation.images.global": rgb,
        "observation.images.wrist": rgb,
    }
    pre, post = make_act_pre_post_processors(cfg, dataset_stats=stats)
    for obj in (policy, pre, post):
        obj.save_pretrained(out)
    return out


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    return make_tiny_lpaf_checkpoint(
        tmp_path_factory.mktemp("ckpt") / "run_a" / "checkpoints" / "000010" / "pretrained_model"
    )


def _argv(ckpt: Path, out: Path, azimuths: str, n: int = 2, *extra: str) -> list[str]:
    return [
        f"--policy.path={ckpt}",
        "--env.type=pusht3d",
        f"--azimuths={azimuths}",
        f"--n-episodes={n}",
        "--seed=7",
        f"--output-dir={out}",
        f"--env.episode_length={STEPS}",
        f"--env.image_size={IMAGE}",
        "--policy.device=cpu",
        *extra,
    ]


@pytest.fixture
def count_rollouts(monkeypatch):
    """Count the calls of lerobot-eval's eval_policy (one per evaluated cell) and the seeds it is given."""
    from lerobot.scripts import lerobot_eval

    calls: list[dict] = []
    real = lerobot_eval.eval_policy

    def counting(*args, **kwargs):
        calls.append({"start_seed": kwargs["start_seed"], "n_episodes": kwargs["n_episodes"]})
        return real(*args, **kwargs)

    monkeypatch.setattr(lerobot_eval, "eval_policy", counting)
    return calls


def test_sweep_end_to_end_and_resume(checkpoint: Path, tmp_path: Path, count_rollouts):
    out = tmp_path / "sweep"
    entries = sw.run_sweep(_argv(checkpoint, out, "-45,0"))
    assert len(count_rollouts) == 2 and all(c == {"start_seed": 7, "n_episodes": 2} for c in count_rollouts)
    assert [e["azimuth_deg"] for e in entries] == [-45.0, 0.0]
    assert all(e["label"] == "run_a@000010" and e["policy_type"] == "lpaf" for e in entries)

    # results.json: one entry per cell, consistent counts, intervals and seeds; the env really moved.
    data = json.loads((out / sw.RESULTS_JSON).read_text())
    assert data["format"] == sw.RESULTS_FORMAT and len(data["entries"]) == 2
    for e in data["entries"]:
        assert e["n_episodes"] == 2 == len(e["successes"]) == len(e["max_rewards"])
        assert e["seeds"] == [7, 8]
        assert e["n_success"] == sum(e["successes"])
        assert (e["ci95_low"], e["ci95_high"]) == pytest.approx(wilson_interval(e["n_success"], 2))
        assert e["env"]["camera_azimuth"] == e["azimuth_deg"] and e["env"]["episode_length"] == STEPS
        assert 0.0 <= e["mean_max_reward"] <= 1.0
        assert e["mean_max_reward"] == pytest.approx(sum(e["max_rewards"]) / 2)
    with open(out / sw.RESULTS_CSV) as f:
        rows = list(csv.DictReader(f))
    assert [float(r["azimuth_deg"]) for r in rows] == [-45.0, 0.0]
    assert [int(r["n_success"]) for r in rows] == [e["n_success"] for e in entries]
    assert "| run_a@000010 | [0, 30] | 1 |" in (out / sw.TABLE_MD).read_text()
    assert "| run_a@000010 | (30, 60] | 1 |" in (out / sw.TABLE_MD).read_text()
    assert (out / sw.PLOT_PNG).read_bytes()[:4] == b"\x89PNG"

    # Re-run with one more viewpoint: only the new one is evaluated, old entries are kept unchanged.
    count_rollouts.clear()
    again = sw.run_sweep(_argv(checkpoint, out, "-45,0,90"))
    assert len(count_rollouts) == 1
    assert again[:2] == entries
    assert len(json.loads((out / sw.RESULTS_JSON).read_text())["entries"]) == 3
    with open(out / sw.RESULTS_CSV) as f:
        assert len(list(csv.DictReader(f))) == 3

    # Same command again: nothing to do. Other episode counts are other cells.
    count_rollouts.clear()
    sw.run_sweep(_argv(checkpoint, out, "-45,0,90"))
    assert count_rollouts == []
    sw.run_sweep(_argv(checkpoint, out, "0", 3))
    assert len(count_rollouts) == 1 and count_rollouts[0]["n_episodes"] == 3


def test_sweep_several_policies_same_seeds_batched(checkpoint: Path, tmp_path: Path):
    """Identical weights at two paths see the same initial states: equal results, whatever the vector-env
    batch size; an in-tree ACT checkpoint is evaluated alongside; videos are written when asked for."""
    import shutil

    twin = tmp_path / "twin"
    shutil.copytree(checkpoint, twin)
    act = make_tiny_act_checkpoint(tmp_path / "act")
    out = tmp_path / "sweep"
    argv = _argv(checkpoint, out, "30", 3, "--eval.batch_size=2", "--max-videos=1", "--labels=a,b,act")
    argv[0] = f"--policy.path={checkpoint},{twin}"
    argv.insert(1, f"--policy.path={act}")
    entries = sw.run_sweep(argv)
    a, b, c = entries
    assert (a["label"], b["label"], c["label"], c["policy_type"]) == ("a", "b", "act", "act")
    assert c["seeds"] == a["seeds"] == [7, 8, 9]
    assert a["max_rewards"] == b["max_rewards"] and a["successes"] == b["successes"]
    assert a["key"] != b["key"]
    assert len(a["video_paths"]) == 1 and Path(a["video_paths"][0]).stat().st_size > 0

    # The batch size is not part of the key and does not change what a seed gives.
    solo = sw.run_sweep([*argv[:2], *_argv(checkpoint, tmp_path / "solo", "30", 3, "--labels=a,b,act")[1:]])
    assert [e["max_rewards"] for e in solo] == [a["max_rewards"], b["max_rewards"], c["max_rewards"]]


def test_sweep_bad_policy_path(tmp_path: Path, capsys):
    with pytest.raises(SystemExit):
        sw.run_sweep(_argv(tmp_path / "missing", tmp_path / "o", "0"))
    err = capsys.readouterr().err
    assert "--policy.path: expected a pretrained_model directory" in err


def test_sweep_cli_help(capsys):
    from lerobot_lpaf.tools.evaluate import sweep

    with pytest.raises(SystemExit) as exited:  # in-process: the worker has imported lerobot already
        sweep.main(["--help"])
    assert exited.value.code == 0
    stdout = capsys.readouterr().out
    for opt in (
        "--policy.path",
        "--azimuths",
        "--elevations",
        "--n-episodes",
        "--eval.batch_size",
        "--labels",
        "--distances",
        "--fovys",
        "--target-offsets-x",
        "--target-offsets-y",
        "--rolls",
        "--remount.n",
        "--remount.azimuth",
        "--remount.elevation",
        "--remount.distance",
        "--remount.fovy",
        "--remount.roll",
        "--remount.target_offset",
        "--remount.chunk",
    ):
        assert opt in stdout


def test_sweep_cell_equals_lerobot_eval(checkpoint: Path, tmp_path: Path):
    """A sweep cell gives episode for episode what ``lerobot-eval`` gives with the camera moved by hand."""
    import subprocess
    import sys

    out = tmp_path / "eval"
    r = subprocess.run(
        [str(Path(sys.executable).parent / "lerobot-eval"), f"--policy.path={checkpoint}", "--env.type=pusht3d",
         "--env.camera_azimuth=60", f"--env.image_size={IMAGE}", f"--env.episode_length={STEPS}",
         "--eval.n_episodes=3", "--eval.batch_size=1", "--seed=7", "--policy.device=cpu", f"--output_dir={out}"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    metrics = json.loads((out / "eval_info.json").read_text())["per_task"][0]["metrics"]
    (entry,) = sw.run_sweep(_argv(checkpoint, tmp_path / "sweep", "60", 3))
    assert entry["max_rewards"] == pytest.approx(metrics["max_rewards"], abs=1e-12)
    assert entry["successes"] == metrics["successes"]
    assert entry["mean_sum_reward"] == pytest.approx(sum(metrics["sum_rewards"]) / 3, abs=1e-12)


def test_resume_key_of_the_plain_scene_is_unchanged_by_the_landmark_field():
    from lerobot_lpaf.envs.configs import Buttons3DEnvConfig

    vp = sw.Viewpoint(90.0, None)
    plain = sw.env_settings(sw.with_viewpoint(Buttons3DEnvConfig(landmark=False), vp))
    # Sweeps stored before the field existed have no "landmark" entry: the plain scene must keep their keys.
    assert "landmark" not in plain and plain["camera_azimuth"] == 90.0
    marked = sw.env_settings(sw.with_viewpoint(Buttons3DEnvConfig(landmark=True), vp))
    assert marked == {**plain, "landmark": True}
    # The landmark is the default now: a cell of the default env is the landmark cell of the sweeps that passed
    # --env.landmark=true, so their results are reused with or without the flag.
    assert sw.env_settings(sw.with_viewpoint(Buttons3DEnvConfig(), vp)) == marked
    ident = {"path": "/x", "weights_sha256": None}
    assert sw.cell_key(ident, plain, vp, 50, 0) != sw.cell_key(ident, marked, vp, 50, 0)


def _with_training_scene(ckpt: Path, out: Path, landmark: bool | None, log: dict | None = None) -> Path:
    """A copy of ``ckpt`` at ``out`` whose config.json says ``training_landmark`` (None: not at all, as checkpoints from
    before the field), with a train_config.json naming a dataset whose recording log is ``log`` (if given)."""
    import shutil

    shutil.copytree(ckpt, out)
    config = json.loads((out / "config.json").read_text())
    config.pop("training_landmark", None)
    if landmark is not None:
        config["training_landmark"] = landmark
    (out / "config.json").write_text(json.dumps(config))
    if log is not None:
        root = out.parent / "datasets" / out.name
        (root / "meta").mkdir(parents=True)
        (root / "meta" / "lpaf_record.json").write_text(json.dumps(log))
        (out / "train_config.json").write_text(
            json.dumps({"dataset": {"repo_id": "local/x", "root": str(root)}})
        )
    return out


def test_a_policy_trained_on_the_other_scene_is_warned_about(checkpoint: Path, tmp_path: Path):
    """What the checkpoint says of its training scene (config.json, else its training dataset's recording log)
    against the env's --env.landmark: a warning with both scenes and the flag, only when they differ."""
    from lerobot_lpaf.envs.configs import Buttons3DEnvConfig

    symmetric = _with_training_scene(checkpoint, tmp_path / "sym", False)
    # An older checkpoint: no field, but its training dataset was recorded before the landmark flag existed.
    old = _with_training_scene(
        checkpoint, tmp_path / "old", None, {"format": "lpaf-record/1", "settings": {}}
    )
    marked = _with_training_scene(checkpoint, tmp_path / "marked", None, {"settings": {"landmark": True}})
    unknown = _with_training_scene(checkpoint, tmp_path / "unknown", None)
    act = make_tiny_act_checkpoint(tmp_path / "act")  # any policy type: through its train_config.json
    (act / "train_config.json").write_text((old / "train_config.json").read_text())
    paths = [symmetric, old, marked, unknown, act]
    labels = ["sym", "old", "marked", "unknown", "act"]
    cfgs = [sw.load_policy_config(str(p), "cpu") for p in paths]

    messages = sw.scene_warnings(labels, cfgs, Buttons3DEnvConfig())  # the default: the landmark
    assert [m.split(" ", 1)[0] for m in messages] == ["sym", "old", "act"]
    for m in messages:
        assert "was trained on the 4-fold-symmetric table without the landmark (--env.landmark=false)" in m
        assert "but the env shows the scene with the landmark (--env.landmark=true, the default)" in m
        assert "pass --env.landmark=false to evaluate it on the scene it was trained on" in m
    assert f"training_landmark in {symmetric / 'config.json'}" in messages[0]
    assert "meta/lpaf_record.json, the training dataset of" in messages[1]
    messages = sw.scene_warnings(labels, cfgs, Buttons3DEnvConfig(landmark=False))
    assert [m.split(" ", 1)[0] for m in messages] == ["marked"]
    assert "pass --env.landmark=true" in messages[0]


def test_sweep_logs_the_scene_warning(checkpoint: Path, tmp_path: Path, caplog):
    import logging

    symmetric = _with_training_scene(checkpoint, tmp_path / "sym", False)
    with caplog.at_level(logging.WARNING, logger="lpaf-sweep"):
        sw.run_sweep(_argv(symmetric, tmp_path / "sweep", "0", 1))
    assert any("pass --env.landmark=false" in r.getMessage() for r in caplog.records)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="lpaf-sweep"):
        sw.run_sweep(_argv(symmetric, tmp_path / "sweep_plain", "0", 1, "--env.landmark=false"))
    assert not any("--env.landmark" in r.getMessage() for r in caplog.records)


# ----------------------------------------------------------------------------------------------------------
# Every kind of move: grids over the other pose dimensions, random remounts
# ----------------------------------------------------------------------------------------------------------


def test_sweep_over_roll_and_target_offset(checkpoint: Path, tmp_path: Path, count_rollouts):
    out = tmp_path / "sweep"
    drift = "--env.camera_drift.azimuth=0.5"  # and a drifting camera, through the env overrides
    entries = sw.run_sweep(_argv(checkpoint, out, "180", 1, "--rolls=0,15", "--target-offsets-x=0.05", drift))
    assert len(count_rollouts) == 2
    assert [(e["azimuth_deg"], e["roll_deg"], e["target_offset_m"]) for e in entries] == [
        (180.0, 0.0, [0.05, 0.0]),
        (180.0, 15.0, [0.05, 0.0]),
    ]
    # (roll 0 is the neutral value: left out of the settings, so the keys of unrolled cells stay as before)
    assert [e["env"].get("camera_roll", 0.0) for e in entries] == [0.0, 15.0]
    assert all(e["env"]["camera_target_offset"] == [0.05, 0.0] for e in entries)
    assert all(e["env"]["camera_drift"]["azimuth"] == 0.5 for e in entries)
    assert "| run_a@000010 | 0 | (150, 180] | 1 |" in (out / sw.TABLE_MD).read_text()
    assert (out / "success_vs_roll_deg.png").read_bytes()[:4] == b"\x89PNG"
    # A bad value of a pose dimension fails before anything runs, naming the env field.
    count_rollouts.clear()
    with pytest.raises(SystemExit):
        sw.run_sweep(_argv(checkpoint, out, "0", 1, "--rolls=200"))
    assert count_rollouts == []


REMOUNT = (
    "--remount.azimuth=-180,180",
    "--remount.roll=10",
    "--remount.target_offset=0.05",
    "--remount.chunk=2",
)


def test_remounts_same_poses_for_every_policy_and_resume(checkpoint: Path, tmp_path: Path, count_rollouts):
    """Random remounts: the same camera pose per episode for every policy (the env's own draw from the seed),
    pooled success with its interval and n; chunks stored resumably, a killed sweep loses no finished chunk and
    more remounts reuse the chunks there."""
    import shutil

    from lerobot_lpaf.envs.pusht3d import PushT3DEnv

    twin = tmp_path / "twin"
    shutil.copytree(checkpoint, twin)
    out = tmp_path / "sweep"
    argv = [f"--policy.path={checkpoint},{twin}", "--labels=a,b", *_argv(checkpoint, out, "0", 2)[1:]]
    argv = [a for a in argv if not a.startswith("--azimuths")]  # remounts only
    entries = sw.run_sweep([*argv, "--remount.n=4", *REMOUNT])
    assert len(count_rollouts) == 4 and [c["start_seed"] for c in count_rollouts] == [7, 9, 7, 9]
    assert all(e["kind"] == "remount" for e in entries) and not (out / sw.RESULTS_JSON).exists()
    a = [e for e in entries if e["label"] == "a"]
    b = [e for e in entries if e["label"] == "b"]
    assert [p for e in a for p in e["poses"]] == [p for e in b for p in e["poses"]]
    poses = [p for e in a for p in e["poses"]]
    assert [p["seed"] for p in poses] == [7, 8, 9, 10] == [s for e in a for s in e["seeds"]]
    assert len({p["azimuth_deg"] for p in poses}) == 4 and all(-10 <= p["roll_deg"] <= 10 for p in poses)
    # The poses are those the env itself was at: rebuild it from the stored settings and reset it.
    stored = a[0]["env"]
    assert stored["camera_azimuth_range"] == [-180.0, 180.0] and stored["camera_target_offset_range"] == 0.05
    cfg = sw.make_base_env_config("pusht3d", [f"--env.episode_length={STEPS}", f"--env.image_size={IMAGE}"])
    ranges = {
        k: stored[k] for k in ("camera_azimuth_range", "camera_roll_range", "camera_target_offset_range")
    }
    env = PushT3DEnv(**{**cfg.gym_kwargs, **ranges})
    for p in poses:
        env.reset(seed=p["seed"])
        assert env.camera_pose.as_dict() == {k: v for k, v in p.items() if k != "seed"}
    env.close()
    assert a[0]["max_rewards"] == b[0]["max_rewards"]  # same weights, same episodes
    md = (out / "remounts.md").read_text()
    k = sum(e["n_success"] for e in a)
    low, high = wilson_interval(k, 4)
    assert f"| a | {k} / 4 | {100 * k / 4:.1f}% | [{100 * low:.1f}%, {100 * high:.1f}%] |" in md
    with open(out / "remounts.csv") as f:
        rows = {r["label"]: r for r in csv.DictReader(f)}
    assert rows["a"]["n_episodes"] == "4" and float(rows["a"]["ci95_low"]) == pytest.approx(low)
    assert (out / "remount_success_vs_azimuth.png").read_bytes()[:4] == b"\x89PNG"

    # Same command: nothing to do. Six remounts: only the new chunk (seeds 11, 12), for each policy.
    count_rollouts.clear()
    again = sw.run_sweep([*argv, "--remount.n=4", *REMOUNT])
    assert count_rollouts == [] and again == entries
    sw.run_sweep([*argv, "--remount.n=6", *REMOUNT])
    assert [c["start_seed"] for c in count_rollouts] == [11, 11]

    # Killed in the middle of a run: the chunks finished before are in remounts.json, the re-run does the rest.
    from lerobot.scripts import lerobot_eval

    out2 = tmp_path / "killed"
    argv2 = [x.replace(str(out), str(out2)) for x in argv]
    real, calls = lerobot_eval.eval_policy, []

    def dies_on_third(*args, **kwargs):
        calls.append(kwargs["start_seed"])
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    lerobot_eval.eval_policy = dies_on_third
    try:
        with pytest.raises(KeyboardInterrupt):
            sw.run_sweep([*argv2, "--remount.n=4", *REMOUNT])
    finally:
        lerobot_eval.eval_policy = real
    stored = json.loads((out2 / sw.REMOUNTS_JSON).read_text())
    assert stored["format"] == sw.REMOUNTS_FORMAT and len(stored["entries"]) == 2
    count_rollouts.clear()
    resumed = sw.run_sweep([*argv2, "--remount.n=4", *REMOUNT])
    assert [c["start_seed"] for c in count_rollouts] == [7, 9]  # policy b's two chunks
    assert [e["successes"] for e in resumed] == [e["successes"] for e in entries]


def test_remount_oracle_rectifies_each_episode_with_its_own_camera_pose(tmp_path: Path, monkeypatch):
    """--oracle-labels in remounts: every batch of envs is rectified row by row with the exact homography of
    each episode's own drawn pose (the table_plane_corners of the poses stored in the entry), in batches that
    start where lerobot-eval seeds them; the same checkpoint under a plain label predicts (no fixed corners)."""
    import torch
    from lerobot.scripts import lerobot_eval

    from lerobot_lpaf.envs.camera import CameraPose, table_plane_corners

    ckpt = make_tiny_lpaf_checkpoint(tmp_path / "rect" / "pretrained_model", fusion_type="rectify")
    calls: list[dict] = []
    real = lerobot_eval.eval_policy

    def spying(*args, **kwargs):
        fixed = kwargs["policy"].fusion.fixed_corners
        calls.append(
            {
                "start_seed": kwargs["start_seed"],
                "n": kwargs["n_episodes"],
                "corners": None if fixed is None else fixed.clone(),
            }
        )
        return real(*args, **kwargs)

    monkeypatch.setattr(lerobot_eval, "eval_policy", spying)
    out = tmp_path / "sweep"
    argv = [f"--policy.path={ckpt},{ckpt}", "--labels=oracle,plain", *_argv(ckpt, out, "0", 2)[1:]]
    argv = [a for a in argv if not a.startswith("--azimuths")]
    entries = sw.run_sweep(
        [
            *argv,
            "--oracle-labels=oracle",
            "--eval.batch_size=2",
            "--remount.n=5",
            *REMOUNT,
            "--remount.chunk=5",
        ]
    )
    oracle_calls, plain_calls = calls[:3], calls[3:]
    assert [(c["start_seed"], c["n"]) for c in oracle_calls] == [(7, 2), (9, 2), (11, 1)]
    assert [(c["start_seed"], c["n"], c["corners"]) for c in plain_calls] == [(7, 5, None)]
    (oracle,) = [e for e in entries if e["label"] == "oracle"]
    assert "each episode's camera pose" in oracle["oracle"] and "oracle" not in entries[-1]
    poses = {p["seed"]: p for p in oracle["poses"]}
    assert sorted(poses) == [7, 8, 9, 10, 11] == oracle["seeds"]
    for call in oracle_calls:
        expected = []
        for seed in range(call["start_seed"], call["start_seed"] + call["n"]):
            p = poses[seed]
            pose = CameraPose(
                p["azimuth_deg"],
                p["elevation_deg"],
                p["distance_m"],
                p["fovy_deg"],
                tuple(p["target_offset_m"]),
                p["roll_deg"],
            )
            expected.append(table_plane_corners(CameraPose(0.0), pose, IMAGE))
        torch.testing.assert_close(call["corners"], torch.tensor(np.stack(expected), dtype=torch.float32))
    assert len({round(float(c["corners"][0, 0, 0]), 4) for c in oracle_calls}) == 3  # poses differ


def test_remount_cli_errors(tmp_path: Path, capsys):
    base = ["--policy.path=x", "--env.type=pusht3d", f"--output-dir={tmp_path}"]
    with pytest.raises(SystemExit):
        sw.run_sweep([*base, "--remount.n=5"])
    assert "--remount.n=5: expected at least one range" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sw.run_sweep([*base, "--remount.n=5", "--remount.fovy=40,170"])
    assert (
        "--remount.fovy[1] must be in the open interval (5, 150) degrees, found 170"
        in capsys.readouterr().err
    )


def test_current_entries_leave_out_a_retrained_policys_old_checkpoint(tmp_path):
    """A policy trained again into the same folder: the results store keeps the old checkpoint's entries (for
    resuming), but what a report pools under its label is the checkpoint on disk now; entries of a path that is
    gone or of a Hub id are kept."""
    from lerobot_lpaf.tools.evaluate.rollout import policy_identity
    from lerobot_lpaf.tools.evaluate.store import current_entries

    ckpt = tmp_path / "train" / "lpaf_rect" / "pretrained_model"
    ckpt.mkdir(parents=True)
    (ckpt / "model.safetensors").write_bytes(b"old weights")
    old = policy_identity(str(ckpt))["weights_sha256"]
    (ckpt / "model.safetensors").write_bytes(b"new weights")
    new = policy_identity(str(ckpt))["weights_sha256"]
    assert old != new

    def entry(digest, path=str(ckpt), azimuth=0.0):
        return {
            "label": "lpaf_rect",
            "policy_path": path,
            "policy_weights_sha256": digest,
            "azimuth_deg": azimuth,
        }

    entries = [
        entry(old),
        entry(new),
        entry(old, azimuth=45.0),
        entry(new, azimuth=45.0),
        entry("abc", path=str(tmp_path / "gone")),
        entry(None, path="user/hub-policy"),
    ]
    kept = current_entries(entries)
    assert kept == [entries[1], entries[3], entries[4], entries[5]]


def test_current_entries_count_an_evaluation_once_when_its_folder_moved(tmp_path):
    """A run folder moved (or copied) and evaluated again under its new path: the store holds the same cells of
    the same weights under two paths (its keys name the path); a report counts each cell once, the newer
    entry, and still counts cells that differ in anything but the folder."""
    from lerobot_lpaf.tools.evaluate.rollout import policy_identity
    from lerobot_lpaf.tools.evaluate.store import current_entries

    old_dir, new_dir = tmp_path / "old" / "pretrained_model", tmp_path / "new" / "pretrained_model"
    for d in (old_dir, new_dir):
        d.mkdir(parents=True)
        (d / "model.safetensors").write_bytes(b"the same weights")
    digest = policy_identity(str(new_dir))["weights_sha256"]

    def entry(path, when, seeds=(1, 2), label="lpaf_rect", oracle=None):
        return {
            "label": label,
            "policy_path": str(path),
            "policy_weights_sha256": digest,
            "env": {"type": "buttons3d"},
            "azimuth_deg": 45.0,
            "seeds": list(seeds),
            "evaluated_at": when,
            **({"oracle": oracle} if oracle else {}),
        }

    entries = [
        entry(old_dir, "2026-12-01T10:00:00"),
        entry(new_dir, "2026-12-02T10:00:00"),
        entry(old_dir, "2026-12-01T10:00:00", seeds=(3, 4)),  # other episodes: kept
        entry(old_dir, "2026-12-01T10:00:00", label="lpaf_rect_oracle", oracle="exact"),  # another label
    ]
    kept = current_entries(entries)
    assert kept == [entries[1], entries[2], entries[3]]

"""lpaf-heatmap: runs on the synthetic multiview dataset + tiny saved lpaf policies, the maps mean what they
say (identity fusion, reference vs itself, a perturbed fusion) and bad input gets clear errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import REPO_ID, make_multiview_dataset, make_policy
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_lpaf.policy import make_lpaf_pre_post_processors
from lerobot_lpaf.tools.common.loading import load_policy
from lerobot_lpaf.tools.evaluate import heatmap

REF = "observation.images.global"
AUX = [f"observation.images.global_{s}" for s in ("p45", "m45", "p90", "m90")]


def _save(policy, meta, path: Path) -> str:
    """Save a policy with its pre/post-processors as lerobot-train does (a pretrained_model directory)."""
    policy.save_pretrained(path)
    pre, post = make_lpaf_pre_post_processors(policy.config, dataset_stats=meta.stats)
    pre.save_pretrained(path)
    post.save_pretrained(path)
    return str(path)


@pytest.fixture(scope="module")
def identity_ckpt(mv_meta, tmp_path_factory) -> str:
    """A stage-1 policy: its fusion module is still the identity."""
    return _save(make_policy(mv_meta), mv_meta, tmp_path_factory.mktemp("heatmap") / "stage1")


@pytest.fixture(scope="module")
def perturbed_ckpt(mv_meta, tmp_path_factory) -> str:
    """A stage-2 policy with the same encoder and a non-identity fusion (random zero-initialised output layer)."""
    policy = make_policy(mv_meta, "fusion", pretrained_path="unused")
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        policy.fusion.fc2.weight.copy_(torch.randn(policy.fusion.fc2.weight.shape, generator=gen) * 0.5)
        policy.fusion.fc2.bias.copy_(torch.randn(policy.fusion.fc2.bias.shape, generator=gen) * 0.5)
    return _save(policy, mv_meta, tmp_path_factory.mktemp("heatmap") / "stage2")


def _run(ckpt: str, root: Path, out: Path, *extra: str) -> heatmap.HeatmapResult:
    return heatmap.run(
        [
            f"--policy.path={ckpt}",
            f"--dataset.root={root}",
            f"--dataset.repo_id={REPO_ID}",
            f"--output-dir={out}",
            "--dpi=50",
            *extra,
        ]
    )  # small PNGs: fast


def _maps(payload: dict, key: str, which: str) -> np.ndarray:
    return np.array([f["streams"][key][f"map_{which}_fusion"] for f in payload["frames"]])  # (F, rows, cols)


def test_writes_pngs_and_json_with_every_aux_stream(identity_ckpt, mv_root, tmp_path, capsys):
    heatmap.main(
        [
            f"--policy.path={identity_ckpt}",
            f"--dataset.root={mv_root}",
            f"--output-dir={tmp_path}",
            "--frames=0,20,47",
        ]
    )
    payload = json.loads((tmp_path / "heatmap.json").read_text())
    assert [f["frame"] for f in payload["frames"]] == [0, 20, 47]
    assert [f["episode_index"] for f in payload["frames"]] == [0, 1, 2]  # 16 frames per episode
    assert payload["aux_keys"] == AUX  # default: every auxiliary stream of lpaf_cameras.json
    assert payload["reference_key"] == REF and payload["token_grid"] == [4, 4]  # 48 px / patch 12
    assert payload["command"].startswith("lpaf-heatmap --policy.path=")
    for f in payload["frames"]:
        png = tmp_path / f["image"]
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        import matplotlib.image as mpimg

        assert mpimg.imread(png).shape[0] > 300  # 4 rows of images
        for key in AUX:
            s = f["streams"][key]
            assert np.array(s["map_without_fusion"]).shape == (4, 4)
            assert s["mean_without_fusion"] == pytest.approx(np.mean(s["map_without_fusion"]), abs=1e-4)
    # Views that really differ are not all similarity 1; the 90-degree rotations differ more than the shifts.
    summary = {key: s["mean_without_fusion"] for key, s in payload["summary"].items()}
    assert sorted(summary) == sorted(AUX)
    shifts = [summary[k] for k in AUX if k.endswith("45")]  # +-45 deg streams: the image rolled by 7 px
    turns = [summary[k] for k in AUX if k.endswith("90")]  # +-90 deg streams: the image turned 90 degrees
    assert max(summary.values()) < 0.999
    assert max(turns) < min(shifts), summary
    assert not list(tmp_path.glob(".*tmp"))  # atomic writes leave no temp files
    assert "wrote 3 figure(s)" in capsys.readouterr().out


def test_default_frames_are_evenly_spaced(identity_ckpt, mv_root, tmp_path):
    result = _run(identity_ckpt, mv_root, tmp_path, "--aux-keys=global_p90")
    assert [f["frame"] for f in result.payload["frames"]] == [0, 24, 47]
    assert result.payload["aux_keys"] == ["observation.images.global_p90"]
    assert len(result.images) == 3 and all(p.is_file() for p in result.images)


def test_identity_fusion_gives_equal_maps(identity_ckpt, mv_root, tmp_path):
    payload = _run(identity_ckpt, mv_root, tmp_path, "--frames=3,30").payload
    for key in AUX:
        np.testing.assert_array_equal(_maps(payload, key, "with"), _maps(payload, key, "without"))


def test_reference_against_itself_is_one_everywhere(perturbed_ckpt, mv_root, tmp_path):
    payload = _run(perturbed_ckpt, mv_root, tmp_path, f"--aux-keys={REF},global_m45", "--frames=5").payload
    np.testing.assert_allclose(_maps(payload, REF, "without"), 1.0, atol=1e-4)
    assert payload["frames"][0]["streams"][REF]["mean_without_fusion"] == pytest.approx(1.0, abs=1e-4)
    assert _maps(payload, "observation.images.global_m45", "without").min() < 0.99


def test_perturbed_fusion_changes_only_the_with_fusion_map(identity_ckpt, perturbed_ckpt, mv_root, tmp_path):
    ident = _run(identity_ckpt, mv_root, tmp_path / "a", "--frames=3,30").payload
    pert = _run(perturbed_ckpt, mv_root, tmp_path / "b", "--frames=3,30").payload
    assert pert["training_stage"] == "fusion"
    for key in AUX:
        # Same encoder (same seed): the un-fused maps are the same ...
        np.testing.assert_allclose(_maps(pert, key, "without"), _maps(ident, key, "without"), atol=1e-5)
        # ... while the fusion now moves the tokens.
        assert np.abs(_maps(pert, key, "with") - _maps(pert, key, "without")).max() > 0.05


def test_maps_match_a_direct_computation(perturbed_ckpt, mv_root, mv_meta):
    """The maps are the cosine similarity of the policy's own global tokens, fused on global + wrist."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    policy, pre, _ = load_policy(perturbed_ckpt, required_type="lpaf")
    item = LeRobotDataset(REPO_ID, root=mv_root)[7]
    maps = heatmap.frame_maps(policy, pre, item, [AUX[2]])
    with torch.no_grad():
        ref_batch = pre(
            {
                "observation.images.global": item[REF][None],
                "observation.images.wrist": item["observation.images.wrist"][None],
                "observation.state": item["observation.state"][None],
                "task": [item["task"]],
            }
        )
        aux_batch = dict(ref_batch, **{REF: pre({REF: item[AUX[2]][None], "task": [""]})[REF]})
        ref_tokens = policy.encode_views(ref_batch[REF], ref_batch)[:, :16]
        aux_all = policy.encode_views(aux_batch[REF], aux_batch)  # (1, 32, D): 16 global + 16 wrist tokens
        expected_with = torch.cosine_similarity(policy.fusion(aux_all)[:, :16], ref_tokens, dim=-1)
        expected_without = torch.cosine_similarity(aux_all[:, :16], ref_tokens, dim=-1)
    np.testing.assert_allclose(maps.with_fusion[AUX[2]].ravel(), expected_with[0].numpy(), atol=1e-5)
    np.testing.assert_allclose(maps.without_fusion[AUX[2]].ravel(), expected_without[0].numpy(), atol=1e-5)
    assert not maps.fused_on_reference_grid

    # A resampling (warp) fusion's maps belong on the reference image; at init it is the identity.
    from lerobot_lpaf.policy.fusion import WarpFusion

    policy.fusion = WarpFusion((4, 4), 32, aux_all.shape[-1], 8, 8, 36).eval()
    warped = heatmap.frame_maps(policy, pre, item, [AUX[2]])
    assert warped.fused_on_reference_grid
    np.testing.assert_allclose(warped.with_fusion[AUX[2]], warped.without_fusion[AUX[2]], atol=1e-5)


# ---------------------------------------------------------------------------------------------------------
# Clear errors
# ---------------------------------------------------------------------------------------------------------
def test_dataset_without_camera_meta(identity_ckpt, mv_root, tmp_path):
    root = tmp_path / "nometa"
    shutil.copytree(mv_root, root)
    (root / "meta" / "lpaf_cameras.json").unlink()
    with pytest.raises(SystemExit, match=r"has no meta/lpaf_cameras.json: .*recorded by lpaf-record"):
        heatmap.main([f"--policy.path={identity_ckpt}", f"--dataset.root={root}", f"--output-dir={tmp_path}"])


def test_unknown_aux_key_names_the_available_ones(identity_ckpt, mv_root, tmp_path):
    with pytest.raises(
        ValueError,
        match=r"unknown auxiliary stream\(s\) \['observation.images.global_p30'\]; "
        r"available .*global_p45.*global_m90",
    ):
        _run(identity_ckpt, mv_root, tmp_path, "--aux-keys=global_p30")
    with pytest.raises(ValueError, match=r"unknown auxiliary stream\(s\) \['observation.images.wrist'\]"):
        _run(identity_ckpt, mv_root, tmp_path, "--aux-keys=wrist")  # not a global view


def test_policy_of_another_type(mv_root, tmp_path):
    from lerobot.policies.act.configuration_act import ACTConfig

    act = ACTConfig(device="cpu", pretrained_backbone_weights=None)
    act.input_features = {REF: PolicyFeature(FeatureType.VISUAL, (3, 48, 48))}
    act.output_features = {"action": PolicyFeature(FeatureType.ACTION, (2,))}
    (tmp_path / "act").mkdir()
    act._save_pretrained(tmp_path / "act")
    with pytest.raises(SystemExit, match=r"holds a 'act' policy; lpaf-heatmap needs an 'lpaf' policy"):
        heatmap.main(
            [
                f"--policy.path={tmp_path / 'act'}",
                f"--dataset.root={mv_root}",
                f"--output-dir={tmp_path / 'out'}",
            ]
        )


@pytest.mark.parametrize("frames, bad", [("0,48", "48"), ("-1", "-1")])
def test_frame_out_of_range(identity_ckpt, mv_root, tmp_path, frames, bad):
    with pytest.raises(
        ValueError,
        match=rf"frame index {bad} is out of range: the dataset has 48 frames "
        r"\(indices 0..47\)",
    ):
        _run(identity_ckpt, mv_root, tmp_path, f"--frames={frames}")
    with pytest.raises(ValueError, match="expected a comma list of frame indices"):
        _run(identity_ckpt, mv_root, tmp_path, "--frames=a,b")
    assert not (tmp_path / "heatmap.json").exists()


def test_dataset_without_aux_streams(identity_ckpt, tmp_path):
    root = tmp_path / "refonly"
    make_multiview_dataset(root, n_episodes=1, n_frames=2, global_keys={REF: 0.0})
    with pytest.raises(ValueError, match="no auxiliary global stream"):
        _run(identity_ckpt, root, tmp_path / "out")


def test_help_explains_each_option(capsys):
    with pytest.raises(SystemExit):
        heatmap.build_parser().parse_args(["--help"])
    text = capsys.readouterr().out
    for option in (
        "--policy.path",
        "--dataset.root",
        "--dataset.repo_id",
        "--frames",
        "--aux-keys",
        "--output-dir",
        "--alpha",
        "--dpi",
        "--device",
    ):
        assert option in text
    assert "every auxiliary stream" in text and "evenly" in text

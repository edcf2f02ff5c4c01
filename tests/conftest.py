"""Shared fixtures: a tiny synthetic multi-view LeRobotDataset on disk and tiny lpaf configs.

The dataset is written with lerobot's own recording API (``LeRobotDataset.create`` + ``add_frame`` /
``save_episode``, image storage) plus ``meta/lpaf_cameras.json``. Each frame renders one scene (a textured
background and a bright square whose position is the state) from five "global cameras" that really differ:
the reference view, +-45 deg as shifted copies and +-90 deg as 90-degree rotations, plus a wrist view (a
zoomed crop around the square).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


def pytest_collection_modifyitems(config, items):
    """Test files with ``slow`` tests (the end-to-end CLI runs, minutes each) run first, so that `make test`'s
    xdist workers (one file at a time each) start them early instead of one worker finishing them alone."""
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow_files)  # stable: the order within each group stays


IMAGE_SIZE = 48
FPS = 10
REPO_ID = "lpaf_tests/multiview"
GLOBAL_KEYS = {
    "observation.images.global": 0.0,
    "observation.images.global_p45": 45.0,
    "observation.images.global_m45": -45.0,
    "observation.images.global_p90": 90.0,
    "observation.images.global_m90": -90.0,
}
WRIST_KEY = "observation.images.wrist"
TASKS = ("push the block to the goal", "press the red button")

# Tiny model sizes for fast tests (48x48 images, patch 12 -> 16 tokens per camera).
TINY = {
    "vision_patch_size": 12,
    "vision_width": 32,
    "vision_depth": 1,
    "vision_heads": 2,
    "dim_model": 32,
    "n_heads": 2,
    "dim_feedforward": 64,
    "n_decoder_layers": 1,
    "fusion_hidden_dim": 16,
    "fusion_token_hidden_dim": 16,
    "chunk_size": 4,
    "n_action_steps": 2,
    "device": "cpu",
    "push_to_hub": False,
}


@pytest.fixture(autouse=True)
def _fresh_lerobot_cli_state():
    """LeRobot 0.7.1's CLI parser keeps the ``policy.path`` of a ``--config_path`` file in module globals for the
    rest of the process; a later in-process ``lerobot-train --policy.type=...`` then fails with "Cannot specify
    both --policy.path and --policy.type". Every test starts from a clean parser (a test-only reset: the real
    CLIs run one command per process)."""
    from lerobot.configs import parser

    parser._config_path_args.clear()
    parser._config_yaml_overrides.clear()
    yield


def render_views(pos: np.ndarray, background: np.ndarray) -> dict[str, np.ndarray]:
    """All camera images (H, W, 3) uint8 of the scene with the square at ``pos`` in [0, 1]^2."""
    img = background.copy()
    s = IMAGE_SIZE
    cx, cy = (pos * (s - 10) + 5).astype(int)
    img[cy - 4 : cy + 4, cx - 4 : cx + 4] = (250, 40, 40)
    views = {
        "observation.images.global": img,
        "observation.images.global_p45": np.roll(img, 7, axis=1),
        "observation.images.global_m45": np.roll(img, -7, axis=1),
        "observation.images.global_p90": np.rot90(img, 1).copy(),
        "observation.images.global_m90": np.rot90(img, -1).copy(),
    }
    pad = np.pad(img, ((12, 12), (12, 12), (0, 0)), mode="edge")
    crop = pad[cy : cy + 24, cx : cx + 24]
    views[WRIST_KEY] = crop.repeat(2, axis=0).repeat(2, axis=1)
    return views


def make_multiview_dataset(
    root: Path,
    n_episodes: int = 3,
    n_frames: int = 16,
    seed: int = 0,
    with_meta: bool = True,
    global_keys: dict[str, float] | None = None,
):
    """Record a synthetic multi-view LeRobotDataset at ``root`` and return it (read mode)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_lpaf.multiview.camera_meta import CameraStreamMeta, write_camera_meta

    global_keys = GLOBAL_KEYS if global_keys is None else global_keys
    image_ft = {
        "dtype": "image",
        "shape": (IMAGE_SIZE, IMAGE_SIZE, 3),
        "names": ["height", "width", "channels"],
    }
    features = {k: dict(image_ft) for k in [*global_keys, WRIST_KEY]}
    features["observation.state"] = {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}
    features["action"] = {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}
    rng = np.random.default_rng(seed)
    background = rng.integers(20, 200, size=(IMAGE_SIZE, IMAGE_SIZE, 3), dtype=np.uint8)
    ds = LeRobotDataset.create(REPO_ID, FPS, features, root=root, use_videos=False)
    for ep in range(n_episodes):
        pos = rng.uniform(0.1, 0.9, size=2)
        goal = rng.uniform(0.1, 0.9, size=2)
        for _ in range(n_frames):
            action = pos + 0.2 * (goal - pos)
            views = render_views(pos, background)
            # A global key render_views does not know (e.g. observation.images.front) shows the reference view.
            frame = {
                k: views.get(k, views["observation.images.global"])
                for k in features
                if k.startswith("observation.images")
            }
            frame["observation.state"] = pos.astype(np.float32)
            frame["action"] = action.astype(np.float32)
            frame["task"] = TASKS[ep % len(TASKS)]
            ds.add_frame(frame)
            pos = action
        ds.save_episode()
    ds.finalize()
    if with_meta:
        streams = {k: CameraStreamMeta(role="auxiliary", azimuth_deg=a) for k, a in global_keys.items()}
        streams["observation.images.global"] = CameraStreamMeta(role="reference", azimuth_deg=0.0)
        streams[WRIST_KEY] = CameraStreamMeta(role="wrist", fovy_deg=70.0)
        write_camera_meta(root, streams)
    return LeRobotDataset(REPO_ID, root=root)


@pytest.fixture(scope="session")
def mv_root(tmp_path_factory) -> Path:
    """Root of a session-wide synthetic multi-view dataset (3 episodes x 16 frames, 48x48, 6 cameras)."""
    root = tmp_path_factory.mktemp("datasets") / "multiview"
    make_multiview_dataset(root)
    return root


@pytest.fixture(scope="session")
def one_camera_root(tmp_path_factory) -> Path:
    """Root of a session-wide dataset with one global camera and a wrist camera, as lerobot-record writes them
    (``observation.images.front`` + ``observation.images.wrist``, no meta/lpaf_cameras.json; 2 x 12 frames)."""
    root = tmp_path_factory.mktemp("datasets") / "one_camera"
    make_multiview_dataset(
        root, n_episodes=2, n_frames=12, with_meta=False, global_keys={"observation.images.front": 0.0}
    )
    return root


@pytest.fixture(scope="session")
def mv_meta(mv_root):
    from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata

    return LeRobotDatasetMetadata(REPO_ID, root=mv_root)


# lpaf-record options of the tiny recording `poses_root`: one auxiliary camera at a fixed pose (every pose
# parameter off the reference's), one drawn per episode from ranges.
FIXED_CAMERA = "high:az=30,el=70,dist=1.0,fovy=40,offset=0.03/-0.02,roll=5"
DRAWN_CAMERA = "orbit:az=-90..90,el=35..75,offset=-0.05..0.05/0"
POSES_ARGV = ("--aux-azimuths=", f"--aux-camera={FIXED_CAMERA}", f"--aux-camera={DRAWN_CAMERA}")


def record_poses_dataset(root: Path, n_episodes: int = 3, *extra: str) -> Path:
    """Record a tiny buttons3d dataset with ``lpaf-record`` at ``root``: ``n_episodes`` of 6 steps (failed
    episodes kept), 48 px, the wrist camera, the cameras of :data:`POSES_ARGV`."""
    from lerobot_lpaf.tools.record import record

    record(
        [
            "--task=buttons3d",
            f"--repo-id={REPO_ID}",
            f"--root={root}",
            f"--num-episodes={n_episodes}",
            f"--image-size={IMAGE_SIZE}",
            "--max-steps=6",
            "--keep-failed",
            *POSES_ARGV,
            *extra,
        ]
    )
    return root


@pytest.fixture(scope="session")
def poses_root(tmp_path_factory) -> Path:
    """Root of a session-wide tiny lpaf-record recording with a fixed-pose (``global_high``) and a per-episode
    (``global_orbit``) auxiliary camera (:func:`record_poses_dataset`, 3 episodes)."""
    return record_poses_dataset(tmp_path_factory.mktemp("datasets") / "poses")


def make_config(meta, **overrides):
    """An LpafConfig with tiny sizes and features from dataset metadata ``meta``."""
    from lerobot.configs import FeatureType
    from lerobot.utils.feature_utils import dataset_to_policy_features

    from lerobot_lpaf.policy import LpafConfig

    cfg = LpafConfig(**{**TINY, **overrides})
    features = dataset_to_policy_features(meta.features)
    cfg.output_features = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
    cfg.input_features = {k: f for k, f in features.items() if k not in cfg.output_features}
    return cfg


@pytest.fixture
def tiny_config(mv_meta):
    return lambda **kw: make_config(mv_meta, **kw)


def dataset_batch(root: Path, chunk_size: int, batch_size: int = 4, seed: int = 0) -> dict:
    """One collated batch (raw, un-normalised) of the dataset at ``root`` with action chunks."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(REPO_ID, root=root, delta_timestamps={"action": [i / FPS for i in range(chunk_size)]})
    gen = torch.Generator().manual_seed(seed)
    loader = torch.utils.data.DataLoader(ds, batch_size=batch_size, shuffle=True, generator=gen)
    return next(iter(loader))


def processed_batch(cfg, meta, root: Path, batch_size: int = 4, seed: int = 0) -> dict:
    """A dataset batch passed through the lpaf preprocessor (tokenised task, normalised)."""
    from lerobot_lpaf.policy import make_lpaf_pre_post_processors

    pre, _ = make_lpaf_pre_post_processors(cfg, dataset_stats=meta.stats)
    return pre(dataset_batch(root, cfg.chunk_size, batch_size, seed))


def make_policy(meta, stage: str = "action", pretrained_path: str | None = None, **overrides):
    """A tiny LpafPolicy on the synthetic dataset's features (seeded)."""
    import torch

    from lerobot_lpaf.policy import LpafPolicy

    cfg = make_config(meta, training_stage=stage, **overrides)
    if pretrained_path is not None:
        cfg.pretrained_path = Path(pretrained_path)
    torch.manual_seed(0)
    return LpafPolicy(cfg, dataset_meta=meta)

"""Per-sample read time of a LeRobotDataset with an action chunk, on a multi-camera image-storage dataset.

LeRobot 0.6.1 decoded every camera's PNG of each chunk frame to return one column (about 28 ms of a 31 ms
sample on a 6-stream dataset); the plugin used to patch that. This prints what the installed LeRobot takes,
with and without the action chunk in the same run, so the chunk's cost is the difference. Usage::

    python examples/bench_dataset_query.py [--work DIR] [--streams 6] [--samples 200]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def make_dataset(root: Path, streams: int, episodes: int, frames: int, size: int) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    image = {"dtype": "image", "shape": (size, size, 3), "names": ["height", "width", "channels"]}
    features = {f"observation.images.cam{i}": dict(image) for i in range(streams)}
    features["observation.state"] = {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}
    features["action"] = {"dtype": "float32", "shape": (2,), "names": ["x", "y"]}
    ds = LeRobotDataset.create("lpaf_bench/query", 10, features, root=root, use_videos=False)
    rng = np.random.default_rng(0)
    for _ in range(episodes):
        for _ in range(frames):
            frame = {
                k: rng.integers(0, 255, (size, size, 3), dtype=np.uint8) for k in features if "images" in k
            }
            frame["observation.state"] = rng.random(2, dtype=np.float32)
            frame["action"] = rng.random(2, dtype=np.float32)
            frame["task"] = "bench"
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()


def time_per_sample(root: Path, chunk: int, samples: int) -> float:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    delta = {"action": [t / 10 for t in range(chunk)]} if chunk else None
    ds = LeRobotDataset("lpaf_bench/query", root=root, delta_timestamps=delta)
    idx = np.random.default_rng(1).integers(0, len(ds), samples)
    _ = ds[0]  # warm-up
    start = time.perf_counter()
    for i in idx:
        _ = ds[int(i)]
    return (time.perf_counter() - start) / samples * 1e3


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--work", type=Path, default=Path(tempfile.gettempdir()) / "lpaf_bench_query", help="scratch folder"
    )
    parser.add_argument("--streams", type=int, default=6, help="camera streams in the dataset")
    parser.add_argument("--samples", type=int, default=200, help="random samples timed per setting")
    parser.add_argument("--chunk", type=int, default=10, help="action chunk length (frames)")
    args = parser.parse_args(argv)
    import lerobot

    root = args.work / "data"
    shutil.rmtree(args.work, ignore_errors=True)
    make_dataset(root, args.streams, episodes=4, frames=50, size=96)
    plain = time_per_sample(root, 0, args.samples)
    chunked = time_per_sample(root, args.chunk, args.samples)
    print(f"command: {' '.join([Path(sys.argv[0]).name, *sys.argv[1:]])}")
    print(f"lerobot {lerobot.__version__}, {args.streams} image streams at 96x96, {args.samples} samples")
    print(
        f"| sample | ms per sample |\n|---|---|\n| no chunk | {plain:.2f} |\n| action chunk of {args.chunk} | {chunked:.2f} |"
    )


if __name__ == "__main__":
    main()

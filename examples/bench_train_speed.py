"""Training throughput of ``lerobot-train``: the default lpaf config vs lerobot's in-tree ACT.

Both train on the same synthetic LeRobotDataset (image storage, 96x96, a global and a wrist camera, 10 fps),
created once under ``--work``, with batch size 32, in the same run of this script. Throughput is read from
lerobot-train's own log lines (``updt_s`` = forward + backward + optimizer, ``data_s`` = waiting for the data
loader, per step, averaged over ``--log-freq`` steps); the first log window (warm-up) is dropped and the
median of the rest is reported as samples/s = batch / (updt_s + data_s). The wall time of each run (with the
process start-up) is printed too. Usage::

    python examples/bench_train_speed.py [--work DIR] [--lpaf-steps 200] [--act-steps 20]
        [--num-workers 0] [--batch-size 32] [--threads 0] [--lpaf-arg=--policy.vision_depth=2 ...]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO_ID = "lpaf_bench/synthetic"
# One lerobot-train log line: "step:10 ... data_s:0.020 prep_s:0.001 updt_s:0.034 ..." (field order varies).
LOG_LINE = re.compile(r"step:\S+ .*")
LOG_FIELD = re.compile(r"\b(updt_s|data_s):([\d.]+)")


def log_windows(text: str) -> list[tuple[float, float]]:
    """(updt_s, data_s) of each log window in lerobot-train's output."""
    rows = []
    for line in LOG_LINE.findall(text):
        fields = dict(LOG_FIELD.findall(line))
        if "updt_s" in fields and "data_s" in fields:
            rows.append((float(fields["updt_s"]), float(fields["data_s"])))
    return rows


def make_dataset(root: Path, episodes: int, frames: int, size: int) -> None:
    """A synthetic two-camera dataset: a textured table, a moving square, a zoomed wrist crop."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    image = {"dtype": "image", "shape": (size, size, 3), "names": ["height", "width", "channels"]}
    features = {
        "observation.images.global": image,
        "observation.images.wrist": dict(image),
        "observation.state": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
        "action": {"dtype": "float32", "shape": (2,), "names": ["x", "y"]},
    }
    rng = np.random.default_rng(0)
    table = rng.integers(30, 200, size=(size, size, 3), dtype=np.uint8)
    ds = LeRobotDataset.create(REPO_ID, 10, features, root=root, use_videos=False, image_writer_threads=2)
    for _ in range(episodes):
        pos, goal = rng.uniform(0.1, 0.9, 2), rng.uniform(0.1, 0.9, 2)
        for _ in range(frames):
            img = table.copy()
            cx, cy = (pos * (size - 16) + 8).astype(int)
            img[cy - 6 : cy + 6, cx - 6 : cx + 6] = (240, 50, 50)
            pad = np.pad(img, ((size // 4,) * 2, (size // 4,) * 2, (0, 0)), mode="edge")
            wrist = pad[cy : cy + size // 2, cx : cx + size // 2].repeat(2, 0).repeat(2, 1)
            action = pos + 0.1 * (goal - pos)
            ds.add_frame(
                {
                    "observation.images.global": img,
                    "observation.images.wrist": wrist,
                    "observation.state": (pos * 512).astype(np.float32),
                    "action": (action * 512).astype(np.float32),
                    "task": "push the block to the goal",
                }
            )
            pos = action
        ds.save_episode()
    ds.finalize()


def run_train(name: str, args: argparse.Namespace, policy_args: list[str], steps: int) -> dict:
    out = args.work / f"run_{name}"
    shutil.rmtree(out, ignore_errors=True)
    cmd = [
        str(Path(sys.executable).parent / "lerobot-train"),
        f"--dataset.repo_id={REPO_ID}",
        f"--dataset.root={args.work / 'dataset'}",
        *policy_args,
        f"--batch_size={args.batch_size}",
        f"--steps={steps}",
        f"--log_freq={args.log_freq}",
        f"--num_workers={args.num_workers}",
        "--save_checkpoint=false",
        "--policy.push_to_hub=false",
        "--policy.device=cpu",
        "--trackio.enable=false",
        f"--output_dir={out}",
    ]
    print("\n$ " + " ".join(cmd), flush=True)
    start = time.perf_counter()
    env = dict(os.environ)
    if args.threads:
        env["OMP_NUM_THREADS"] = str(args.threads)  # torch intra-op threads of lerobot-train
        print(f"  (OMP_NUM_THREADS={args.threads})")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:])
        raise SystemExit(f"{name}: lerobot-train failed ({proc.returncode})")
    rows = log_windows(proc.stdout + proc.stderr)
    if len(rows) < 2:
        raise SystemExit(f"{name}: found {len(rows)} log lines; use more steps or a smaller --log-freq")
    rows = rows[1:]  # drop the warm-up window
    updt = statistics.median(r[0] for r in rows)
    data = statistics.median(r[1] for r in rows)
    result = {
        "updt_s": updt,
        "data_s": data,
        "sps": args.batch_size / (updt + data),
        "wall_s": wall,
        "steps": steps,
    }
    print(
        f"{name}: {len(rows)} log windows, median update {updt:.3f} s/step + data {data:.3f} s/step -> "
        f"{result['sps']:.1f} samples/s; wall {wall:.1f} s for {steps} steps",
        flush=True,
    )
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "lpaf_bench")
    parser.add_argument("--size", type=int, default=96)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--frames", type=int, default=50)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--num-workers", type=int, default=0)
    parser.add_argument("--log-freq", type=int, default=10)
    parser.add_argument("--lpaf-steps", type=int, default=200)
    parser.add_argument("--act-steps", type=int, default=20)
    parser.add_argument("--lpaf-arg", action="append", default=[], help="extra lerobot-train flag for lpaf")
    parser.add_argument("--skip-act", action="store_true")
    parser.add_argument(
        "--threads",
        type=int,
        default=0,
        help="OMP_NUM_THREADS for both runs (0: torch's default); 1 is steadier on a busy machine",
    )
    args = parser.parse_args()
    print("command:", " ".join(["python", *sys.argv]))

    if not (args.work / "dataset" / "meta" / "info.json").exists():
        shutil.rmtree(args.work / "dataset", ignore_errors=True)
        start = time.perf_counter()
        make_dataset(args.work / "dataset", args.episodes, args.frames, args.size)
        print(
            f"dataset: {args.episodes} x {args.frames} frames at {args.size}x{args.size} "
            f"({time.perf_counter() - start:.1f} s)"
        )

    lpaf = run_train("lpaf", args, ["--policy.type=lpaf", *args.lpaf_arg], args.lpaf_steps)
    if args.skip_act:
        return
    act = run_train(
        "act",
        args,
        [
            "--policy.type=act",
            "--policy.pretrained_backbone_weights=null",
            "--policy.chunk_size=20",
            "--policy.n_action_steps=20",
        ],
        args.act_steps,
    )
    print(
        f"\nlpaf {lpaf['sps']:.1f} samples/s vs ACT (ResNet-18 from scratch) {act['sps']:.1f} samples/s: "
        f"{lpaf['sps'] / act['sps']:.1f}x (target >= 10x); batch {args.batch_size}, "
        f"num_workers {args.num_workers}, threads {args.threads or 'default'}, {args.size}x{args.size} global + wrist"
    )


if __name__ == "__main__":
    main()

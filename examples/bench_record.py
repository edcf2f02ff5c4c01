"""Benchmark of ``lpaf-record``: recorder throughput (episodes/min, frames/s) for both tasks.

Runs the real console script for each task into a fresh temporary dataset, then reloads the dataset to count
what was saved. Prints each command and its figures.

Usage::

    MUJOCO_GL=egl .venv/bin/python examples/bench_record.py [--episodes 10] [--image-size 96] [--aux -90,-45,45,90]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def bench(task: str, episodes: int, image_size: int, aux: str, extra: list[str], workdir: Path) -> dict:
    root = workdir / task
    exe = Path(sys.executable).parent / "lpaf-record"
    cmd = [str(exe) if exe.exists() else "lpaf-record", f"--task={task}", f"--repo-id=bench/{task}", f"--root={root}",
           f"--num-episodes={episodes}", f"--image-size={image_size}", f"--aux-azimuths={aux}", *extra]  # fmt: skip
    print("$ " + " ".join(cmd), flush=True)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{task}: lpaf-record failed ({r.returncode}):\n{r.stderr[-3000:]}")
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset(f"bench/{task}", root=root)
    log = json.loads((root / "meta" / "lpaf_record.json").read_text())
    n_cams = len(ds.meta.camera_keys)
    size_mb = sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 1e6
    out = {
        "task": task,
        "episodes": ds.num_episodes,
        "failed_dropped": len(log["failed_seeds"]),
        "frames": ds.num_frames,
        "cameras": n_cams,
        "wall_s": round(wall, 1),
        "episodes_per_min": round(60 * ds.num_episodes / wall, 1),
        "frames_per_s": round(ds.num_frames / wall, 1),
        "mean_episode_len": round(ds.num_frames / ds.num_episodes, 1),
        "dataset_mb": round(size_mb, 1),
    }
    print(json.dumps(out), flush=True)
    print(r.stdout.strip().splitlines()[-1], flush=True)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=10, help="episodes recorded per task")
    p.add_argument("--image-size", type=int, default=96)
    p.add_argument("--aux", default="-90,-45,45,90", help="auxiliary azimuths passed to --aux-azimuths")
    p.add_argument("--tasks", default="pusht3d,buttons3d")
    p.add_argument("--video", action="store_true", help="benchmark video storage instead of images")
    args = p.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="bench_record_"))
    try:
        rows = [
            bench(t, args.episodes, args.image_size, args.aux, ["--video"] if args.video else [], workdir)
            for t in args.tasks.split(",")
        ]
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    print("\n| task | episodes | frames | cameras | wall s (incl. start-up) | episodes/min | frames/s | MB |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['task']} | {r['episodes']} | {r['frames']} | {r['cameras']} | {r['wall_s']} | "
              f"{r['episodes_per_min']} | {r['frames_per_s']} | {r['dataset_mb']} |")  # fmt: skip


if __name__ == "__main__":
    main()

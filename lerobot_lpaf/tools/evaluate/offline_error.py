"""``lpaf-offline-error``: the paired-view offline action error of one or several policies, per azimuth.

The same held-out expert states, rendered at the same instants from many global viewpoints (a "probe" dataset
recorded by ``lpaf-record --aux-azimuths=-90,-80,...,90``), are fed to each policy one viewpoint at a time, as
the single global camera it would see at deployment (wrist camera and state unchanged). The predicted action
chunk is compared with the expert's recorded actions over ``--horizon`` steps.

    error(azimuth) = mean over frames and horizon steps of || a_pred - a_expert ||_2   (action units; px in PushT)

It needs no rollouts, has low variance (every policy sees exactly the same states) and runs in minutes, which
makes it the cheap first check that a policy depends on the global view and degrades when it moves.

Outputs under ``--output-dir``: ``offline_error.json`` (per policy and azimuth: mean error, its standard error,
frame count) and ``offline_error.png`` (error vs azimuth, one curve per policy).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.constants import ACTION, OBS_STATE
from tqdm import tqdm

from lerobot_lpaf.multiview.camera_meta import CameraStreamMeta, read_camera_meta
from lerobot_lpaf.paths import require_dataset_root
from lerobot_lpaf.tools.common.batches import ITEM_BOOKKEEPING, as_float_image
from lerobot_lpaf.tools.common.io import atomic_save_figure, atomic_write_json, policy_label
from lerobot_lpaf.tools.common.loading import load_policy

ACTION_PAD = f"{ACTION}_is_pad"


def global_streams_by_azimuth(root: Path) -> tuple[str, dict[float, str]]:
    """(reference key, {azimuth: stream key}) for every global stream of a probe dataset that differs from the
    reference camera by its azimuth alone (``--aux-azimuths``): streams at another elevation, distance, field of
    view, look-at offset or roll, or drawn per episode (``--aux-camera``), are left out."""
    meta = read_camera_meta(root)
    if not meta:
        raise ValueError(
            f"{root} has no meta/lpaf_cameras.json: the probe dataset must be recorded by lpaf-record, "
            "which stores each global stream's camera pose"
        )
    refs = [k for k, m in meta.items() if m.role == "reference"]
    if len(refs) != 1:
        raise ValueError(f"expected exactly one reference stream in {root}, found {refs}")
    ref = meta[refs[0]]

    def rest(m: CameraStreamMeta) -> tuple:  # the pose but its azimuth (None offset / roll: the default)
        return (m.elevation_deg, m.distance_m, m.fovy_deg, m.target_offset_m or (0.0, 0.0), m.roll_deg or 0.0)

    streams = {
        float(m.azimuth_deg): k
        for k, m in meta.items()
        if m.role in ("reference", "auxiliary")
        and not m.per_episode_pose
        and m.azimuth_deg is not None
        and rest(m) == rest(ref)
    }
    return refs[0], dict(sorted(streams.items()))


@torch.no_grad()
def offline_error(
    policy_path: str,
    dataset: LeRobotDataset,
    reference_key: str,
    streams: dict[float, str],
    frame_indices: list[int],
    horizon: int,
    batch_size: int = 32,
    device: str = "cpu",
) -> dict[float, dict[str, float]]:
    """Per-azimuth mean L2 error between predicted and expert action chunks, with its standard error."""
    policy, pre, post = load_policy(policy_path, device)
    all_stream_keys = set(streams.values())
    per_az: dict[float, list[np.ndarray]] = {az: [] for az in streams}
    for start in range(0, len(frame_indices), batch_size):
        items = [dataset[i] for i in frame_indices[start : start + batch_size]]
        expert = torch.stack([it[ACTION][:horizon] for it in items])  # (B, H, A)
        pad = torch.stack([it[ACTION_PAD][:horizon] for it in items])  # (B, H)
        for az, key in streams.items():
            batch = {
                k: torch.stack([it[k] for it in items])
                for k in items[0]
                if isinstance(items[0][k], torch.Tensor)
                and k not in all_stream_keys
                and k != ACTION
                and not k.endswith("_is_pad")
                and k not in ITEM_BOOKKEEPING
            }
            img = torch.stack([it[key] for it in items])
            batch[reference_key] = as_float_image(img)
            batch["task"] = [it["task"] for it in items]
            batch = pre(batch)
            chunk = policy.predict_action_chunk(batch)  # (B, chunk, A), normalized
            steps = min(horizon, chunk.shape[1])
            pred = torch.stack([post(chunk[:, t]) for t in range(steps)], dim=1).cpu()  # (B, H, A)
            err = torch.linalg.vector_norm(pred - expert[:, :steps], dim=-1)  # (B, H)
            valid = ~pad[:, :steps]
            per_frame = (err * valid).sum(1) / valid.sum(1).clamp(min=1)  # (B,)
            per_az[az].append(per_frame.numpy())
    out = {}
    for az, chunks in per_az.items():
        v = np.concatenate(chunks)
        out[az] = {
            "mean": float(v.mean()),
            "sem": float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0,
            "frames": len(v),
        }
    return out


def plot(results: dict[str, dict[float, dict[str, float]]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for label, per_az in results.items():
        az = np.array(sorted(per_az))
        m = np.array([per_az[a]["mean"] for a in az])
        s = np.array([per_az[a]["sem"] for a in az])
        ax.plot(az, m, marker="o", ms=3, label=label)
        ax.fill_between(az, m - 1.96 * s, m + 1.96 * s, alpha=0.2)
    ax.set_xlabel("global camera azimuth (deg)")
    ax.set_ylabel("action-chunk error (action units)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    atomic_save_figure(fig, path, dpi=120)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="lpaf-offline-error", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--policy.path",
        dest="policy_paths",
        action="append",
        required=True,
        help="a pretrained_model directory or Hub id; repeat for several policies",
    )
    p.add_argument("--labels", default=None, help="comma-separated labels, one per --policy.path")
    p.add_argument("--dataset.root", dest="root", required=True, help="probe dataset recorded by lpaf-record")
    p.add_argument("--dataset.repo_id", dest="repo_id", default="local/probe", help="its repo id")
    p.add_argument("--output-dir", required=True, help="where offline_error.json and .png are written")
    p.add_argument("--horizon", type=int, default=10, help="action steps compared per frame (default 10)")
    p.add_argument(
        "--max-frames",
        type=int,
        default=400,
        help="frames used, evenly spaced over the dataset (default 400)",
    )
    p.add_argument("--batch-size", type=int, default=32, help="frames per forward pass (default 32)")
    p.add_argument("--device", default="cpu", help="torch device (default cpu)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    root = require_dataset_root(args.root)
    labels = args.labels.split(",") if args.labels else [policy_label(p) for p in args.policy_paths]
    if len(labels) != len(args.policy_paths):
        raise SystemExit(
            f"--labels has {len(labels)} entries, expected one per --policy.path ({len(args.policy_paths)})"
        )
    reference_key, streams = global_streams_by_azimuth(root)
    probe_meta = LeRobotDataset(args.repo_id, root=root)
    fps = probe_meta.fps
    dataset = LeRobotDataset(
        args.repo_id, root=root, delta_timestamps={ACTION: [t / fps for t in range(args.horizon)]}
    )
    n = len(dataset)
    frames = sorted(set(np.linspace(0, n - 1, min(n, args.max_frames)).round().astype(int).tolist()))
    out_dir = Path(args.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict[float, dict[str, float]]] = {}
    t0 = time.perf_counter()
    for label, path in tqdm(list(zip(labels, args.policy_paths, strict=True)), desc="policies"):
        results[label] = offline_error(
            path, dataset, reference_key, streams, frames, args.horizon, args.batch_size, args.device
        )
        print(f"{label}: " + "  ".join(f"{az:+.0f}:{r['mean']:.1f}" for az, r in results[label].items()))
    payload = {
        "command": "lpaf-offline-error "
        + " ".join(f"--policy.path={p}" for p in args.policy_paths)
        + f" --dataset.root={root} --horizon={args.horizon} --max-frames={args.max_frames}",
        "dataset": str(root),
        "frames": len(frames),
        "horizon": args.horizon,
        "state_key": OBS_STATE,
        "policies": dict(zip(labels, args.policy_paths, strict=True)),
        "results": {lab: {f"{az:g}": r for az, r in per.items()} for lab, per in results.items()},
    }
    atomic_write_json(out_dir / "offline_error.json", payload)
    plot(results, out_dir / "offline_error.png", f"paired-view offline error ({len(frames)} frames)")
    print(f"wrote {out_dir / 'offline_error.json'} and offline_error.png in {time.perf_counter() - t0:.0f}s")


if __name__ == "__main__":
    main()

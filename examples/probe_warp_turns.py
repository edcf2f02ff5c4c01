"""What the `warp` fusion sees: its training-time turn search, and the turns its predictor gives per azimuth.

Two checks, each on real encoder tokens of an lpaf checkpoint:

``search``: for a checkpoint (typically the stage-1 one that stage 2 starts from) and a multiview dataset
recorded by ``lpaf-record``, the turn each auxiliary stream is best mapped onto the reference view with, using
the initial generator (an in-plane rotation), scored two ways over ``--frames`` frames:
  cos-raw      : 1 - cosine per token on the raw tokens (the paper's alignment loss);
  mse-centred  : squared error on tokens centred over the frames (what ``WarpFusion.search_angle`` uses).

``turns``: for a trained warp checkpoint and a probe dataset with one stream per azimuth (``lpaf-reproduce``'s
``data/probe``), the predicted turn per azimuth (mean and std over the frames) and the learned generator.

Usage::

    python examples/probe_warp_turns.py search --policy.path=<stage1>/pretrained_model --dataset.root=<train>
    python examples/probe_warp_turns.py turns --policy.path=<warp run>/pretrained_model --dataset.root=<probe>
"""

from __future__ import annotations

import argparse
import math

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_lpaf.multiview.camera_meta import read_camera_meta
from lerobot_lpaf.policy.fusion import WarpFusion
from lerobot_lpaf.tools.common.batches import as_float_image
from lerobot_lpaf.tools.common.loading import load_policy
from lerobot_lpaf.tools.evaluate.heatmap import global_tokens


def stream_tokens(policy, pre, items: list[dict], key: str) -> torch.Tensor:
    """(F, Ng, D) un-fused global tokens of the frames with the stream ``key`` as the global image (the first
    of :func:`lerobot_lpaf.tools.evaluate.heatmap.global_tokens`; the warp fusion reads only the global tokens)."""
    roles = policy.roles
    batch = {k: torch.stack([it[k] for it in items]) for k in roles.wrist}
    if policy.state_proj is not None:
        batch["observation.state"] = torch.stack([it["observation.state"] for it in items])
    batch[roles.reference] = torch.stack([as_float_image(it[key]) for it in items])
    batch["task"] = [it["task"] for it in items]
    batch = pre(batch)
    with torch.no_grad():
        return global_tokens(policy, batch[roles.reference], batch)[0]


def frames(dataset: LeRobotDataset, n: int) -> list[dict]:
    step = max(1, len(dataset) // n)
    return [dataset[i] for i in range(0, len(dataset), step)][:n]


def search(policy, pre, dataset: LeRobotDataset, n: int, angles: int) -> None:
    grid = policy.vision.token_grid(tuple(policy.config.image_features[policy.roles.reference].shape[1:]))
    tokens_n, dim = policy.num_visual_tokens, policy.vision.out_dim
    warp = WarpFusion(grid, tokens_n, dim, hidden_dim=8, pose_hidden_dim=8, search_angles=angles).eval()
    items = frames(dataset, n)
    ng = warp.num_global
    ref = stream_tokens(policy, pre, items, policy.roles.reference)[:, :ng]
    meta = read_camera_meta(dataset.root)
    candidates = warp.candidate_turns()  # (K,)
    print(
        f"{len(items)} frames; best candidate turn (deg) of {angles}, initial generator (in-plane rotation)"
    )
    print(f"{'stream':28s} {'azimuth':>8s} {'cos-raw':>8s} {'mse-centred':>12s}")
    for key in policy.roles.auxiliary:
        aux = stream_tokens(policy, pre, items, key)
        scores = {}
        for name, inputs, target, kind in (
            ("cos-raw", aux, ref, "cos"),
            ("mse-centred", aux - aux.mean(0, keepdim=True), ref - ref.mean(0, keepdim=True), "mse"),
        ):
            per_turn = warp.turn_scores(inputs, target, kind)  # (K,)
            scores[name] = math.degrees(float(candidates[per_turn.argmin()]))
        azimuth = meta[key].azimuth_deg if key in meta else float("nan")
        print(f"{key:28s} {azimuth:8.0f} {scores['cos-raw']:8.0f} {scores['mse-centred']:12.0f}")


def turns(policy, pre, dataset: LeRobotDataset, n: int) -> None:
    if not isinstance(policy.fusion, WarpFusion):
        raise SystemExit(
            f"turns needs a warp-fusion checkpoint; this one has fusion_type={policy.config.fusion_type!r}"
        )
    meta = read_camera_meta(dataset.root)
    streams = sorted(
        ((m.azimuth_deg, k) for k, m in meta.items() if m.role in ("reference", "auxiliary")),
        key=lambda t: t[0],
    )
    items = frames(dataset, n)
    gen = policy.fusion.generator.detach().numpy().round(3).tolist()
    print(f"learned generator G: {gen}\n{len(items)} frames")
    print(f"{'azimuth':>8s} {'predicted turn (deg): mean':>28s} {'std':>6s}")
    for azimuth, key in streams:
        with torch.no_grad():
            angle = torch.rad2deg(policy.fusion.predict_angle(stream_tokens(policy, pre, items, key)))
        print(f"{azimuth:8.0f} {float(angle.mean()):28.1f} {float(angle.std()):6.1f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("check", choices=("search", "turns"), help="which check (see the module docstring)")
    p.add_argument(
        "--policy.path", dest="policy_path", required=True, help="an lpaf pretrained_model directory"
    )
    p.add_argument("--dataset.root", dest="root", required=True, help="a dataset recorded by lpaf-record")
    p.add_argument(
        "--dataset.repo_id", dest="repo_id", default="local/data", help="its repo id (any, offline)"
    )
    p.add_argument("--frames", type=int, default=24, help="frames, evenly spread over the dataset")
    p.add_argument("--angles", type=int, default=36, help="search: candidate turns over the full circle")
    args = p.parse_args()
    policy, pre, _ = load_policy(args.policy_path, required_type="lpaf", tool="probe_warp_turns")
    dataset = LeRobotDataset(args.repo_id, root=args.root)
    if args.check == "search":
        search(policy, pre, dataset, args.frames, args.angles)
    else:
        turns(policy, pre, dataset, args.frames)


if __name__ == "__main__":
    main()

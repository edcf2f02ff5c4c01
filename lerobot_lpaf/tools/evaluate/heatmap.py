"""``lpaf-heatmap``: per-patch latent similarity between the reference view and auxiliary views (paper Fig. 3).

For a trained ``lpaf`` policy and a few frames of a multiview dataset recorded by ``lpaf-record`` (every global
stream rendered at the same instant), each auxiliary global stream is compared with the reference stream in the
policy's latent space, patch by patch::

    without fusion(p) = cos( E(aux)_p,         E(ref)_p )
    with fusion(p)    = cos( F(E(aux), E(wrist))_p, E(ref)_p )

``E`` are the vision-encoder tokens exactly as the policy computes them (:meth:`LpafPolicy.encode_views`: the
encoder + the global camera slot's embedding, the tokens the alignment loss of stage 2 compares), ``F`` the
fusion module applied as at inference: on the concatenated global + wrist token sequence, of which the global
part is kept. The auxiliary image is fed the way a moved global camera reaches the policy at deployment: under
the reference key, through the policy's saved preprocessor (same normalisation as the reference). A fusion
that learned its job turns the blue (dissimilar) patches of the "without" map red in the "with" map.

Outputs under ``--output-dir``:
    heatmap_frame_<index>.png   one figure per frame: reference image | auxiliary image + "without fusion" map |
                                auxiliary image + "with fusion" map, one row per auxiliary stream (auxiliary image in
                                grey under a RdBu_r map: red = high, blue = low, fixed range [-1, 1]).
    heatmap.json                per frame and stream: mean similarity without / with fusion and the patch maps;
                                per stream means over the frames; the command.

Example::

    lpaf-heatmap --policy.path=outputs/train/lpaf_s2/checkpoints/last/pretrained_model \\
        --dataset.root=data/pusht3d_mv --frames=0,25,50 --output-dir=outputs/heatmap
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor

from lerobot_lpaf.multiview.camera_meta import CAMERA_META_FILE, CameraStreamMeta, read_camera_meta
from lerobot_lpaf.paths import require_dataset_root
from lerobot_lpaf.policy.fusion import WarpFusion
from lerobot_lpaf.tools.common.batches import as_float_image
from lerobot_lpaf.tools.common.cli import HelpFormatter
from lerobot_lpaf.tools.common.io import atomic_save_figure, atomic_write_json
from lerobot_lpaf.tools.common.loading import load_policy

HEATMAP_JSON = "heatmap.json"
RESULTS_FORMAT = "lpaf-heatmap/1"
DEFAULT_NUM_FRAMES = 3
# Show a progress bar from this many frames on.
PROGRESS_MIN_FRAMES = 5


# ----------------------------------------------------------------------------------------------------------
# Inputs: policy, dataset streams, frames
# ----------------------------------------------------------------------------------------------------------


def dataset_camera_meta(root: Path) -> dict[str, CameraStreamMeta]:
    """The dataset's ``meta/lpaf_cameras.json``.

    Raises:
        ValueError: the dataset has none (it was not recorded by lpaf-record).
    """
    meta = read_camera_meta(root)
    if not meta:
        raise ValueError(
            f"{root} has no {CAMERA_META_FILE}: lpaf-heatmap needs a multiview dataset recorded by lpaf-record, "
            "which stores each stream's role (reference / auxiliary / wrist) and camera pose."
        )
    return meta


def resolve_aux_keys(
    camera_meta: Mapping[str, CameraStreamMeta], requested: Sequence[str] | None, dataset_keys: Sequence[str]
) -> list[str]:
    """The streams to compare with the reference: ``requested`` (each must be a global stream of the dataset:
    auxiliary, or the reference itself as a sanity check) or, when None, every auxiliary stream.

    Raises:
        ValueError: an unknown key (naming the available ones), or no auxiliary stream at all.
    """
    global_streams = [
        k
        for k in dataset_keys  # in the dataset's order, as the policy sees them
        if k in camera_meta and camera_meta[k].role in ("reference", "auxiliary")
    ]
    auxiliary = [k for k in global_streams if camera_meta[k].role == "auxiliary"]
    if requested is None:
        if not auxiliary:
            raise ValueError(
                f"the dataset has no auxiliary global stream in {CAMERA_META_FILE}; global streams found: "
                f"{global_streams}."
            )
        return auxiliary
    unknown = [k for k in requested if k not in global_streams]
    if unknown:
        raise ValueError(
            f"--aux-keys: unknown auxiliary stream(s) {unknown}; available global streams of the dataset: "
            f"{global_streams} (the short form 'global_p45' works too)."
        )
    return list(dict.fromkeys(requested))


def expand_key(key: str) -> str:
    """``global_p45`` -> ``observation.images.global_p45``; full keys unchanged."""
    from lerobot.utils.constants import OBS_IMAGES

    key = key.strip()
    return key if key.startswith("observation.") else f"{OBS_IMAGES}.{key}"


def parse_frames(text: str | None, num_frames: int) -> list[int]:
    """Frame indices from ``"0,25,50"``; None: :data:`DEFAULT_NUM_FRAMES` evenly spaced over the dataset.

    Raises:
        ValueError: a malformed list or an index outside ``[0, num_frames)``.
    """
    if num_frames <= 0:
        raise ValueError("the dataset has no frames.")
    if text is None:
        count = min(DEFAULT_NUM_FRAMES, num_frames)
        return sorted(set(np.linspace(0, num_frames - 1, count).round().astype(int).tolist()))
    try:
        frames = [int(t) for t in text.split(",") if t.strip()]
    except ValueError as err:
        raise ValueError(
            f"--frames: expected a comma list of frame indices like 0,25,50, found {text!r}."
        ) from err
    if not frames:
        raise ValueError(f"--frames: expected a comma list of frame indices like 0,25,50, found {text!r}.")
    bad = [f for f in frames if not 0 <= f < num_frames]
    if bad:
        raise ValueError(
            f"--frames: frame index {bad[0]} is out of range: the dataset has {num_frames} frames "
            f"(indices 0..{num_frames - 1})."
        )
    return list(dict.fromkeys(frames))


# ----------------------------------------------------------------------------------------------------------
# Similarity maps
# ----------------------------------------------------------------------------------------------------------


def token_grid(policy: Any, num_tokens: int, image_hw: tuple[int, int]) -> tuple[int, int]:
    """(rows, cols) of the patch tokens of one global image: the ViT's patch grid, else the factorisation of
    ``num_tokens`` closest to the image's aspect ratio (timm ViTs and CNN feature maps)."""
    patch = getattr(policy.vision, "patch_size", None)
    if isinstance(patch, int) and (image_hw[0] // patch) * (image_hw[1] // patch) == num_tokens:
        return image_hw[0] // patch, image_hw[1] // patch
    aspect = image_hw[0] / image_hw[1]
    pairs = [(r, num_tokens // r) for r in range(1, num_tokens + 1) if num_tokens % r == 0]
    return min(pairs, key=lambda rc: abs(math.log(rc[0] / rc[1] / aspect)))


def global_tokens(policy: Any, global_images: Tensor, batch: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
    """(un-fused, fused) encoder tokens of the global view, (B, Ng, Dv) each.

    ``global_images`` (B, 3, H, W) go through :meth:`LpafPolicy.encode_views` with the batch's wrist views; the
    fusion runs on the whole global + wrist sequence (as in ``predict_action_chunk``) and the first ``Ng``
    (global) tokens of both sequences are returned.
    """
    tokens = policy.encode_views(global_images, batch)  # (B, N, Dv), N = Ng + wrist tokens
    fused = policy.fusion(tokens)  # (B, N, Dv)
    n_global = policy.token_counts[0]
    return tokens[:, :n_global], fused[:, :n_global]


@dataclass
class FrameMaps:
    """Similarity maps of one frame. Images are (H, W, 3) float in [0, 1]; maps (rows, cols) in [-1, 1]."""

    frame: int
    episode_index: int
    reference_image: np.ndarray
    aux_images: dict[str, np.ndarray] = field(default_factory=dict)
    without_fusion: dict[str, np.ndarray] = field(default_factory=dict)
    with_fusion: dict[str, np.ndarray] = field(default_factory=dict)
    # The fusion resamples the global tokens onto the reference view's grid (warp): its maps belong on the
    # reference image, not on the auxiliary one.
    fused_on_reference_grid: bool = False


def _to_hwc(img: Tensor) -> np.ndarray:
    return as_float_image(img).permute(1, 2, 0).clamp(0, 1).cpu().numpy()


@torch.no_grad()
def frame_maps(policy: Any, pre: Any, item: Mapping[str, Any], aux_keys: Sequence[str]) -> FrameMaps:
    """Similarity maps of one dataset item (``dataset[i]``) for each stream of ``aux_keys``.

    One preprocessed batch holds the reference view then every auxiliary view under the reference key (B = 1 +
    K), with the item's wrist views, state and task repeated; one encoder call gives all tokens.
    """
    roles = policy.roles
    streams = [roles.reference, *aux_keys]
    global_keys = set(roles.global_keys) | set(streams)
    bsize = len(streams)
    batch: dict[str, Any] = {
        k: v.unsqueeze(0).expand(bsize, *v.shape).clone()
        for k, v in item.items()
        if isinstance(v, Tensor) and k in policy.config.input_features and k not in global_keys
    }
    batch[roles.reference] = torch.stack([as_float_image(item[k]) for k in streams])  # (1+K, 3, H, W)
    batch["task"] = [item.get("task", "")] * bsize
    batch = pre(batch)
    unfused, fused = global_tokens(policy, batch[roles.reference], batch)  # (1+K, Ng, Dv) each
    height, width = item[roles.reference].shape[-2:]
    grid = token_grid(policy, unfused.shape[1], (height, width))
    target = unfused[:1]  # (1, Ng, Dv) the reference view's tokens
    sim_without = F.cosine_similarity(unfused[1:], target, dim=-1).clamp(-1, 1)  # (K, Ng)
    sim_with = F.cosine_similarity(fused[1:], target, dim=-1).clamp(-1, 1)  # (K, Ng)
    out = FrameMaps(
        frame=int(item["index"]),
        episode_index=int(item["episode_index"]),
        reference_image=_to_hwc(item[roles.reference]),
        fused_on_reference_grid=isinstance(policy.fusion, WarpFusion),
    )
    for i, key in enumerate(aux_keys):
        out.aux_images[key] = _to_hwc(item[key])
        out.without_fusion[key] = sim_without[i].reshape(grid).cpu().numpy()
        out.with_fusion[key] = sim_with[i].reshape(grid).cpu().numpy()
    return out


def check_inputs(policy: Any, dataset_features: Mapping[str, Any], aux_keys: Sequence[str]) -> None:
    """The dataset must hold the policy's reference and wrist streams, and every compared stream at the
    reference's image size (the patches are compared one to one).

    Raises:
        ValueError: naming the missing streams or the differing shapes.
    """
    roles = policy.roles
    missing = [k for k in (roles.reference, *roles.wrist) if k not in dataset_features]
    if missing:
        raise ValueError(
            f"the policy reads the camera streams {[roles.reference, *roles.wrist]} but the dataset lacks "
            f"{missing}; its image streams: {[k for k in dataset_features if k.startswith('observation.images')]}."
        )
    expected = tuple(policy.config.stream_features[roles.reference].shape)  # (C, H, W)
    for key in (roles.reference, *aux_keys):
        hwc = tuple(dataset_features[key]["shape"])
        chw = (hwc[2], hwc[0], hwc[1]) if len(hwc) == 3 and hwc[2] == 3 else hwc
        if chw != expected:
            raise ValueError(
                f"stream {key} has images of shape {chw} (C, H, W) but the policy's reference camera was built "
                f"for {expected}."
            )


# ----------------------------------------------------------------------------------------------------------
# Figure
# ----------------------------------------------------------------------------------------------------------


def _short(key: str) -> str:
    return key.removeprefix("observation.images.")


def _upsample(sim: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    t = torch.from_numpy(np.ascontiguousarray(sim, dtype=np.float32))[None, None]  # (1, 1, rows, cols)
    return F.interpolate(t, size=hw, mode="bilinear", align_corners=False)[0, 0].clamp(-1, 1).numpy()


def plot_frame(maps: FrameMaps, reference_key: str, path: Path, alpha: float = 0.55, dpi: int = 120) -> Path:
    """Write the figure of one frame (see module docstring) atomically to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    keys = list(maps.aux_images)
    scale = ScalarMappable(norm=Normalize(-1.0, 1.0), cmap="RdBu_r")  # opaque colours for the colorbar
    fig, axes = plt.subplots(
        len(keys), 3, figsize=(10.5, 3.2 * len(keys)), squeeze=False, layout="constrained"
    )
    hw = maps.reference_image.shape[:2]
    for row, key in enumerate(keys):
        ax = axes[row, 0]
        ax.imshow(maps.reference_image)
        ax.set_title(f"reference: {_short(reference_key)}", fontsize=9)
        for col, (name, sims) in enumerate(
            (("without fusion", maps.without_fusion[key]), ("with fusion", maps.with_fusion[key])), start=1
        ):
            ax = axes[row, col]
            on_reference = col == 2 and maps.fused_on_reference_grid
            under = maps.reference_image if on_reference else maps.aux_images[key]
            # Grey image underneath, so that only the map carries colour (a red object is not "high").
            ax.imshow(under @ np.array([0.299, 0.587, 0.114]), cmap="gray", vmin=0.0, vmax=1.0)
            ax.imshow(_upsample(sims, hw), cmap=scale.cmap, norm=scale.norm, alpha=alpha)
            where = " (resampled onto the reference grid)" if on_reference else ""
            ax.set_title(f"{_short(key)} {name}{where}\nmean cos sim {float(sims.mean()):+.3f}", fontsize=9)
        fig.colorbar(scale, ax=axes[row, 1:].tolist(), shrink=0.85, label="cosine similarity to reference")
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"frame {maps.frame} (episode {maps.episode_index})", fontsize=10)
    return atomic_save_figure(fig, path, dpi=dpi)


# ----------------------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="lpaf-heatmap",
        description=(
            "Per-patch cosine similarity between the reference view's encoder tokens and each auxiliary view's "
            "tokens, without and with the LPAF fusion module (paper Fig. 3): one PNG per frame and heatmap.json."
        ),
        epilog="Example: lpaf-heatmap --policy.path=outputs/train/lpaf_s2/checkpoints/last/pretrained_model "
        "--dataset.root=data/pusht3d_mv --frames=0,25,50 --output-dir=outputs/heatmap",
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "--policy.path",
        dest="policy_path",
        required=True,
        metavar="PATH",
        help="the lpaf policy: a pretrained_model directory (with its saved preprocessor) or a Hub id.",
    )
    p.add_argument(
        "--dataset.root",
        dest="root",
        required=True,
        type=Path,
        help="root of a multiview LeRobotDataset recorded by lpaf-record (with meta/lpaf_cameras.json).",
    )
    p.add_argument(
        "--dataset.repo_id",
        dest="repo_id",
        default="local/multiview",
        help="repo id of that dataset (only used as its name; the data is read from --dataset.root).",
    )
    p.add_argument(
        "--frames",
        default=None,
        help=f"comma list of global frame indices, e.g. 0,25,50 (default: {DEFAULT_NUM_FRAMES} evenly "
        "spaced over the dataset).",
    )
    p.add_argument(
        "--aux-keys",
        default=None,
        help="comma list of global streams to compare with the reference, full keys or short names "
        "(global_p45); the reference stream itself is allowed as a sanity check (similarity 1). "
        "(default: every auxiliary stream of meta/lpaf_cameras.json).",
    )
    p.add_argument(
        "--output-dir", required=True, type=Path, help="where the PNGs and heatmap.json are written."
    )
    p.add_argument("--alpha", type=float, default=0.55, help="opacity of the similarity map over the image.")
    p.add_argument("--dpi", type=int, default=120, help="resolution of the PNGs.")
    p.add_argument("--device", default="cpu", help="torch device for the policy.")
    return p


@dataclass
class HeatmapResult:
    """What :func:`run` wrote: the figures, the JSON and its payload."""

    images: list[Path]
    json_path: Path
    payload: dict[str, Any]


def run(argv: Sequence[str] | None = None) -> HeatmapResult:
    """Parse ``argv``, compute the maps and write the outputs (errors raise ValueError)."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if not 0.0 <= args.alpha <= 1.0:
        parser.error(f"--alpha: expected a number in [0, 1], found {args.alpha}")
    root = require_dataset_root(args.root)
    camera_meta = dataset_camera_meta(root)
    dataset = LeRobotDataset(args.repo_id, root=root)
    features = dataset.meta.features
    requested = (
        None if args.aux_keys is None else [expand_key(k) for k in args.aux_keys.split(",") if k.strip()]
    )
    aux_keys = resolve_aux_keys(camera_meta, requested, list(features))
    frames = parse_frames(args.frames, len(dataset))

    # The tool reads the fusion module and the encoder tokens of LPAF: another policy type is refused.
    policy, pre, _ = load_policy(args.policy_path, args.device, required_type="lpaf", tool="lpaf-heatmap")
    check_inputs(policy, features, aux_keys)

    out_dir: Path = args.output_dir
    images: list[Path] = []
    records: list[dict[str, Any]] = []
    grid: tuple[int, int] | None = None
    for index in tqdm(
        frames, desc="lpaf-heatmap frames", unit="frame", disable=len(frames) < PROGRESS_MIN_FRAMES
    ):
        maps = frame_maps(policy, pre, dataset[index], aux_keys)
        grid = next(iter(maps.without_fusion.values())).shape
        png = plot_frame(
            maps, policy.roles.reference, out_dir / f"heatmap_frame_{index:06d}.png", args.alpha, args.dpi
        )
        images.append(png)
        records.append(
            {
                "frame": index,
                "episode_index": maps.episode_index,
                "image": png.name,
                "streams": {
                    key: {
                        "mean_without_fusion": float(maps.without_fusion[key].mean()),
                        "mean_with_fusion": float(maps.with_fusion[key].mean()),
                        "map_without_fusion": np.round(maps.without_fusion[key], 5).tolist(),
                        "map_with_fusion": np.round(maps.with_fusion[key], 5).tolist(),
                    }
                    for key in aux_keys
                },
            }
        )
    summary = {
        key: {
            m: float(np.mean([r["streams"][key][m] for r in records]))
            for m in ("mean_without_fusion", "mean_with_fusion")
        }
        for key in aux_keys
    }
    payload = {
        "format": RESULTS_FORMAT,
        "command": shlex.join(["lpaf-heatmap", *argv]),
        "policy": str(args.policy_path),
        "fusion_type": policy.config.fusion_type,
        "training_stage": policy.config.training_stage,
        "dataset": {"root": str(root), "repo_id": args.repo_id, "frames": len(dataset)},
        "reference_key": policy.roles.reference,
        "aux_keys": aux_keys,
        "token_grid": list(grid) if grid else None,
        "similarity": "per-patch cosine similarity to the reference view's un-fused encoder tokens",
        "frames": records,
        "summary": summary,
    }
    json_path = atomic_write_json(out_dir / HEATMAP_JSON, payload)
    return HeatmapResult(images=images, json_path=json_path, payload=payload)


def main(argv: Sequence[str] | None = None) -> None:
    try:
        result = run(argv)
    except (ValueError, FileNotFoundError) as err:
        raise SystemExit(f"lpaf-heatmap: error: {err}") from err
    width = max(len(_short(k)) for k in result.payload["summary"])
    print(f"{'stream':<{width}}  without fusion  with fusion   (mean cosine similarity to the reference)")
    for key, s in result.payload["summary"].items():
        print(f"{_short(key):<{width}}  {s['mean_without_fusion']:+14.3f}  {s['mean_with_fusion']:+11.3f}")
    print(f"wrote {len(result.images)} figure(s) and {result.json_path}")


if __name__ == "__main__":
    main()

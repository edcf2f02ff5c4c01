"""The regressor experiments' shared setup (``train_regressor_only.py``, ``train_regressor_warmup.py``, the probes): a
new corner regressor in a loaded policy, what it reads, an endless stream of preprocessed training batches, and
the training loop that saves copies of the checkpoint."""

from __future__ import annotations

import dataclasses
import shutil
import time
from collections.abc import Callable, Collection, Iterator
from pathlib import Path

import torch
import torch.nn.functional as F
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_lpaf.policy import homography as hg
from lerobot_lpaf.policy.fusion import CornerRegressor

# What the regressor reads (--regressor-input of the experiments): the policy's own input (each channel matched to
# the template), or each channel's local contrast (homography.local_contrast at the refinement's window: a large
# area of one new colour, a floor, gives zeros inside it and keeps only its edges).
REGRESSOR_INPUTS = ("matched", "local_contrast")


def set_regressor_input(policy, kind: str) -> None:
    """Make the rectify fusion's regressor read ``kind`` (``REGRESSOR_INPUTS``) in this process (an instance
    attribute over ``match_photometry``: not saved with the checkpoint, so a probe of it passes the same flag)."""
    if kind not in REGRESSOR_INPUTS:
        raise ValueError(f"--regressor-input must be one of {REGRESSOR_INPUTS}, found {kind!r}")
    f = policy.fusion
    if kind == "local_contrast":
        f.match_photometry = lambda images: hg.local_contrast(f._small(images), f.contrast_window)


def new_regressor(policy) -> None:
    """Replace the rectify fusion's corner regressor by a new one of the same sizes (seeded: torch seed 0)."""
    r = policy.fusion.regressor
    torch.manual_seed(0)
    policy.fusion.regressor = CornerRegressor(r.size, r.features[2].out_channels, r.head[0].out_features)


# What the refinement fits on (--fit-on of the probes): the pixels (the policy's), each channel's local contrast,
# or its magnitude (an edge's strength whichever side is brighter: a floor lighter or darker than the template's).
# "region_bias": the pixels against a template whose colour regions (k-means of its colours) each take the bias
# the image shows inside them at the current corners (a floor, a table of another colour), re-estimated once.
FIT_INPUTS = ("pixels", "local_contrast", "abs_local_contrast", "region_bias")


def set_fit_input(kind: str, window: int = 9) -> None:
    """Make the rectify refinement (``homography.refine_scored``, in this process) fit the images and the template
    after ``kind`` (``FIT_INPUTS``); the fit's score stays the pixels' ZNCC, so the confidence check and its
    threshold are the policy's."""
    if kind not in FIT_INPUTS:
        raise ValueError(f"--fit-on must be one of {FIT_INPUTS}, found {kind!r}")
    if kind == "pixels":
        return
    refine_scored = hg.refine_scored
    if kind == "region_bias":
        hg.refine_scored = _region_bias_fit(refine_scored)
        return

    def transform(x):
        lcn = hg.local_contrast(x.float(), window)
        return lcn.abs() if kind == "abs_local_contrast" else lcn

    def fitted(images, template, corners, iters=(8, 4), sizes=(24, 48)):
        refined, _ = refine_scored(transform(images), transform(template), corners, iters, sizes)
        return refined, hg.ncc_score(images, template, refined, sizes[-1])

    hg.refine_scored = fitted


def colour_regions(template: torch.Tensor, k: int = 3, iters: int = 10) -> torch.Tensor:
    """k-means of the pixel colours of ``template`` (1, C, h, w), started at the grey quantiles: one-hot regions
    (1, k, h, w)."""
    x = template[0].flatten(1).T.float()  # (P, C)
    order = x.mean(1).argsort()
    centres = x[order[((torch.arange(k) + 0.5) / k * len(order)).long()]]
    for _ in range(iters):
        labels = torch.cdist(x, centres).argmin(1)
        centres = torch.stack(
            [x[labels == j].mean(0) if (labels == j).any() else centres[j] for j in range(k)]
        )
    return F.one_hot(labels, k).T.float().view(1, k, *template.shape[-2:])


def region_adapted(
    images: torch.Tensor, template: torch.Tensor, corners: torch.Tensor, regions: torch.Tensor
):
    """``template`` (1, C, h, w) with each region of ``regions`` (1, K, h, w) shifted by the median colour the
    rectified ``images`` (B, C, H, W) show in its interior (eroded by a pixel) minus the template's there: (B, C,
    h, w). A region that the images cover in fewer than 10 pixels keeps the template's colour."""
    h, w = template.shape[-2:]
    mask, grid = hg._project(hg._h_of(corners.float()), h, w)  # (B, 1, P), (B, h, w, 2)
    sampled = F.grid_sample(images.float(), grid, align_corners=False).flatten(2)  # (B, C, P)
    inner = -F.max_pool2d(-regions, 3, 1, 1)  # eroded regions (1, K, h, w)
    t = template.float().flatten(2)[0]  # (C, P)
    out = template.float().expand(images.shape[0], -1, -1, -1).clone()
    for j in range(regions.shape[1]):
        region = regions[0, j].flatten().bool()
        t_med = t[:, inner[0, j].flatten().bool()].median(1).values if inner[0, j].any() else None
        for b in range(images.shape[0]):
            sel = inner[0, j].flatten().bool() & mask[b, 0].bool()
            if t_med is None or sel.sum() < 10:
                continue
            delta = sampled[b][:, sel].median(1).values - t_med  # (C,)
            out[b].flatten(1)[:, region] += delta[:, None]
    return out


def _region_bias_fit(refine_scored):
    """``homography.refine_scored`` against :func:`region_adapted` templates: adapted at the starting corners,
    fitted, adapted again at the fit and fitted from it; scored against the last adapted template."""
    cache: dict = {}

    def fitted(images, template, corners, iters=(8, 4), sizes=(24, 48)):
        key = (id(template), template._version if not template.is_inference() else None)
        if cache.get("key") != key:
            cache["key"], cache["regions"] = key, colour_regions(template)
        out = corners
        for _ in range(2):
            adapted = region_adapted(images, template, out, cache["regions"])
            out, score = refine_scored(images, adapted, out, iters, sizes)
        return out, score

    return fitted


def floor_region(template: torch.Tensor) -> torch.Tensor:
    """The mean view's floor: the region of :func:`colour_regions` that covers most of its outer frame (a
    static camera's surroundings), (1, C, h, w) -> (1, 1, h, w) in {0, 1}."""
    regions = colour_regions(template)
    frame = torch.ones_like(regions[:, :1])
    frame[..., 1:-1, 1:-1] = 0
    return regions[:, (regions * frame).sum((-2, -1)).argmax(1)]


def recolour_floor(
    policy, sel, corners: torch.Tensor, floor: torch.Tensor, probability: float, generator: torch.Generator
):
    """``sel.inputs`` (B, 3, H, W) with the mean view's ``floor`` (1, 1, s, s) (:func:`floor_region` of the
    policy's template, made once by the caller), carried into each input's frame by the inverse of its rectifying
    ``corners`` (B, 4, 2) and extended beyond the mean view's edges,
    recoloured with ``probability`` per sample: in [0, 1] (the row's stream range), its pixels times the gain
    that takes its mean colour to a uniform random colour in [0.05, 0.95]^3 (shading kept; the gain clamped to
    [0.2, 8]). A floor of another colour, drawn per sample from the training data of one room."""
    from lerobot_lpaf.multiview.transform import SYNTHETIC_VIEWS

    b, _, h, w = sel.inputs.shape
    masks = hg.warp_images(floor.expand(b, -1, -1, -1), hg.invert_corners(corners.float()), (h, w), "border")
    streams = [policy.roles.reference if key == SYNTHETIC_VIEWS else key for key in sel.keys]
    out = sel.inputs.clone()
    for i, key in enumerate(streams):
        rows = (sel.view_index == i).nonzero().flatten()
        if not len(rows):
            continue
        rng = policy._stream_range(key)
        unit = rng.to_unit(sel.inputs[rows]).float()  # (n, 3, H, W)
        m = masks[rows]  # (n, 1, H, W)
        mean = (unit * m).sum((-2, -1)) / m.sum((-2, -1)).clamp_min(1.0)  # (n, 3)
        new = torch.rand((len(rows), 3), generator=generator) * 0.9 + 0.05
        on = (torch.rand((len(rows), 1), generator=generator) < probability).float()
        gain = 1 + on * ((new / mean.clamp_min(1e-3)).clamp(0.2, 8.0) - 1)  # (n, 3)
        field = 1 + m * (gain[..., None, None] - 1)  # (n, 3, H, W)
        out[rows] = rng.from_unit((unit * field).clamp(0.0, 1.0)).to(out.dtype)
    return dataclasses.replace(sel, inputs=out)


def training_batches(policy, pre, data: str, batch_size: int) -> Iterator[dict]:
    """Shuffled batches of the LeRobotDataset at ``data`` through the policy's preprocessor ``pre``, without end;
    gives the policy's augmentation the dataset's image statistics (what lerobot-train passes it)."""
    ds = LeRobotDataset("local/train", root=data)
    policy.augment.image_stats = {
        k: {s: torch.as_tensor(v) for s, v in st.items()} for k, st in ds.meta.stats.items()
    }
    policy.augment.ranges = {}
    loader = torch.utils.data.DataLoader(
        ds, batch_size=batch_size, shuffle=True, num_workers=1, drop_last=True
    )
    while True:
        for raw in loader:
            raw.pop("task", None)
            yield pre({**raw, "task": ["x"] * batch_size})


def train_regressor(
    policy,
    checkpoint: str,
    out: str,
    steps: int,
    lr: float,
    loss_of: Callable[[int], tuple[torch.Tensor, dict]],
    save_at: Collection[int] = (),
    update: bool = False,
) -> None:
    """``steps`` Adam steps (``lr``) on the rectify fusion's regressor of ``policy`` of the loss ``loss_of(step)``
    gives with its info (``pose_loss`` printed every 50 steps); ``update``: ``policy.update()`` after each, as
    lerobot-train does. Saves ``<out>_<step>`` (a copy of ``checkpoint`` with the policy's weights) at the steps of
    ``save_at`` and the last."""
    opt = torch.optim.Adam(policy.fusion.regressor.parameters(), lr=lr)
    t0 = time.time()
    for step in range(1, steps + 1):
        loss, info = loss_of(step - 1)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if update:
            policy.update()
        if step % 50 == 0:
            print(f"step {step} pose_loss {info['pose_loss']:.4f} {time.time() - t0:.0f}s", flush=True)
        if step in save_at or step == steps:
            dest = Path(f"{out}_{step}")
            shutil.copytree(checkpoint, dest, dirs_exist_ok=True)
            policy.eval()
            policy.save_pretrained(dest)
            policy.train()
            print("saved", dest, flush=True)

"""Where the fusion module goes inside each supported base policy, and the forward hook that applies it there.

The adapter does not copy or patch a base policy's code: it registers a forward hook on the base's vision encoder
module (a :class:`VisionSite`) and rewrites that module's output for the rows that hold the reference camera:

====================  ============================================================  ==========================
base type             hooked module (its output)                                    rows of one call
====================  ============================================================  ==========================
``act``               ``model.backbone``: ResNet ``{"feature_map": (R, C, h, w)}``   one call per camera, in
                      (before ``encoder_img_feat_input_proj``)                      ``image_features`` order
``diffusion``         ``diffusion.rgb_encoder.backbone``: ResNet ``(R, C, h, w)``    one call, ``(b s n)``
                      (before the spatial softmax)                                  interleaved; or one
                                                                                    encoder per camera
``smolvla``           ``...vlm.model.vision_model``: ``last_hidden_state (R, N, D)``  one call per camera
                      (before the connector)
``pi0`` / ``pi05``    ``...paligemma.model.vision_tower``: ``last_hidden_state``     one call per camera, or
                      ``(R, N, D)`` (before ``multi_modal_projector``)              all cameras concatenated
====================  ============================================================  ==========================

Features are handled as tokens (R, N, D): a feature map (R, C, h, w) is its h*w positions (row-major) of C
channels, with token grid (h, w); SigLIP patch tokens have a (sqrt N, sqrt N) grid.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor, nn

LAYOUTS = ("camera_major", "interleaved", "reference_only")


class EncoderReached(Exception):  # noqa: N818  (control flow, not an error)
    """Raised by the hook in capture mode once it has the reference camera's features: the rest of the base's
    forward is not needed."""


@dataclass
class VisionSite:
    """One base policy's vision encoder output.

    Attributes:
        module: The module whose output the hook rewrites.
        camera_keys: The base's image features in the order it encodes them.
        layout: ``camera_major``: the calls hold the cameras' rows one camera after another, B rows each (one
            call per camera, or several cameras concatenated in one call); ``interleaved``: one call holds
            ``(b, s, camera)`` rows in that order; ``reference_only``: the module encodes the reference only.
        output: ``feature_map`` (a (R, C, h, w) tensor, or the entry ``dict_key`` of a dict) or ``tokens`` (an
            output whose ``last_hidden_state`` is (R, N, D)).
        token_shape: (N, D, grid) of one reference image's features; grid is (gh, gw) or None.
        dict_key: See ``output``.
    """

    module: nn.Module
    camera_keys: tuple[str, ...]
    layout: str
    output: str
    token_shape: tuple[int, int, tuple[int, int] | None]
    dict_key: str | None = None

    def get_tokens(self, output: Any) -> Tensor:
        """The hooked module's output as tokens: (R, N, D)."""
        if self.output == "tokens":
            return output.last_hidden_state
        fmap = output[self.dict_key] if self.dict_key else output  # (R, C, h, w)
        return fmap.flatten(2).transpose(1, 2)  # (R, h*w, C)

    def put_tokens(self, output: Any, tokens: Tensor) -> Any:
        """``output`` with its features replaced by ``tokens`` (R, N, D), in the output's own form."""
        if self.output == "tokens":
            output.last_hidden_state = tokens
            return output
        fmap = output[self.dict_key] if self.dict_key else output
        new = tokens.transpose(1, 2).reshape(fmap.shape)  # (R, C, h, w)
        if self.dict_key:
            replaced = type(output)(output)
            replaced[self.dict_key] = new
            return replaced
        return new


class FusionHook:
    """Forward hook on a :class:`VisionSite` that applies ``fusion`` to the reference camera's rows.

    Modes (set by :meth:`start` for one call of the base, back to ``off`` by :meth:`stop`):

    - ``fuse``: replace the reference rows' tokens by ``fusion(tokens)``; with ``record``, keep the un-fused and
      fused tokens of the last call (``inputs`` / ``fused``) for an alignment loss;
    - ``capture``: keep the un-fused reference tokens (``captured``) and raise :class:`EncoderReached` once all
      of them are seen;
    - ``off``: do nothing (the base runs as it is).

    Args:
        site: Where the hook goes.
        reference_key: The base image feature whose rows are fused.
        fusion: (R, N, D) -> (R, N, D).
    """

    def __init__(self, site: VisionSite, reference_key: str, fusion: Callable[[Tensor], Tensor]):
        if site.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, found {site.layout!r}")
        self.site = site
        self.reference_index = site.camera_keys.index(reference_key)
        self.fusion = fusion
        self.mode = "off"
        self.record = False
        self.batch_size = 0
        self.rows_seen = 0
        self.captured: list[Tensor] = []
        self.inputs: list[Tensor] = []
        self.fused: list[Tensor] = []
        self.handle = site.module.register_forward_hook(self._hook)

    def start(self, mode: str, batch_size: int, record: bool = False) -> None:
        """Arm the hook for one call of the base on a batch of ``batch_size`` samples."""
        self.mode, self.batch_size, self.record = mode, batch_size, record
        self.rows_seen = 0
        self.captured, self.inputs, self.fused = [], [], []

    def stop(self) -> None:
        self.mode = "off"

    def reference_rows(self, rows: int, device: torch.device) -> Tensor:
        """Indices (into a call of ``rows`` rows) of the reference camera's rows; advances the row count."""
        n_cams = len(self.site.camera_keys)
        if self.site.layout == "reference_only":
            index = torch.arange(rows, device=device)
        elif self.site.layout == "interleaved":  # (b s n) rows: every n_cams-th from the reference's slot
            index = torch.arange(self.reference_index, rows, n_cams, device=device)
        else:  # camera-major: global row j holds camera j // B
            first = self.reference_index * self.batch_size - self.rows_seen
            index = torch.arange(max(first, 0), min(first + self.batch_size, rows), device=device)
        self.rows_seen += rows
        return index

    def all_reference_rows_seen(self) -> bool:
        if self.site.layout != "camera_major":
            return True
        return self.rows_seen >= (self.reference_index + 1) * self.batch_size

    def _hook(self, module: nn.Module, args: Any, output: Any) -> Any:
        if self.mode == "off":
            return None
        tokens = self.site.get_tokens(output)  # (R, N, D)
        index = self.reference_rows(tokens.shape[0], tokens.device)
        if self.mode == "capture":
            if len(index):
                self.captured.append(tokens.index_select(0, index))
            if self.captured and self.all_reference_rows_seen():
                raise EncoderReached
            return None
        if not len(index):
            return None
        inputs = tokens.index_select(0, index)  # (R_ref, N, D)
        fused = self.fusion(inputs)
        if self.record:
            self.inputs.append(inputs)
            self.fused.append(fused)
        return self.site.put_tokens(output, tokens.index_copy(0, index, fused.to(tokens.dtype)))


# --------------------------------------------------------------------------------------------------------------
# The sites of the supported base types
# --------------------------------------------------------------------------------------------------------------
def _feature_map_shape(module: nn.Module, image_shape: tuple[int, ...], dict_key: str | None) -> tuple:
    """(N, D, grid) of a feature-map module, from one dry run on a zero image of ``image_shape`` (C, H, W)."""
    param = next(module.parameters())
    was_training = module.training
    module.eval()
    with torch.no_grad():
        out = module(torch.zeros(1, *image_shape, dtype=param.dtype, device=param.device))
    module.train(was_training)
    fmap = out[dict_key] if dict_key else out  # (1, C, h, w)
    _, channels, h, w = fmap.shape
    return h * w, channels, (h, w)


def _tower_shape(tower: nn.Module) -> tuple[int, int, tuple[int, int] | None]:
    """(N, D, grid) of a SigLIP-style vision tower, from its config (image_size / patch_size, hidden_size)."""
    cfg = tower.config
    side = cfg.image_size // cfg.patch_size
    return side * side, cfg.hidden_size, (side, side)


def no_image_message(base_type: str) -> str:
    return (
        f"this {base_type} policy has no image input (config.image_features is empty), so it has no vision "
        "encoder to put the fusion after: lpaf_adapter needs a policy trained on camera images."
    )


def act_site(policy: nn.Module, reference_key: str, image_shape: tuple[int, ...]) -> VisionSite:
    """ACT: the ResNet backbone's layer4 feature map, before ``encoder_img_feat_input_proj``."""
    keys = tuple(policy.config.image_features)
    if not keys:
        raise ValueError(no_image_message("act"))
    module = policy.model.backbone
    shape = _feature_map_shape(module, image_shape, "feature_map")
    return VisionSite(module, keys, "camera_major", "feature_map", shape, dict_key="feature_map")


def diffusion_site(policy: nn.Module, reference_key: str, image_shape: tuple[int, ...]) -> VisionSite:
    """Diffusion Policy: the ResNet backbone's feature map, before the spatial softmax (``pool``)."""
    cfg = policy.config
    keys = tuple(cfg.image_features)
    if not keys:
        raise ValueError(no_image_message("diffusion"))
    encoder = policy.diffusion.rgb_encoder
    if isinstance(encoder, nn.ModuleList):  # use_separate_rgb_encoder_per_camera
        encoder, layout = encoder[keys.index(reference_key)], "reference_only"
    else:
        layout = "interleaved"
    # The backbone sees the image after the encoder's resize and crop.
    hw = cfg.crop_shape or cfg.resize_shape or image_shape[1:]
    shape = _feature_map_shape(encoder.backbone, (image_shape[0], *hw), None)
    return VisionSite(encoder.backbone, keys, layout, "feature_map", shape)


def smolvla_site(policy: nn.Module, reference_key: str, image_shape: tuple[int, ...]) -> VisionSite:
    """SmolVLA: the SmolVLM vision model's patch tokens, before the connector (pixel shuffle + projection)."""
    keys = tuple(policy.config.image_features)
    if not keys:
        raise ValueError(no_image_message("smolvla"))
    tower = policy.model.vlm_with_expert.get_vlm_model().vision_model
    return VisionSite(tower, keys, "camera_major", "tokens", _tower_shape(tower))


def paligemma_site(policy: nn.Module, reference_key: str, image_shape: tuple[int, ...]) -> VisionSite:
    """pi0 / pi0.5: the PaliGemma SigLIP vision tower's patch tokens, before ``multi_modal_projector``."""
    keys = tuple(policy.config.image_features)
    if not keys:
        raise ValueError(no_image_message(policy.config.type))
    tower = policy.model.paligemma_with_expert.paligemma.model.vision_tower
    return VisionSite(tower, keys, "camera_major", "tokens", _tower_shape(tower))


SITE_BUILDERS: dict[str, Callable[[nn.Module, str, tuple[int, ...]], VisionSite]] = {
    "act": act_site,
    "diffusion": diffusion_site,
    "smolvla": smolvla_site,
    "pi0": paligemma_site,
    "pi05": paligemma_site,
}


def vision_site(policy: nn.Module, reference_key: str, image_shape: tuple[int, ...]) -> VisionSite:
    """The :class:`VisionSite` of a built base policy (``image_shape``: (C, H, W) of the reference images)."""
    builder = SITE_BUILDERS.get(policy.config.type)
    if builder is None:
        from .configuration_lpaf_adapter import unsupported_base_message

        raise ValueError(unsupported_base_message(policy.config.type))
    site = builder(policy, reference_key, image_shape)
    n, _, grid = site.token_shape
    if grid is not None and grid[0] * grid[1] != n:
        site.token_shape = (n, site.token_shape[1], None)
    return site

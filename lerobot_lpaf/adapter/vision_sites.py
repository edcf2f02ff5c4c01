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

The ``rectify`` fusion also rewrites the reference camera's rows of the *images* the encoder receives, with a
forward pre-hook on the site's ``input_module``, whose calls hold the same rows in the same layout: ACT's backbone
(its normalised image, one call per camera), Diffusion Policy's ``rgb_encoder`` (before its resize and crop, so
that the rectified view is cropped like the reference view), the SigLIP towers' ``pixel_values`` (after the
base's resize-with-padding to [-1, 1]; one call per camera or all cameras concatenated). The rectify fusion's
alignment, template and regressor all work on these images, in the base's own normalisation.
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
        input_module: The module whose image input the ``rectify`` fusion rewrites (a forward pre-hook); its
            calls hold the same rows, in the same ``layout``, as ``module``'s. None: ``module`` itself.
        images_kwarg: The keyword argument that carries the images when the base passes them by keyword
            (``pixel_values`` of the SigLIP towers); else they are the first positional argument.
    """

    module: nn.Module
    camera_keys: tuple[str, ...]
    layout: str
    output: str
    token_shape: tuple[int, int, tuple[int, int] | None]
    dict_key: str | None = None
    input_module: nn.Module | None = None
    images_kwarg: str | None = None

    def get_images(self, args: tuple, kwargs: dict) -> tuple[Tensor, Callable[[Tensor], tuple[tuple, dict]]]:
        """The images of one call of ``input_module`` and a function giving the call's (args, kwargs) with
        them replaced. RuntimeError when the call carries no RGB image tensor (R, 3, H, W)."""
        name = self.images_kwarg
        if name is not None and name in kwargs:
            images = kwargs[name]

            def put(new: Tensor) -> tuple[tuple, dict]:
                return args, {**kwargs, name: new}
        elif args:
            images = args[0]

            def put(new: Tensor) -> tuple[tuple, dict]:
                return (new, *args[1:]), kwargs
        else:
            images = None
        if not isinstance(images, Tensor) or images.ndim != 4 or images.shape[1] != 3:
            found = tuple(images.shape) if isinstance(images, Tensor) else type(images).__name__
            module = type(self.input_module or self.module).__name__
            raise RuntimeError(
                f"fusion_type=rectify rectifies the (R, 3, H, W) RGB images this base's {module} receives, but "
                f"it was called with {found}: the rectification cannot be applied here. "
                f"{other_fusions_message()}"
            )
        return images, put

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
    """Forward hook on a :class:`VisionSite` that applies ``fusion`` to the reference camera's rows, and (given
    ``rectify``) a forward pre-hook on its ``input_module`` that rectifies the reference rows of the images.

    Modes (set by :meth:`start` for one call of the base, back to ``off`` by :meth:`stop`):

    - ``fuse``: replace the reference rows' tokens by ``fusion(tokens)``; with ``record``, keep the un-fused and
      fused tokens of the last call (``inputs`` / ``fused``) for an alignment loss. With ``rectify``, the
      reference rows of the images are first replaced by ``rectify(images, corners)`` (``corners``: the rows'
      share of the corners given to :meth:`start`, or None: the fusion's prediction);
    - ``capture``: keep the un-fused reference tokens (``captured``) and raise :class:`EncoderReached` once all
      of them are seen; the images are rectified only at corners given to :meth:`start`;
    - ``images``: keep the reference rows of the encoder's input images (``images``) and raise
      :class:`EncoderReached` once all of them are seen, before the encoder runs;
    - ``off``: do nothing (the base runs as it is).

    With ``keep_images`` (modes ``fuse`` / ``capture``) the un-rectified input images are kept too.

    Args:
        site: Where the hook goes.
        reference_key: The base image feature whose rows are fused.
        fusion: (R, N, D) -> (R, N, D).
        rectify: (R, 3, H, W) images, (R, 4, 2) corners or None -> (R, 3, H, W) images; None: no pre-hook.
    """

    def __init__(
        self,
        site: VisionSite,
        reference_key: str,
        fusion: Callable[[Tensor], Tensor],
        rectify: Callable[[Tensor, Tensor | None], Tensor] | None = None,
    ):
        if site.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {LAYOUTS}, found {site.layout!r}")
        self.site = site
        self.reference_index = site.camera_keys.index(reference_key)
        self.fusion = fusion
        self.rectify = rectify
        self.mode = "off"
        self.record = False
        self.keep_images = False
        self.corners: Tensor | None = None
        self.batch_size = 0
        self.rows_seen = 0
        self.input_rows_seen = 0
        self.rectified_rows = 0
        self.captured: list[Tensor] = []
        self.inputs: list[Tensor] = []
        self.fused: list[Tensor] = []
        self.images: list[Tensor] = []
        self.handle = site.module.register_forward_hook(self._hook)
        self.pre_handle = None
        if rectify is not None:
            self.pre_handle = (site.input_module or site.module).register_forward_pre_hook(
                self._pre_hook, with_kwargs=True
            )

    def start(
        self,
        mode: str,
        batch_size: int,
        record: bool = False,
        corners: Tensor | None = None,
        keep_images: bool = False,
    ) -> None:
        """Arm the hook for one call of the base on a batch of ``batch_size`` samples; ``corners`` (R, 4, 2):
        where to rectify the R reference rows (in their order in the base's calls)."""
        if (mode == "images" or keep_images or corners is not None) and self.rectify is None:
            raise ValueError(
                "the input images are seen by the pre-hook only: build the FusionHook with `rectify`."
            )
        self.mode, self.batch_size, self.record = mode, batch_size, record
        self.corners, self.keep_images = corners, keep_images
        self.rows_seen = self.input_rows_seen = self.rectified_rows = 0
        self.captured, self.inputs, self.fused, self.images = [], [], [], []

    def stop(self) -> None:
        self.mode = "off"
        self.corners = None

    def _rows(self, rows: int, seen: int, device: torch.device) -> Tensor:
        """Indices (into a call of ``rows`` rows, after ``seen`` rows of earlier calls) of the reference rows."""
        n_cams = len(self.site.camera_keys)
        if self.site.layout == "reference_only":
            return torch.arange(rows, device=device)
        if self.site.layout == "interleaved":  # (b s n) rows: every n_cams-th from the reference's slot
            return torch.arange(self.reference_index, rows, n_cams, device=device)
        # camera-major: global row j holds camera j // B
        first = self.reference_index * self.batch_size - seen
        return torch.arange(max(first, 0), min(first + self.batch_size, rows), device=device)

    def reference_rows(self, rows: int, device: torch.device) -> Tensor:
        """Indices (into a call of ``rows`` rows) of the reference camera's rows; advances the row count."""
        index = self._rows(rows, self.rows_seen, device)
        self.rows_seen += rows
        return index

    def all_reference_rows_seen(self, seen: int | None = None) -> bool:
        """Whether ``seen`` rows (default: the output rows seen) hold all the reference rows of the call."""
        if self.site.layout != "camera_major":
            return True
        return (self.rows_seen if seen is None else seen) >= (self.reference_index + 1) * self.batch_size

    def _pre_hook(self, module: nn.Module, args: tuple, kwargs: dict) -> tuple[tuple, dict] | None:
        if self.mode == "off":
            return None
        images, put = self.site.get_images(args, kwargs)
        index = self._rows(images.shape[0], self.input_rows_seen, images.device)
        self.input_rows_seen += images.shape[0]
        if not len(index):
            return None
        reference = images.index_select(0, index)  # (R_ref, 3, H, W)
        if self.keep_images or self.mode == "images":
            self.images.append(reference.detach().float())
        if self.mode == "images":
            if self.all_reference_rows_seen(self.input_rows_seen):
                raise EncoderReached
            return None
        if self.mode == "capture" and self.corners is None:
            return None  # the un-rectified features (the alignment target)
        start, self.rectified_rows = self.rectified_rows, self.rectified_rows + len(index)
        corners = None if self.corners is None else self.corners[start : self.rectified_rows]
        rectified = self.rectify(reference, corners)
        return put(images.index_copy(0, index, rectified.to(images.dtype)))

    def _hook(self, module: nn.Module, args: Any, output: Any) -> Any:
        if self.mode in ("off", "images"):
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


def other_fusions_message() -> str:
    """Which fusion types work where the rectification cannot be applied."""
    from lerobot_lpaf.policy.configuration_fusion import FUSION_TYPES

    others = [t for t in FUSION_TYPES if t != "rectify"]
    return (
        f"Use another --policy.fusion_type there: {others} (they work on the encoder's output features only; "
        "warp needs a token grid, which every supported base gives)."
    )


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
    # rectify: the images enter the encoder before its resize and crop (the same rows as the backbone's).
    return VisionSite(encoder.backbone, keys, layout, "feature_map", shape, input_module=encoder)


def smolvla_site(policy: nn.Module, reference_key: str, image_shape: tuple[int, ...]) -> VisionSite:
    """SmolVLA: the SmolVLM vision model's patch tokens, before the connector (pixel shuffle + projection)."""
    keys = tuple(policy.config.image_features)
    if not keys:
        raise ValueError(no_image_message("smolvla"))
    tower = policy.model.vlm_with_expert.get_vlm_model().vision_model
    return VisionSite(tower, keys, "camera_major", "tokens", _tower_shape(tower), images_kwarg="pixel_values")


def paligemma_site(policy: nn.Module, reference_key: str, image_shape: tuple[int, ...]) -> VisionSite:
    """pi0 / pi0.5: the PaliGemma SigLIP vision tower's patch tokens, before ``multi_modal_projector``."""
    keys = tuple(policy.config.image_features)
    if not keys:
        raise ValueError(no_image_message(policy.config.type))
    if getattr(policy.config, "use_visual_memory", False):
        raise ValueError(
            f"lpaf_adapter cannot adapt a {policy.config.type} policy with use_visual_memory=True: its MEM video "
            "path encodes the (B, T, C, H, W) frames through the SigLIP tower's layers one by one, never through "
            "the tower's forward that the adapter hooks, so no fusion type would be applied. Adapt a policy "
            "trained with use_visual_memory=False."
        )
    tower = policy.model.paligemma_with_expert.paligemma.model.vision_tower
    return VisionSite(tower, keys, "camera_major", "tokens", _tower_shape(tower), images_kwarg="pixel_values")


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

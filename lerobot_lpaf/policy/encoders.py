"""Encoders of the lpaf policy: images -> token sequences, task tokens -> a language token, state -> a token.

- :class:`ViTEncoder`: a small Vision Transformer (patch embedding, learned position embedding, pre-norm
  transformer blocks) that trains from scratch on a CPU at 96x96.
- :class:`TimmEncoder`: a pretrained timm model (ViT or CNN) as a token encoder; weights must load or it
  raises (never a silent random init).
- :class:`LanguageEncoder`: masked mean of embedded hashed-word ids (see ``processor_lpaf``).
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from .configuration_lpaf import VISION_STEMS


class SelfAttention(nn.Module):
    """Multi-head self-attention with one fused qkv projection and ``scaled_dot_product_attention``.

    Same maths as ``nn.MultiheadAttention`` for self-attention, but its training path avoids the packed
    in-projection copies of the latter: about 1.3-2x faster forward+backward on CPU at these sizes.
    """

    def __init__(self, dim: int, heads: int):
        super().__init__()
        if dim % heads:
            raise ValueError(f"attention width {dim} must be divisible by the number of heads {heads}")
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        b, n, d = x.shape
        q, k, v = (
            self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        )  # 3 x (B, H, N, d/H)
        out = F.scaled_dot_product_attention(q, k, v)  # (B, H, N, d/H)
        return self.proj(out.transpose(1, 2).reshape(b, n, d))


class ViTBlock(nn.Module):
    """Pre-norm transformer block: x + MHA(LN(x)), then x + MLP(LN(x))."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = SelfAttention(dim, heads)
        self.norm2 = nn.LayerNorm(dim)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, x: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        x = x + self.attn(self.norm1(x))
        return x + self.mlp(self.norm2(x))


def conv_stem(patch_size: int, width: int) -> nn.Sequential:
    """A 4x4 patchify convolution (stride 4, width / 2 channels), then 3x3 convolutions of stride 2 (or the
    remaining factor) up to ``width`` channels: (B, 3, H, W) -> (B, width, H / patch, W / patch).

    Patchifying first keeps the stem cheap on a CPU: at 96x96 and patch 8 a training step costs about half that of
    three stride-2 3x3 convolutions (their 48x48 first feature map dominates; examples/bench_encoder_stems.py).
    """
    if patch_size % 4:
        raise ValueError(
            f"the conv stem needs a patch size divisible by 4, found vision_patch_size={patch_size}"
        )
    strides, rest = [], patch_size // 4
    while rest % 2 == 0 and rest > 1:
        strides.append(2)
        rest //= 2
    if rest > 1:
        strides.append(rest)
    first = width if not strides else width // 2
    layers: list[nn.Module] = [nn.Conv2d(3, first, kernel_size=4, stride=4)]
    in_ch = first
    for stride in strides:
        layers += [
            nn.GELU(),
            nn.Conv2d(
                in_ch, width, kernel_size=max(3, stride), stride=stride, padding=1 if stride == 2 else 0
            ),
        ]
        in_ch = width
    return nn.Sequential(*layers)


class ViTEncoder(nn.Module):
    """Small ViT producing one token per image patch.

    Args:
        image_size: (H, W) of the images the position embedding is made for; other sizes are accepted (the
            position embedding is interpolated to their token grid).
        patch_size: Square patch size (the total stride of the stem).
        width, depth, heads, mlp_ratio: Transformer sizes.
        stem: ``patch`` (one patch_size x patch_size convolution, the classic ViT) or ``conv`` (a small
            convolution stack with the same total stride, see :func:`conv_stem`; early convolutions, Xiao et
            al. 2021). With ``depth=0`` and the conv stem the encoder is a plain CNN with a position
            embedding, the default: it learns to localise objects from scratch far faster than a ViT.

    Input (B, 3, H, W) float images (normalised by the processor); output (B, N, width) with
    N = (H / patch) * (W / patch) (rounded up by the conv stem's padding when H or W is not a multiple).
    """

    def __init__(
        self,
        image_size: tuple[int, int],
        patch_size: int,
        width: int,
        depth: int,
        heads: int,
        mlp_ratio: float,
        stem: str = "patch",
    ):
        super().__init__()
        self.out_dim = width
        if stem == "patch":
            self.patch_embed = nn.Conv2d(3, width, kernel_size=patch_size, stride=patch_size)
        elif stem == "conv":
            self.patch_embed = conv_stem(patch_size, width)
        else:
            raise ValueError(f"vision stem must be one of {list(VISION_STEMS)}, found {stem!r}")
        self.grid = self.token_grid(image_size)
        self.pos_embed = nn.Parameter(torch.randn(1, self.grid[0] * self.grid[1], width) * 0.02)
        self.blocks = nn.ModuleList([ViTBlock(width, heads, mlp_ratio) for _ in range(depth)])
        self.norm = nn.LayerNorm(width)

    def _pos_embed(self, grid: tuple[int, int]) -> Tensor:
        if grid == self.grid:
            return self.pos_embed
        pos = self.pos_embed.reshape(1, *self.grid, -1).permute(0, 3, 1, 2)  # (1, D, gh, gw)
        pos = F.interpolate(pos, size=grid, mode="bilinear", align_corners=False)
        return pos.permute(0, 2, 3, 1).reshape(1, grid[0] * grid[1], -1)

    @torch.no_grad()
    def token_grid(self, image_size: tuple[int, int]) -> tuple[int, int]:
        """(gh, gw) token grid the stem gives for an image size (the conv stem also takes sizes that are not a
        multiple of the patch size, e.g. 84x84 -> 11x11 at patch 8)."""
        out = self.patch_embed(torch.zeros(1, 3, *image_size))
        return (out.shape[2], out.shape[3])

    def num_tokens(self, image_size: tuple[int, int]) -> int:
        gh, gw = self.token_grid(image_size)
        return gh * gw

    def forward(self, images: Tensor) -> Tensor:  # (B, 3, H, W) -> (B, N, D)
        x = self.patch_embed(images)  # (B, D, gh, gw)
        grid = (x.shape[2], x.shape[3])
        x = x.flatten(2).transpose(1, 2) + self._pos_embed(grid)  # (B, N, D)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)


class TimmEncoder(nn.Module):
    """A timm model used as a token encoder (ViTs: patch tokens without prefix tokens; CNNs: the last feature
    map flattened to tokens).

    Args:
        pretrained: timm model name, ``hf-hub:`` id, local directory (timm ``config.json`` + weights) or a
            local weights file (then ``arch`` names the timm architecture).
        arch: timm architecture name for a local weights file.
        image_size: (H, W) of the input images (ViT position embeddings are resampled by timm).

    Raises:
        ImportError: timm is not installed.
        FileNotFoundError / RuntimeError: the weights cannot be found or loaded.
    """

    def __init__(self, pretrained: str, arch: str | None, image_size: tuple[int, int]):
        super().__init__()
        try:
            import timm
        except ImportError as err:
            raise ImportError(
                f"vision_pretrained={pretrained!r} needs timm: pip install 'lerobot_policy_lpaf[pretrained]' "
                "(or pip install 'timm>=1.0')."
            ) from err
        kwargs = {"num_classes": 0}
        path = Path(pretrained).expanduser()
        looks_local = pretrained.startswith((".", "/", "~")) or path.exists()
        if looks_local:
            if not path.exists():
                raise FileNotFoundError(f"vision_pretrained={pretrained!r}: no such file or directory.")
            if path.is_dir():
                name = f"local-dir:{path.resolve()}"
                overlay = None
            else:
                if arch is None:
                    raise ValueError(
                        f"vision_pretrained={pretrained!r} is a weights file: set vision_timm_model to its timm "
                        "architecture (e.g. vit_tiny_patch16_224)."
                    )
                name, overlay = arch, {"file": str(path.resolve())}
        else:
            name, overlay = pretrained, None
        if overlay is not None:
            kwargs["pretrained_cfg_overlay"] = overlay
        try:
            try:
                self.model = timm.create_model(name, pretrained=True, img_size=image_size, **kwargs)
            except TypeError as err:  # CNNs take no img_size
                if "img_size" not in str(err):
                    raise
                self.model = timm.create_model(name, pretrained=True, **kwargs)
        except Exception as err:  # timm raises many types; re-raise with the cause and a hint
            raise RuntimeError(
                f"Could not load pretrained vision weights {pretrained!r} with timm ({type(err).__name__}: "
                f"{err}). Offline, pass a local weights file (+ vision_timm_model) or a local timm directory."
            ) from err
        self.num_prefix_tokens = int(getattr(self.model, "num_prefix_tokens", 0))
        with torch.no_grad():
            feats = self.model.forward_features(torch.zeros(1, 3, *image_size))
        probe = self._tokens(feats)
        self.out_dim = probe.shape[-1]
        self._num_tokens = probe.shape[1]
        self._grid = self._grid_of(feats)

    def _grid_of(self, feats: Tensor) -> tuple[int, int] | None:
        """(gh, gw) of the token grid of ``forward_features`` output: a CNN's feature map, or a ViT's patch
        grid; None if unknown."""
        if feats.ndim == 4:
            return (feats.shape[2], feats.shape[3])
        grid = getattr(getattr(self.model, "patch_embed", None), "grid_size", None)
        if grid is not None and grid[0] * grid[1] == self._num_tokens:
            return (int(grid[0]), int(grid[1]))
        return None

    def num_tokens(self, image_size: tuple[int, int]) -> int:
        return self._num_tokens

    def token_grid(self, image_size: tuple[int, int]) -> tuple[int, int] | None:
        """(gh, gw) token grid at the image size the encoder was built for (None if unknown)."""
        return self._grid

    def _tokens(self, feats: Tensor) -> Tensor:  # forward_features output -> (B, N, D)
        if feats.ndim == 4:  # CNN: (B, C, h, w)
            return feats.flatten(2).transpose(1, 2)
        return feats[:, self.num_prefix_tokens :]

    def forward(self, images: Tensor) -> Tensor:  # (B, 3, H, W) -> (B, N, D)
        return self._tokens(self.model.forward_features(images))


class LanguageEncoder(nn.Module):
    """Embeds hashed word ids and averages them over the unpadded words: (B, L) ids + (B, L) mask -> (B, 1, D).

    A task without words (all padding) gives a zero vector.
    """

    def __init__(self, vocab_size: int, dim: int):
        super().__init__()
        self.embed = nn.Embedding(vocab_size, dim, padding_idx=0)

    def forward(self, tokens: Tensor, mask: Tensor) -> Tensor:
        emb = self.embed(tokens)  # (B, L, D)
        mask = mask.to(emb.dtype).unsqueeze(-1)  # (B, L, 1)
        mean = (emb * mask).sum(1) / mask.sum(1).clamp(min=1.0)  # (B, D)
        return mean.unsqueeze(1)

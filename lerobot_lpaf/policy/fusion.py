"""Fusion modules of LPAF: map the encoder tokens of a global view (+ the wrist tokens next to them) into the
latent space of the reference view. Every module maps (B, N, D) -> (B, N, D) and starts as the identity, so a
stage-1 policy behaves the same with or without it.

- ``mlp`` (:class:`MLPFusion`, the paper): LLaVA-style per-token two-layer MLP, residual, zero-initialised
  output layer.
- ``mixer`` (:class:`MixerFusion`, ours): one MLP-Mixer block (token-mixing MLP across the N tokens, then a
  channel-mixing MLP), residual, zero-initialised outputs. Unlike a per-token MLP it can move information
  between patch positions, which a change of viewpoint does.
- ``attention`` (:class:`AttentionFusion`, ours): input-dependent token routing, a self-attention whose queries
  carry a learned per-position offset, residual, zero-initialised output.
- ``affine`` (:class:`AffineFusion`, FTM baseline): per-channel scale and shift, initialised to 1 and 0.
- ``none`` (:class:`nn.Identity`): no fusion.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from .configuration_lpaf import FUSION_TYPES, LpafConfig


class MLPFusion(nn.Module):
    """x + W2 GELU(W1 LN(x)) applied to every token; W2 starts at zero."""

    def __init__(self, dim: int, hidden_dim: int):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.fc1 = nn.Linear(dim, hidden_dim)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden_dim, dim)
        nn.init.zeros_(self.fc2.weight)
        nn.init.zeros_(self.fc2.bias)

    def forward(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        return tokens + self.fc2(self.act(self.fc1(self.norm(tokens))))


class MixerFusion(nn.Module):
    """One MLP-Mixer block: x + TokenMLP(LN(x)^T)^T, then x + ChannelMLP(LN(x)); both outputs start at zero.

    Args:
        num_tokens: N, the (fixed) number of tokens the token-mixing MLP mixes.
        dim: D, the token width.
        token_hidden_dim: Hidden size of the token-mixing MLP.
        channel_hidden_dim: Hidden size of the channel-mixing MLP.
    """

    def __init__(self, num_tokens: int, dim: int, token_hidden_dim: int, channel_hidden_dim: int):
        super().__init__()
        self.num_tokens = num_tokens
        self.token_norm = nn.LayerNorm(dim)
        self.token_mlp = nn.Sequential(
            nn.Linear(num_tokens, token_hidden_dim), nn.GELU(), nn.Linear(token_hidden_dim, num_tokens)
        )
        self.channel = MLPFusion(dim, channel_hidden_dim)
        nn.init.zeros_(self.token_mlp[2].weight)
        nn.init.zeros_(self.token_mlp[2].bias)

    def forward(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        if tokens.shape[1] != self.num_tokens:
            raise ValueError(
                f"mixer fusion was built for {self.num_tokens} tokens, got {tokens.shape[1]} "
                "(the image sizes or cameras differ from the ones the policy was built with)."
            )
        mixed = (
            self.token_mlp(self.token_norm(tokens).transpose(1, 2)).transpose(1, 2).contiguous()
        )  # (B, N, D)
        return self.channel(tokens + mixed)


class AttentionFusion(nn.Module):
    """Input-dependent token routing: x + W_o Attention(q = LN(x) W_q + P, k = LN(x) W_k, v = LN(x) W_v).

    Each output position ``i`` has a learned query offset ``P_i``, so it can fetch the content that a change of
    viewpoint moved to another patch; unlike the mixer's fixed token-mixing map, where it looks depends on the
    input. W_o starts at zero (identity at init).

    Args:
        num_tokens: N, the (fixed) number of tokens (one learned query offset each).
        dim: D, the token width.
        hidden_dim: Width of the queries, keys and values.
        heads: Attention heads (must divide hidden_dim).
    """

    def __init__(self, num_tokens: int, dim: int, hidden_dim: int, heads: int = 4):
        super().__init__()
        if hidden_dim % heads:
            raise ValueError(f"attention fusion width {hidden_dim} must be divisible by its {heads} heads")
        self.num_tokens, self.heads = num_tokens, heads
        self.norm = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * hidden_dim)
        self.query_pos = nn.Parameter(torch.randn(1, num_tokens, hidden_dim) * 0.02)
        self.out = nn.Linear(hidden_dim, dim)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def forward(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        b, n, _ = tokens.shape
        if n != self.num_tokens:
            raise ValueError(
                f"attention fusion was built for {self.num_tokens} tokens, got {n} "
                "(the image sizes or cameras differ from the ones the policy was built with)."
            )
        q, k, v = self.qkv(self.norm(tokens)).chunk(3, dim=-1)  # 3 x (B, N, H)
        q = q + self.query_pos

        def split(t: Tensor) -> Tensor:  # (B, N, H) -> (B, heads, N, H / heads)
            return t.view(b, n, self.heads, -1).transpose(1, 2)

        routed = F.scaled_dot_product_attention(split(q), split(k), split(v))  # (B, heads, N, H / heads)
        return tokens + self.out(routed.transpose(1, 2).reshape(b, n, -1))


class AffineFusion(nn.Module):
    """Per-channel scale and shift: x * scale + shift, scale = 1 and shift = 0 at init (2 x D params)."""

    def __init__(self, dim: int):
        super().__init__()
        self.scale = nn.Parameter(torch.ones(dim))
        self.shift = nn.Parameter(torch.zeros(dim))

    def forward(self, tokens: Tensor) -> Tensor:  # (B, N, D) -> (B, N, D)
        return tokens * self.scale + self.shift


def make_fusion(config: LpafConfig, num_tokens: int, dim: int) -> nn.Module:
    """Build the fusion module named by ``config.fusion_type`` for sequences of ``num_tokens`` x ``dim``."""
    if config.fusion_type == "mlp":
        return MLPFusion(dim, config.fusion_hidden_dim)
    if config.fusion_type == "mixer":
        return MixerFusion(num_tokens, dim, config.fusion_token_hidden_dim, config.fusion_hidden_dim)
    if config.fusion_type == "attention":
        return AttentionFusion(num_tokens, dim, config.fusion_hidden_dim)
    if config.fusion_type == "affine":
        return AffineFusion(dim)
    if config.fusion_type == "none":
        return nn.Identity()
    raise ValueError(f"fusion_type must be one of {list(FUSION_TYPES)}, found {config.fusion_type!r}.")

"""Action-chunk head of the lpaf policy: an ACT-style transformer decoder in which ``chunk_size`` learned
queries, shifted by a per-sample context token (language + state), cross-attend to the memory [fused visual
tokens, language token, state token] and each query is decoded to one action of the chunk. Trained with an L1
loss (ACT's reconstruction loss, without the VAE)."""

from __future__ import annotations

import torch
from torch import Tensor, nn


class ActionChunkHead(nn.Module):
    """(B, M, D) memory -> (B, chunk_size, action_dim) actions (normalised units).

    Args:
        dim: Token width D of the memory and the queries.
        heads: Attention heads.
        ff_dim: Feed-forward hidden size.
        layers: Number of pre-norm decoder layers.
        chunk_size: Number of predicted actions (one learned query each).
        action_dim: Size of one action.
        dropout: Dropout inside the decoder layers.
    """

    def __init__(
        self,
        dim: int,
        heads: int,
        ff_dim: int,
        layers: int,
        chunk_size: int,
        action_dim: int,
        dropout: float = 0.0,
    ):
        super().__init__()
        self.queries = nn.Parameter(torch.randn(1, chunk_size, dim) * 0.02)
        layer = nn.TransformerDecoderLayer(
            dim, heads, ff_dim, dropout=dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.decoder = nn.TransformerDecoder(layer, layers, norm=nn.LayerNorm(dim))
        self.out = nn.Linear(dim, action_dim)

    def forward(self, memory: Tensor, context: Tensor | None = None) -> Tensor:
        """(B, M, D) memory and an optional (B, 1, D) context added to every query -> (B, T, A) actions."""
        queries = self.queries.expand(memory.shape[0], -1, -1)  # (B, T, D)
        if context is not None:
            queries = queries + context  # (B, T, D)
        return self.out(self.decoder(queries, memory))


def l1_chunk_loss(pred: Tensor, target: Tensor, is_pad: Tensor | None) -> Tensor:
    """Mean absolute error over the unpadded steps of the chunk: (B, T, A), (B, T, A), (B, T) -> scalar."""
    err = (pred - target).abs()  # (B, T, A)
    if is_pad is None:
        return err.mean()
    valid = (~is_pad).unsqueeze(-1).to(err.dtype)  # (B, T, 1)
    return (err * valid).sum() / (valid.sum() * err.shape[-1]).clamp(min=1.0)

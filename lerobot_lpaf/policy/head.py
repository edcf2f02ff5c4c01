"""Action-chunk heads of the lpaf policy. Both are an ACT-style transformer decoder in which ``chunk_size``
learned queries, shifted by a per-sample context token (language + state), cross-attend to the memory [fused
visual tokens, language token, state token], each query decoded to one action of the chunk.

- :class:`ActionChunkHead` (``action_head='l1'``) regresses the chunk with an L1 loss (ACT's reconstruction
  loss, without the VAE). Where the demonstrations are multimodal (two experts' pushes from the same state) it
  predicts their average.
- :class:`FlowChunkHead` (``action_head='flow'``) is a conditional rectified flow (flow matching, as in pi0):
  the same decoder, its queries also fed the noisy chunk and the flow time, predicts the velocity from noise to
  the chunk; inference integrates it from Gaussian noise, so each call samples one mode.

Both map a (B, M, D) memory and an optional context to (B, T, A) actions through ``predict`` and train through
``loss`` against a (B, T, A) target in normalised units."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


def masked_chunk_mean(err: Tensor, is_pad: Tensor | None) -> Tensor:
    """Mean of a (B, T, A) error over the unpadded steps of the chunk ((B, T) ``is_pad``) -> scalar."""
    if is_pad is None:
        return err.mean()
    valid = (~is_pad).unsqueeze(-1).to(err.dtype)  # (B, T, 1)
    return (err * valid).sum() / (valid.sum() * err.shape[-1]).clamp(min=1.0)


def l1_chunk_loss(pred: Tensor, target: Tensor, is_pad: Tensor | None) -> Tensor:
    """Mean absolute error over the unpadded steps of the chunk: (B, T, A), (B, T, A), (B, T) -> scalar."""
    return masked_chunk_mean((pred - target).abs(), is_pad)


class ActionChunkHead(nn.Module):
    """(B, M, D) memory -> (B, chunk_size, action_dim) actions (normalised units), trained by L1 regression.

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
        """(B, M, D) memory and an optional (B, 1, D) or (B, T, D) context added to the queries -> (B, T, A)."""
        queries = self.queries.expand(memory.shape[0], -1, -1)  # (B, T, D)
        if context is not None:
            queries = queries + context  # (B, T, D)
        return self.out(self.decoder(queries, memory))

    def predict(self, memory: Tensor, context: Tensor | None = None) -> Tensor:
        """The regressed chunk (B, T, A)."""
        return self(memory, context)

    def loss(self, memory: Tensor, context: Tensor | None, target: Tensor, is_pad: Tensor | None) -> Tensor:
        """L1 between the regressed chunk and the (B, T, A) target over its unpadded steps."""
        return l1_chunk_loss(self(memory, context), target, is_pad)


def time_features(t: Tensor, dim: int) -> Tensor:
    """(B,) flow times in [0, 1] -> (B, dim) sinusoidal features (frequencies 1..1000, as for diffusion steps)."""
    half = dim // 2
    freqs = torch.exp(torch.linspace(0.0, math.log(1000.0), half, device=t.device))  # (dim/2,)
    angles = t[:, None] * freqs[None]  # (B, dim/2)
    return torch.cat([angles.sin(), angles.cos()], dim=1)


class FlowChunkHead(nn.Module):
    """Rectified-flow action head: a velocity field v(a_t, t | memory) carrying N(0, I) to the chunk.

    Training: a_t = (1 - t) * noise + t * target with t ~ U(0, 1); the loss is the mean squared error between
    v(a_t, t) and (target - noise). Inference: ``steps`` Euler steps from noise. The noisy chunk enters the
    decoder as one token per action (added to its query), the time as a shared token.

    Args: as :class:`ActionChunkHead`, plus
        steps: Euler integration steps at inference (one decoder pass each).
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
        steps: int = 10,
    ):
        super().__init__()
        self.decoder = ActionChunkHead(dim, heads, ff_dim, layers, chunk_size, action_dim, dropout)
        self.action_in = nn.Linear(action_dim, dim)
        self.time_in = nn.Sequential(nn.Linear(dim, dim), nn.GELU(), nn.Linear(dim, dim))
        self.chunk_size, self.action_dim, self.dim, self.steps = chunk_size, action_dim, dim, steps

    def velocity(self, memory: Tensor, context: Tensor | None, noisy: Tensor, t: Tensor) -> Tensor:
        """(B, M, D) memory, (B, T, A) noisy chunk at (B,) times -> (B, T, A) velocity."""
        cond = self.action_in(noisy) + self.time_in(time_features(t, self.dim)).unsqueeze(1)  # (B, T, D)
        return self.decoder(memory, cond if context is None else context + cond)

    def loss(self, memory: Tensor, context: Tensor | None, target: Tensor, is_pad: Tensor | None) -> Tensor:
        """Flow-matching loss of the (B, T, A) target over its unpadded steps."""
        noise = torch.randn_like(target)  # (B, T, A)
        t = torch.rand(target.shape[0], device=target.device, dtype=target.dtype)  # (B,)
        noisy = (1 - t[:, None, None]) * noise + t[:, None, None] * target
        err = (self.velocity(memory, context, noisy, t) - (target - noise)).pow(2)  # (B, T, A)
        return masked_chunk_mean(err, is_pad)

    def predict(self, memory: Tensor, context: Tensor | None = None) -> Tensor:
        """A chunk (B, T, A) sampled by integrating the flow from Gaussian noise."""
        b = memory.shape[0]
        chunk = torch.randn(b, self.chunk_size, self.action_dim, device=memory.device, dtype=memory.dtype)
        for k in range(self.steps):
            t = torch.full((b,), k / self.steps, device=memory.device, dtype=memory.dtype)
            chunk = chunk + self.velocity(memory, context, chunk, t) / self.steps
        return chunk


def make_action_head(kind: str, steps: int, **sizes: int | float) -> ActionChunkHead | FlowChunkHead:
    """The head named by ``action_head`` ('l1' or 'flow'), built with the decoder sizes in ``sizes``."""
    if kind == "flow":
        return FlowChunkHead(**sizes, steps=steps)
    return ActionChunkHead(**sizes)

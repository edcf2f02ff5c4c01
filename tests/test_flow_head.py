"""The flow-matching action head (``action_head='flow'``): it samples the modes of multimodal demonstrations
instead of one regressed chunk, trains and samples inside the lpaf policy, and survives a checkpoint round trip."""

from __future__ import annotations

import pytest
import torch
from conftest import make_policy, processed_batch

from lerobot_lpaf.policy.head import FlowChunkHead

SIZES = {"dim": 32, "heads": 2, "ff_dim": 64, "layers": 1, "chunk_size": 3, "action_dim": 2}


def _fit(head, memory, targets, steps=400):
    opt = torch.optim.Adam(head.parameters(), lr=3e-3)
    for _ in range(steps):
        loss = head.loss(memory, None, targets, None)
        opt.zero_grad()
        loss.backward()
        opt.step()
    return head


def test_flow_head_samples_both_modes_in_their_proportions():
    """One observation, two demonstrated chunks (+1 everywhere in three quarters of the data, -1 in the rest):
    a regression head gives one chunk for it, the flow head's samples land near +1 or -1, about 3:1."""
    torch.manual_seed(0)
    memory = torch.randn(1, 4, 32).expand(64, -1, -1)  # (B, M, D): the same observation for every sample
    targets = torch.ones(64, 3, 2)
    targets[48:] = -1.0  # (B, T, A): two modes, 48 : 16
    flow = _fit(FlowChunkHead(**SIZES, steps=10), memory, targets, steps=600)
    with torch.no_grad():
        samples = flow.predict(memory[:1].expand(400, -1, -1)).mean(dim=(1, 2))  # (400,)
    near_mode = (samples.abs() - 1).abs() < 0.35
    assert near_mode.float().mean() > 0.8, samples  # not between the modes
    assert 0.6 < (samples > 0).float().mean() < 0.9  # both modes, in about the demonstrated proportion


def test_lpaf_with_the_flow_head_trains_samples_and_reloads(mv_meta, mv_root, tmp_path):
    from lerobot_lpaf.policy import LpafPolicy

    policy = make_policy(mv_meta, "action", action_head="flow", flow_steps=3, action_state_skip=True)
    assert isinstance(policy.head, FlowChunkHead)
    batch = processed_batch(policy.config, mv_meta, mv_root, batch_size=4)
    policy.train()
    loss, info = policy.forward(batch)
    loss.backward()
    assert torch.isfinite(loss) and info["action_loss"] == pytest.approx(loss.item())
    assert policy.head.action_in.weight.grad is not None
    assert policy.state_skip.weight.grad is None  # the flow learns the residual to a fixed state offset

    policy.eval()
    torch.manual_seed(1)
    chunk = policy.predict_action_chunk(batch)  # (B, T, A)
    assert chunk.shape == (4, policy.config.chunk_size, policy.config.action_feature.shape[0])
    policy.save_pretrained(tmp_path / "ckpt")
    loaded = LpafPolicy.from_pretrained(tmp_path / "ckpt")
    loaded.eval()
    assert loaded.config.action_head == "flow" and loaded.config.flow_steps == 3
    torch.manual_seed(1)
    assert torch.allclose(loaded.predict_action_chunk(batch), chunk, atol=1e-5)  # same weights, same noise


@pytest.mark.parametrize(
    "overrides,match",
    [
        ({"action_head": "diffusion"}, "action_head.*'l1', 'flow'.*diffusion"),
        ({"flow_steps": 0}, "flow_steps"),
    ],
)
def test_bad_action_head_fields_are_named(tiny_config, overrides, match):
    with pytest.raises(ValueError, match=match):
        tiny_config(**overrides)

"""Flow-matching equations with hand-computed values; the hashed instruction tokens and time embedding."""

from __future__ import annotations

import math

import pytest
import torch

from training.policy.encoders import hash_tokens, sinusoidal_time_embedding
from training.policy.flow import (
    euler_integrate, flow_interpolate, flow_matching_loss, sample_flow_time, target_velocity,
)


def test_flow_interpolate_hand_values():
    x0 = torch.tensor([[[0.0, 2.0]], [[1.0, -1.0]]])  # (B=2, H=1, d=2)
    x1 = torch.tensor([[[4.0, 6.0]], [[3.0, 1.0]]])
    t = torch.tensor([0.25, 0.5])
    # sample 0: 0.25*[4,6] + 0.75*[0,2] = [1, 3]; sample 1: 0.5*[3,1] + 0.5*[1,-1] = [2, 0]
    assert torch.allclose(flow_interpolate(x0, x1, t), torch.tensor([[[1.0, 3.0]], [[2.0, 0.0]]]))
    assert torch.equal(flow_interpolate(x0, x1, torch.zeros(2)), x0)
    assert torch.equal(flow_interpolate(x0, x1, torch.ones(2)), x1)
    assert torch.allclose(target_velocity(x0, x1), torch.tensor([[[4.0, 4.0]], [[2.0, 2.0]]]))


def test_flow_matching_loss_hand_values():
    x0 = torch.zeros(1, 2, 2)
    x1 = torch.tensor([[[1.0, 1.0], [2.0, 0.0]]])  # u = x1 - x0
    v = torch.tensor([[[1.0, 3.0], [0.0, 0.0]]])
    # step 0: ((0)^2 + (2)^2)/2 = 2 ; step 1: ((-2)^2 + 0)/2 = 2 -> mean 2
    assert flow_matching_loss(v, x0, x1).item() == pytest.approx(2.0)
    v2 = torch.tensor([[[1.0, 3.0], [2.0, 0.0]]])  # step 1 now exact: losses 2 and 0
    assert flow_matching_loss(v2, x0, x1).item() == pytest.approx(1.0)
    pad = torch.tensor([[False, True]])  # only step 0 counts
    assert flow_matching_loss(v2, x0, x1, pad).item() == pytest.approx(2.0)
    assert flow_matching_loss(v2, x0, x1, torch.tensor([[True, False]])).item() == pytest.approx(0.0)


def test_euler_integration_hand_values():
    x0 = torch.tensor([[1.0]])
    # dx/dt = 1: exact for any N -> x(1) = 2
    assert euler_integrate(lambda x, t: torch.ones_like(x), x0, 10).item() == pytest.approx(2.0)
    # dx/dt = x: Euler gives (1 + 1/N)^N; N = 2 -> 2.25
    assert euler_integrate(lambda x, t: x, x0, 2).item() == pytest.approx(2.25)
    # dx/dt = t: steps at t = 0, 0.5 with dt 0.5 -> 0 + 0.5*0 + 0.5*0.5 = 0.25 (exact would be 0.5)
    out = euler_integrate(lambda x, t: t[:, None].expand_as(x), torch.zeros(1, 1), 2)
    assert out.item() == pytest.approx(0.25)
    with pytest.raises(ValueError):
        euler_integrate(lambda x, t: x, x0, 0)


def test_flow_time_range_and_skew():
    g = torch.Generator().manual_seed(0)
    t = sample_flow_time(20000, 1.5, 1.0, generator=g)
    assert 0.0 <= t.min().item() and t.max().item() <= 0.999 + 1e-6
    # 1 - t ~ 0.999 * Beta(1.5, 1) + 0.001: E[Beta(1.5,1)] = 0.6 -> E[t] = 1 - (0.5994 + 0.001) = 0.3996
    assert t.mean().item() == pytest.approx(0.3996, abs=0.01)
    g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    assert torch.equal(sample_flow_time(8, 1.5, 1.0, g1), sample_flow_time(8, 1.5, 1.0, g2))


def test_time_embedding_values():
    e = sinusoidal_time_embedding(torch.tensor([0.0, 0.5]), 4, 1.0, 4.0)  # periods 1 and 4
    assert torch.allclose(e[0], torch.tensor([0.0, 0.0, 1.0, 1.0]))
    s = [math.sin(2 * math.pi * 0.5 / 1.0), math.sin(2 * math.pi * 0.5 / 4.0)]
    c = [math.cos(2 * math.pi * 0.5 / 1.0), math.cos(2 * math.pi * 0.5 / 4.0)]
    assert torch.allclose(e[1], torch.tensor(s + c), atol=1e-6)


def test_hashed_tokens_stable_and_specific():
    import zlib

    ids = hash_tokens("Pick UP, cup!", 4096, 32)
    want = [zlib.crc32(g.encode()) % 4096 for g in ("pick", "up", "cup", "pick up", "up cup")]
    assert ids == want
    assert hash_tokens("", 4096, 32) == hash_tokens("  !! ", 4096, 32)  # both the empty token
    assert len(hash_tokens(" ".join(["w"] * 100), 4096, 32)) == 32

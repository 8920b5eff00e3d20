"""Paper eq. (23), Appendix A: action normalisation A_hat = (A - mu) / sigma, by hand, and the policy using it.

(The policy's own tests live in tests/inference; this one sits with the other equation checks of training/.)
"""

import numpy as np
import torch

from training.policy import NormStats, PolicyModel, get_config
from training.policy.stats import denormalize_actions, normalize_actions


def test_eq23_normalisation_by_hand():
    a, mu, sigma = np.array([1.0, 2.0, -3.0]), np.array([0.5, 1.0, -1.0]), np.array([0.5, 2.0, 4.0])
    np.testing.assert_allclose(normalize_actions(a, mu, sigma), [1.0, 0.5, -0.5])
    np.testing.assert_allclose(denormalize_actions(np.array([1.0, 0.5, -0.5]), mu, sigma), a)
    chunk = torch.tensor([[[1.0, 2.0, -3.0], [0.5, 1.0, -1.0]]])  # (B, H, d_a): per channel over the last axis
    out = normalize_actions(chunk, torch.tensor(mu, dtype=torch.float32), torch.tensor(sigma, dtype=torch.float32))
    assert torch.allclose(out, torch.tensor([[[1.0, 0.5, -0.5], [0.0, 0.0, 0.0]]]))


def test_policy_outputs_are_denormalised_with_its_stats():
    """A velocity field of zero leaves the noise unchanged: the chunk is noise * sigma + mu in robot units."""
    cfg = get_config("test-tiny")
    mu, sigma = np.linspace(-0.5, 0.5, cfg.action_dim), np.linspace(0.1, 0.4, cfg.action_dim)
    model = PolicyModel(cfg, NormStats(mu, sigma, mu, sigma)).eval()
    with torch.no_grad():
        model.action_out.weight.zero_()
        model.action_out.bias.zero_()
    noise = torch.randn(1, cfg.horizon, cfg.action_dim, generator=torch.Generator().manual_seed(0))
    h, w = cfg.camera_hw
    batch = {"images": {c: torch.zeros(1, h, w, 3, dtype=torch.uint8) for c in cfg.cameras},
             "q": torch.zeros(1, cfg.state_dim), "instruction": ["open the box"]}
    with torch.no_grad():
        out = model.sample(batch, noise=noise)
    expected = noise * torch.tensor(sigma, dtype=torch.float32) + torch.tensor(mu, dtype=torch.float32)
    assert torch.allclose(out, expected, atol=1e-6)

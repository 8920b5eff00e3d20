"""Paper eqs. (15)-(17), Appendix A, the score-margin gate and the composite of paper eq. (4), on hand-computed
values."""

import pytest
import torch
from torch import nn

from training.geoformer.losses import (adversarial_loss, coverage_loss, critic_loss, displacement_loss,
                                       generator_loss, gradient_penalty, score_margin_gate)
from training.geoformer.warp import composite


class LinearCritic(nn.Module):
    """C(I) = sum(w * I): its input gradient is w everywhere, so the penalty is (||w|| - 1)^2."""

    def __init__(self, w: float):
        super().__init__()
        self.w = w

    def score(self, img):
        return (self.w * img).flatten(1).sum(1)


def test_eq15_adversarial_and_displacement_terms_by_hand():
    assert adversarial_loss(torch.tensor([1.0, 3.0])).item() == -2.0
    deltas = torch.ones(5, 2, 8)  # N=5 steps, B=2: each ||dp||^2 = 8 -> 5 * 8
    assert displacement_loss(deltas).item() == 40.0
    deltas[0, 0] = 0.0  # E over the batch of step 1 becomes 4
    assert displacement_loss(deltas).item() == 36.0


@pytest.mark.parametrize("c,expected", [(0.3, 0.1), (0.4, 0.0), (0.6, 0.0), (0.8, 0.0), (0.9, 0.1), (1.0, 0.2)])
def test_eq15_coverage_hinge(c, expected):
    mask = torch.full((2, 1, 4, 4), c)
    assert coverage_loss(mask, 0.4, 0.8).item() == pytest.approx(expected, abs=1e-6)


def test_eq15_generator_and_eq16_critic_loss_by_hand():
    assert generator_loss(torch.tensor(-1.0), torch.tensor(2.0), torch.tensor(0.1), 0.5, 1.0).item() == \
        pytest.approx(0.1)
    # E[C(fake)] - E[C(real)] + 10 * 0.5 = 1 - 3 + 5
    assert critic_loss(torch.tensor([3.0, 3.0]), torch.tensor([0.0, 2.0]), torch.tensor(0.5), 10.0).item() == 3.0


def test_eq17_gradient_penalty_of_a_linear_critic():
    real, fake = torch.rand(3, 3, 2, 2), torch.rand(3, 3, 2, 2)
    alpha = torch.tensor([0.0, 0.5, 1.0])
    # ||grad|| = |w| * sqrt(12) for a 3x2x2 image
    w = 0.5
    expected = (w * 12 ** 0.5 - 1.0) ** 2
    assert gradient_penalty(LinearCritic(w), real, fake, alpha).item() == pytest.approx(expected, rel=1e-5)


def test_score_margin_gate():
    assert score_margin_gate(torch.tensor([1.0]), torch.tensor([0.6]), 0.3) is True   # gap 0.4 >= 0.3: skip
    assert score_margin_gate(torch.tensor([1.0]), torch.tensor([0.8]), 0.3) is False  # gap 0.2: update


def test_composite_eq4_by_hand():
    rob, ego = torch.full((1, 3, 1, 2), 1.0), torch.full((1, 3, 1, 2), 0.2)
    mask = torch.tensor([[[[1.0, 0.25]]]])
    out = composite(rob, mask, ego)
    assert torch.allclose(out[0, :, 0, 0], torch.ones(3))
    assert torch.allclose(out[0, :, 0, 1], torch.full((3,), 0.25 + 0.75 * 0.2))

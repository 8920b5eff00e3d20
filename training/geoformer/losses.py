"""GeoFormer training objectives (Appendix A "Loss design", paper eqs. (15)-(17)), one function per term.

Equation numbers are the paper's compiled LaTeX numbering (main text 1-6, Appendix A 7-27); see docs/equations.md.
"""

from __future__ import annotations

import torch

from training.geoformer.critic import Critic


def adversarial_loss(fake_scores: torch.Tensor) -> torch.Tensor:
    """Paper eq. (15), Appendix A (L_adv term): L_adv = -E[C(I_rob+ego)]."""
    return -fake_scores.mean()


def displacement_loss(deltas: torch.Tensor) -> torch.Tensor:
    """Paper eq. (15), Appendix A (L_disp term): sum over n = 1..N of E[||Delta p_n||_2^2]. deltas: (N, B, 8)."""
    return deltas.pow(2).sum(-1).mean(-1).sum()


def coverage_loss(mask: torch.Tensor, c_min: float, c_max: float) -> torch.Tensor:
    """Paper eq. (15), Appendix A (L_cov term): [c_min - c]_+ + [c - c_max]_+, c = mean of M_T per image,
    averaged over the batch."""
    c = mask.flatten(1).mean(1)
    return (torch.relu(c_min - c) + torch.relu(c - c_max)).mean()


def generator_loss(l_adv: torch.Tensor, l_disp: torch.Tensor, l_cov: torch.Tensor,
                   lambda_disp: float, lambda_cov: float) -> torch.Tensor:
    """Paper eq. (15), Appendix A: L_G = L_adv + lambda_disp L_disp + lambda_cov L_cov."""
    return l_adv + lambda_disp * l_disp + lambda_cov * l_cov


def gradient_penalty(critic: Critic, real: torch.Tensor, fake: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Paper eq. (17), Appendix A: L_grad = E[(||grad_I C(I_hat)||_2 - 1)^2], I_hat = alpha I_ego + (1 - alpha)
    I_hist, alpha ~ U(0, 1) (B,)."""
    a = alpha.view(-1, 1, 1, 1)
    mixed = (a * real + (1.0 - a) * fake).detach().requires_grad_(True)
    scores = critic.score(mixed)
    (grad,) = torch.autograd.grad(scores.sum(), mixed, create_graph=True)
    return (grad.flatten(1).norm(dim=1) - 1.0).pow(2).mean()


def critic_loss(real_scores: torch.Tensor, fake_scores: torch.Tensor, penalty: torch.Tensor,
                lambda_grad: float) -> torch.Tensor:
    """Paper eq. (16), Appendix A: L_C = E[C(I_hist)] - E[C(I_ego)] + lambda_grad L_grad."""
    return fake_scores.mean() - real_scores.mean() + lambda_grad * penalty


def score_margin_gate(real_scores: torch.Tensor, fake_scores: torch.Tensor, tau: float) -> bool:
    """Appendix A "Loss design" (no equation number): suspend the critic update when s_real - s_fake >= tau_C
    (True = skip)."""
    return bool((real_scores.mean() - fake_scores.mean()).item() >= tau)

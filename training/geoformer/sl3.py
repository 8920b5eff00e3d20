"""The homography parameterisation of paper eq. (1) (= eqs. (9)-(10), Appendix A): p in R^8 -> traceless P_p ->
T_p = exp(P_p).

``T`` acts on homogeneous *normalized* image coordinates ([-1, 1], corner-aligned, as kornia's
``normalize_homography``); see ``warp`` for the pixel conversion.
"""

from __future__ import annotations

import math

import torch

_COEFS: dict[tuple, torch.Tensor] = {}  # 1/k! blocks of sl3_exp_series_lean by (terms, block, dtype, device)


def sl3_generator(p: torch.Tensor) -> torch.Tensor:
    """Paper eq. (9), Appendix A (the P_p of eq. (1)): P_p = [[p3, p2, p1], [p6, -p3-p7, p5], [p4, p8, p7]]
    (zero trace). p: (..., 8)."""
    if p.shape[-1] != 8:
        raise ValueError(f"p must have 8 components in its last axis, got shape {tuple(p.shape)}")
    p1, p2, p3, p4, p5, p6, p7, p8 = p.unbind(-1)
    rows = [torch.stack([p3, p2, p1], -1),
            torch.stack([p6, -p3 - p7, p5], -1),
            torch.stack([p4, p8, p7], -1)]
    return torch.stack(rows, -2)


def sl3_exp_series(p: torch.Tensor, terms: int = 20) -> torch.Tensor:
    """Paper eq. (10), Appendix A: T_p = exp(P_p) ~ sum_{k=0}^{K_terms-1} P_p^k / k! (K_terms = 20 in the paper).
    p: (..., 8)."""
    P = sl3_generator(p)
    eye = torch.eye(3, dtype=P.dtype, device=P.device).expand_as(P)
    T = eye.clone()
    term = eye
    for k in range(1, terms):
        term = term @ P / k
        T = T + term
    return T


def sl3_exp(p: torch.Tensor) -> torch.Tensor:
    """Paper eq. (1): T_p = exp(P_p) with the exact matrix exponential (``torch.linalg.matrix_exp``)."""
    return torch.linalg.matrix_exp(sl3_generator(p))


def sl3_exp_series_lean(p: torch.Tensor, terms: int = 20, block: int = 4) -> torch.Tensor:
    """The same K_terms-term polynomial as ``sl3_exp_series`` (paper eq. (10), Appendix A), evaluated with fewer
    and larger ops for inference (Paterson-Stockmeyer): powers P^0..P^(s-1) and Q = P^s, the s-term blocks of all
    coefficients 1/k! in one einsum, then Horner in Q; ~3s matmuls instead of K. Equal within float rounding.
    p: (..., 8)."""
    P = sl3_generator(p)
    powers = [torch.eye(3, dtype=P.dtype, device=P.device).expand_as(P), P]
    for _ in range(block - 1):
        powers.append(powers[-1] @ P)
    Q = powers.pop()  # P^block
    key = (terms, block, P.dtype, P.device)
    if key not in _COEFS:
        n = -(-terms // block) * block
        _COEFS[key] = torch.tensor([1 / math.factorial(k) if k < terms else 0.0 for k in range(n)],
                                   dtype=P.dtype, device=P.device).view(-1, block)
    coef = _COEFS[key]
    blocks = coef.shape[0]
    C = torch.einsum("ji,i...->j...", coef, torch.stack(powers))
    T = C[-1]
    for j in range(blocks - 2, -1, -1):
        T = T @ Q + C[j]
    return T

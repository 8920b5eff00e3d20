"""Paper eq. (1) and eqs. (9)-(10), Appendix A: the traceless generator P_p and its exponential T_p."""

import math

import pytest
import torch

from training.geoformer.sl3 import sl3_exp, sl3_exp_series, sl3_exp_series_lean, sl3_generator


def test_eq9_generator_layout_by_hand():
    P = sl3_generator(torch.arange(1.0, 9.0))
    assert P.tolist() == [[3, 2, 1], [6, -10, 5], [4, 8, 7]]
    assert float(torch.trace(P)) == 0.0


def test_eq1_and_eq10_exp_of_translation_and_diagonal_by_hand():
    t = torch.tensor([0.3, 0, 0, 0, 0, 0, 0, 0], dtype=torch.float64)  # P nilpotent: exp = I + P
    shift = torch.tensor([[1, 0, 0.3], [0, 1, 0], [0, 0, 1]], dtype=torch.float64)
    assert torch.allclose(sl3_exp_series(t), shift) and torch.allclose(sl3_exp(t), shift)
    a, b = 0.2, -0.1
    d = torch.tensor([0, 0, a, 0, 0, 0, b, 0], dtype=torch.float64)  # P = diag(a, -a-b, b)
    expected = torch.diag(torch.tensor([math.exp(a), math.exp(-a - b), math.exp(b)], dtype=torch.float64))
    assert torch.allclose(sl3_exp_series(d), expected, atol=1e-12)
    assert torch.allclose(sl3_exp(d), expected, atol=1e-12)


@pytest.mark.parametrize("scale", [0.05, 0.3, 1.0])
def test_eq10_series_matches_eq1_matrix_exp(scale):
    p = torch.randn(64, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * scale
    assert torch.allclose(sl3_exp_series(p, 20), sl3_exp(p), atol=1e-9 * max(1.0, math.exp(6 * scale)))
    # float32 (what the model uses) agrees too
    assert torch.allclose(sl3_exp_series(p.float(), 20), torch.linalg.matrix_exp(sl3_generator(p.float())),
                          atol=1e-5)


def test_determinant_one_and_inverse_is_negation():
    p = torch.randn(32, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(1)) * 0.4
    T = sl3_exp_series(p)
    assert torch.allclose(torch.linalg.det(T), torch.ones(32, dtype=torch.float64), atol=1e-10)
    assert torch.allclose(sl3_exp_series(-p), torch.linalg.inv(T), atol=1e-10)
    assert torch.allclose(sl3_exp_series(-p) @ T, torch.eye(3, dtype=torch.float64).expand(32, 3, 3), atol=1e-10)


def test_few_terms_is_worse_and_bad_shape_rejected():
    p = torch.full((1, 8), 0.5, dtype=torch.float64)
    assert (sl3_exp_series(p, 3) - sl3_exp(p)).abs().max() > 1e-3
    with pytest.raises(ValueError, match="8 components"):
        sl3_generator(torch.zeros(7))


@pytest.mark.parametrize("terms", [2, 3, 7, 20, 21])
def test_eq10_lean_series_is_the_same_polynomial(terms):
    """The fused path's Paterson-Stockmeyer evaluation of eq. (10): the same K_terms-term sum, float64 to 1e-12,
    float32 to 1e-6 (what the fused path uses)."""
    p = torch.randn(16, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(2)) * 0.5
    assert torch.allclose(sl3_exp_series_lean(p, terms), sl3_exp_series(p, terms), atol=1e-12)
    assert torch.allclose(sl3_exp_series_lean(p.float(), terms), sl3_exp_series(p.float(), terms), atol=1e-6)
    assert sl3_exp_series_lean(p[0], terms).shape == (3, 3)

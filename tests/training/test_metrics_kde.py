"""Per-group KDE overlap OVL, paper eq. (25), Appendix A."""

import numpy as np
import pytest
from scipy.stats import norm

from training.metrics import group_magnitudes, kde_density, ovl, ovl_per_group
from training.metrics.kde import shared_grid


def test_eq25_identical_disjoint_and_a_hand_computed_case():
    p = np.array([0.2, 0.5, 0.3])
    assert ovl(p, p) == pytest.approx(1.0)
    assert ovl([0.5, 0.5, 0.0, 0.0], [0.0, 0.0, 0.3, 0.7]) == 0.0
    assert ovl(p, [0.4, 0.4, 0.2]) == pytest.approx(0.2 + 0.4 + 0.2)


def test_ovl_rejects_unnormalised_densities():
    with pytest.raises(ValueError, match="p_robot: must be non-negative and sum to 1"):
        ovl([0.5, 0.5], [0.5, 0.6])
    with pytest.raises(ValueError, match="p_robot: shape"):
        ovl([1.0], [0.5, 0.5])


def test_kde_overlap_of_identical_and_far_apart_samples():
    rng = np.random.default_rng(0)
    x = rng.normal(size=2000)
    grid = shared_grid(x, x)
    assert ovl(kde_density(x, grid), kde_density(x, grid)) == pytest.approx(1.0)
    y = x + 100.0
    grid = shared_grid(x, y, 4096)
    assert ovl(kde_density(x, grid), kde_density(y, grid)) < 1e-6


def test_kde_overlap_of_two_unit_gaussians_matches_the_closed_form():
    # N(0,1) vs N(1,1): OVL = 2 Phi(-1/2) = 0.617; the KDE widens each by Scott's factor (n^-1/5 of the std)
    rng = np.random.default_rng(3)
    n = 5000
    x, y = rng.normal(0, 1, n), rng.normal(1, 1, n)
    grid = shared_grid(x, y, 1024)
    widened = np.sqrt(1 + n ** (-2 / 5))
    assert ovl(kde_density(x, grid), kde_density(y, grid)) == pytest.approx(2 * norm.cdf(-0.5 / widened), abs=0.02)


def test_degenerate_samples_are_a_point_mass():
    grid = np.linspace(0, 1, 11)
    p = kde_density(np.full(5, 0.42), grid)
    assert p.sum() == 1.0 and p[4] == 1.0


def test_group_magnitudes_are_euclidean_norms_of_each_subvector():
    a = np.zeros((1, 24))
    a[0, 0:2] = [3.0, 4.0]  # left arm
    a[0, 6:12] = 1.0  # left hand
    a[0, 23] = -2.0  # right hand
    m = group_magnitudes(a)
    assert list(m) == ["left_arm", "left_hand", "right_arm", "right_hand"]
    np.testing.assert_allclose([m[k][0] for k in m], [5.0, np.sqrt(6.0), 0.0, 2.0])


def test_ovl_per_group_is_one_for_the_same_set_and_drops_for_the_shifted_group():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(2000, 24))
    a[:, 12:18] = 0.0  # right arm constant: a point mass in both sets
    b = a.copy()
    b[:, 18:24] *= 4.0  # right hand magnitudes four times larger
    same = ovl_per_group(a, a)
    assert all(g.ovl == pytest.approx(1.0) for g in same.values())
    diff = ovl_per_group(a, b)
    assert diff["left_arm"].ovl == pytest.approx(1.0) and diff["right_arm"].ovl == pytest.approx(1.0)
    assert diff["right_hand"].ovl < 0.2

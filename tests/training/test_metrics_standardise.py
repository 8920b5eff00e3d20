"""Pooled standardisation, paper eq. (23), Appendix A."""

import numpy as np
import pytest

from training.metrics import normalise_actions, pooled_standardise, pooled_stats
from training.metrics.standardise import PooledStats


def test_eq23_elementwise_with_given_statistics():
    stats = PooledStats(mu=np.array([1.0, 0.0]), sigma=np.array([2.0, 4.0]))
    np.testing.assert_allclose(normalise_actions([[1.0, 2.0], [5.0, -4.0]], stats), [[0.0, 0.5], [2.0, -1.0]])


def test_statistics_are_pooled_over_the_sources_not_per_source():
    a = np.array([[0.0, 10.0], [2.0, 10.0]])
    b = np.array([[4.0, 10.0]])
    (sa, sb), stats = pooled_standardise(a, b)
    # pool {0, 2, 4}: mean 2, population std sqrt(8/3); the constant coordinate gets sigma 1 (standardises to 0)
    s = np.sqrt(8 / 3)
    np.testing.assert_allclose(stats.mu, [2.0, 10.0])
    np.testing.assert_allclose(stats.sigma, [s, 1.0])
    np.testing.assert_allclose(sa, [[-2 / s, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(sb, [[2 / s, 0.0]])  # alone, b would have standardised to 0


def test_pooled_result_has_zero_mean_unit_std():
    rng = np.random.default_rng(0)
    (sa, sb), _ = pooled_standardise(rng.normal(3, 2, (500, 24)), rng.normal(-1, 5, (300, 24)))
    pool = np.concatenate([sa, sb])
    np.testing.assert_allclose(pool.mean(0), 0, atol=1e-12)
    np.testing.assert_allclose(pool.std(0), 1, atol=1e-12)


@pytest.mark.parametrize("bad, field", [([[np.nan, 1.0]], "sources[1]: contains NaN"),
                                        ([[1.0, 2.0, 3.0]], "sources[1]: expected 2 coordinates"),
                                        (np.zeros((0, 2)), "sources[1]: no samples"),
                                        ([1.0, 2.0], "sources[1]: expected an (N, D) array")])
def test_bad_input_names_the_field(bad, field):
    with pytest.raises(ValueError) as e:
        pooled_stats(np.zeros((2, 2)), bad)
    assert field in str(e.value)

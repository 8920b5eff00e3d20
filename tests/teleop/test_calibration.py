"""Controller-pivot calibration, paper eq. (21), Appendix A: exact recovery by hand, recovery from noisy
synthetic poses (stated tolerance), and clear errors for input that cannot determine the pivot."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.teleop.calibration import calibrate_pivot, corrected_wrist

RZ90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
RX90 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def test_eq21_corrected_wrist_by_hand():
    # x^w = x^c + Q^c rho: rho = (0.1, 0, 0.05) turned by Rz(90) is (0, 0.1, 0.05)
    np.testing.assert_allclose(corrected_wrist([1.0, 2.0, 3.0], RZ90, [0.1, 0.0, 0.05]), [1.0, 2.1, 3.05])


def test_eq21_three_exact_poses_by_hand():
    """Wrist centre c = (0.5, 0.2, 1.0), rho = (0.02, -0.03, 0.08): the controller sits at x^c_k = c - Q_k rho."""
    c, rho = np.array([0.5, 0.2, 1.0]), np.array([0.02, -0.03, 0.08])
    rots = np.stack([np.eye(3), RZ90, RX90])
    # by hand: Rz90 rho = (0.03, 0.02, 0.08), Rx90 rho = (0.02, -0.08, -0.03)
    xs = np.array([c - rho, c - [0.03, 0.02, 0.08], c - [0.02, -0.08, -0.03]])
    cal = calibrate_pivot(xs, rots)
    np.testing.assert_allclose(cal.rho, rho, atol=1e-12)
    np.testing.assert_allclose(cal.wrist_centre, c, atol=1e-12)
    assert cal.residual < 1e-12
    r, centre, residual = cal  # unpacks as (rho, wrist_centre, residual)
    assert residual == cal.residual


def test_eq21_recovers_a_known_pivot_from_noisy_poses():
    """40 poses turned ~35 deg (RMS; up to 56) about random axes, 1 mm (sigma) position noise per axis and 0.5 deg
    orientation noise: the pivot comes back within 3 mm (measured 0.7) and the wrist centre within 2 mm (1.2);
    the residual is the noise level (1.9 mm)."""
    rng = np.random.default_rng(11)
    c, rho = np.array([0.3, -0.1, 1.2]), np.array([0.015, -0.04, 0.09])
    rots = [pin.exp3(rng.normal(0.0, 0.35, 3)) for _ in range(40)]
    xs = np.array([c - r @ rho + rng.normal(0.0, 1e-3, 3) for r in rots])
    measured = np.array([r @ pin.exp3(rng.normal(0.0, np.deg2rad(0.5), 3)) for r in rots])
    cal = calibrate_pivot(xs, measured)
    assert np.linalg.norm(cal.rho - rho) < 3e-3
    assert np.linalg.norm(cal.wrist_centre - c) < 2e-3
    assert 0.5e-3 < cal.residual < 3e-3


def test_eq21_pivot_removes_the_false_translation_of_a_pure_wrist_rotation():
    rho = np.array([0.0, 0.0, 0.1])
    c = np.zeros(3)
    x1, x2 = c - rho, c - RX90 @ rho  # the controller swings 14 cm when the wrist turns 90 deg in place
    assert np.linalg.norm(x2 - x1) == pytest.approx(0.1414, abs=1e-4)
    np.testing.assert_allclose(corrected_wrist(x1, np.eye(3), rho), corrected_wrist(x2, RX90, rho), atol=1e-15)


def test_eq21_too_few_poses_is_an_error_naming_the_field():
    with pytest.raises(ValueError, match="positions: .*at least 3 poses, got 2"):
        calibrate_pivot(np.zeros((2, 3)), np.stack([np.eye(3), RZ90]))


def test_eq21_rotation_about_a_single_axis_cannot_determine_the_pivot():
    rots = np.stack([pin.exp3(np.array([0.0, 0.0, a])) for a in np.linspace(-0.8, 0.8, 12)])
    xs = -rots @ np.array([0.0, 0.05, 0.08])
    with pytest.raises(ValueError, match="rotations: spread about the weakest axis .* two axes"):
        calibrate_pivot(xs, rots)
    with pytest.raises(ValueError, match="rotations: spread"):  # no rotation at all
        calibrate_pivot(np.random.default_rng(0).normal(size=(10, 3)), np.stack([np.eye(3)] * 10))


def test_eq21_bad_shapes_and_values_name_the_field():
    rots = np.stack([np.eye(3), RZ90, RX90])
    with pytest.raises(ValueError, match=r"positions: expected shape \(N, 3\)"):
        calibrate_pivot(np.zeros((3, 2)), rots)
    with pytest.raises(ValueError, match=r"rotations: expected shape \(4, 3, 3\)"):
        calibrate_pivot(np.zeros((4, 3)), rots)
    with pytest.raises(ValueError, match="positions: contains NaN"):
        calibrate_pivot(np.full((3, 3), np.nan), rots)
    with pytest.raises(ValueError, match=r"rotations\[1\]: not a rotation matrix"):
        calibrate_pivot(np.zeros((3, 3)), np.stack([np.eye(3), 2 * np.eye(3), RX90]))

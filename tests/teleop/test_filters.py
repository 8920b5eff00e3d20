"""Pose filtering and per-interval limits, paper eq. (22), Appendix A, against hand-computed numbers."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.teleop.filters import FilterParams, HandFilter, PoseFilter, ema, limit_rotation, limit_translation, slerp
from services.teleop.poses import rotation_angle


def rz(a: float) -> np.ndarray:
    return pin.exp3(np.array([0.0, 0.0, a]))


def test_eq22_ema_by_hand():
    # 0.25 * (0.04, 0.08, -0.02) + 0.75 * (0, 0.04, 0) = (0.01, 0.05, -0.005)
    np.testing.assert_allclose(ema([0.0, 0.04, 0.0], [0.04, 0.08, -0.02], 0.25), [0.01, 0.05, -0.005], atol=1e-15)
    np.testing.assert_array_equal(ema([1.0, 2.0, 3.0], [4.0, 5.0, 6.0], 1.0), [4.0, 5.0, 6.0])


def test_eq22_slerp_by_hand():
    # from Rz(0) to Rz(90 deg) a third of the way: Rz(30 deg) = [[cos30, -sin30, 0], [sin30, cos30, 0], [0, 0, 1]]
    c, s = np.sqrt(3) / 2, 0.5
    np.testing.assert_allclose(slerp(np.eye(3), rz(np.pi / 2), 1 / 3), [[c, -s, 0], [s, c, 0], [0, 0, 1]], atol=1e-15)
    # the short way round: Rz(170 deg) -> Rz(-170 deg) halfway is Rz(180 deg), not Rz(0)
    assert rotation_angle(slerp(rz(np.deg2rad(170)), rz(np.deg2rad(-170)), 0.5).T @ rz(np.pi)) < 1e-9


def test_eq22_slerp_matches_quaternion_slerp():
    rng = np.random.default_rng(5)
    for _ in range(20):
        r0, r1, t = pin.exp3(rng.normal(size=3)), pin.exp3(rng.normal(size=3)), float(rng.uniform())
        q = pin.Quaternion(r0).slerp(t, pin.Quaternion(r1))
        np.testing.assert_allclose(slerp(r0, r1, t), q.toRotationMatrix(), atol=1e-9)


def test_eq22_translation_limit_by_hand():
    # v_max = 0.5 m/s, dt = 0.01 s: at most 5 mm; a (30, 40, 0) mm step (50 mm) becomes (3, 4, 0) mm
    x, limited = limit_translation([0.0, 0.0, 0.0], [0.03, 0.04, 0.0], 0.5 * 0.01)
    assert limited
    np.testing.assert_allclose(x, [0.003, 0.004, 0.0], atol=1e-15)
    x, limited = limit_translation([1.0, 0.0, 0.0], [1.003, 0.004, 0.0], 0.005)  # exactly 5 mm: untouched
    assert not limited and np.array_equal(x, [1.003, 0.004, 0.0])


def test_eq22_rotation_limit_by_hand():
    # omega_max = 1 rad/s, dt = 0.1 s: Rz(0.2) -> Rz(0.7) (0.5 rad) is limited to Rz(0.3)
    r, limited = limit_rotation(rz(0.2), rz(0.7), 1.0 * 0.1)
    assert limited
    np.testing.assert_allclose(r, rz(0.3), atol=1e-14)
    r, limited = limit_rotation(rz(0.2), rz(0.25), 0.1)
    assert not limited and np.array_equal(r, rz(0.25))


def test_eq22_pose_filter_sequence_by_hand():
    """alpha_x = 0.5, alpha_Q = 0.5, v_max dt = 0.02 m, omega_max dt = 0.1 rad. First sample passes through."""
    f = PoseFilter(FilterParams(alpha_x=0.5, alpha_q=0.5, v_max=2.0, omega_max=10.0, dt=0.01))
    out = f.step([0.0, 0.0, 0.0], np.eye(3))
    np.testing.assert_array_equal(out.position, [0.0, 0.0, 0.0])
    # EMA: 0.5 * 0.02 = 0.01 (below 0.02, not limited); Slerp: Rz(0.5 * 0.1) = Rz(0.05)
    out = f.step([0.02, 0.0, 0.0], rz(0.1))
    np.testing.assert_allclose(out.position, [0.01, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(out.rotation, rz(0.05), atol=1e-15)
    assert not out.translation_limited and not out.rotation_limited
    # EMA: 0.5 * 0.11 + 0.5 * 0.01 = 0.06, a 0.05 step: limited to 0.01 + 0.02 = 0.03;
    # Slerp: halfway from Rz(0.05) to Rz(0.65) is Rz(0.35), a 0.3 rad step: limited to Rz(0.15)
    out = f.step([0.11, 0.0, 0.0], rz(0.65))
    np.testing.assert_allclose(out.position, [0.03, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(out.rotation, rz(0.15), atol=1e-14)
    assert out.translation_limited and out.rotation_limited
    f.reset()
    assert not f.initialised
    out = f.step([0.5, 0.5, 0.5], rz(1.0))  # after reset the first sample passes through again
    np.testing.assert_array_equal(out.position, [0.5, 0.5, 0.5])
    np.testing.assert_array_equal(out.rotation, rz(1.0))


def test_eq22_parameters_are_checked():
    with pytest.raises(ValueError, match="alpha_x"):
        FilterParams(alpha_x=0.0)
    with pytest.raises(ValueError, match="omega_max"):
        FilterParams(omega_max=-1.0)


def test_hand_filter_by_hand_and_its_bad_coefficient():
    f = HandFilter(0.25)
    np.testing.assert_array_equal(f.step([0.4] * 6), [0.4] * 6)  # the first sample passes through
    np.testing.assert_allclose(f.step([0.8] * 6), [0.5] * 6)  # 0.25 * 0.8 + 0.75 * 0.4
    f.reset([0.0] * 6)
    np.testing.assert_allclose(f.step([1.0] * 6), [0.25] * 6)  # restarted at the given command
    with pytest.raises(ValueError, match="alpha_hand"):
        HandFilter(0.0)
    with pytest.raises(ValueError, match="alpha_hand"):
        FilterParams(alpha_hand=1.5)

"""The Pinocchio model built from the figures: hand-computed FK at q = 0, the figures' limits, the assembly
constants, and the bounded IK (``ArmKinematics.solve``) that the expert and teleop share."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from robot_model.figures import ARM_BASES, MOUNT_POS, PALM_SITE_POS, PIPER
from robot_model.kinematics import ArmKinematics, build_arm_model, hand_q
from shared import action_layout as al


def test_zero_pose_flange_matches_hand_computed_chain():
    """At q = 0 the Piper folds back on itself: flange at (0.055, 0.0014, 0.195) from the base (figures)."""
    kin = ArmKinematics("left")
    p = kin.fk(np.zeros(6), "flange").translation - np.array([0.0, 0.27, 0.0])
    # z: 0.123 + 0.28503 sin(0.10095) + ...: computed by hand from the joint table.
    x2 = -0.28503 * np.cos(0.10095)
    z2 = 0.123 + 0.28503 * np.sin(0.10095)
    assert p[2] == pytest.approx(0.1949, abs=2e-3)
    assert x2 == pytest.approx(-0.2836, abs=1e-3) and z2 == pytest.approx(0.1517, abs=1e-3)
    kin.fk(np.zeros(6), "flange")
    joint3 = kin.data.oMi[3].translation - np.array([0.0, 0.27, 0.0])
    np.testing.assert_allclose(joint3, [x2, 0.0, z2], atol=1e-4)
    assert p[0] == pytest.approx(0.0550, abs=2e-3)


def test_pinocchio_model_has_the_figures_limits():
    model = build_arm_model("right")
    assert model.nq == 17
    np.testing.assert_allclose(model.lowerPositionLimit[:6], al.ARM_LOWER)
    np.testing.assert_allclose(model.upperPositionLimit[:6], al.ARM_UPPER)
    assert tuple(f.lower for f in PIPER) == al.ARM_LOWER and tuple(f.upper for f in PIPER) == al.ARM_UPPER


@pytest.mark.parametrize("side", al.SIDES)
def test_palm_sits_at_the_mount_plus_palm_offset_of_the_flange(side):
    """palm = flange * mount * palm offset; the mount turns the hand -90 deg about the flange z axis."""
    kin = ArmKinematics(side)
    q = np.array([0.3, 1.2, -1.1, 0.2, 0.4, -0.5])
    flange, palm = kin.fk(q, "flange"), kin.fk(q, "palm")
    rz = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # Rz(-pi/2)
    expected = flange.translation + flange.rotation @ (np.asarray(MOUNT_POS) + rz @ np.asarray(PALM_SITE_POS))
    np.testing.assert_allclose(palm.translation, expected, atol=1e-12)
    np.testing.assert_allclose(palm.rotation, flange.rotation @ rz, atol=1e-12)
    np.testing.assert_allclose(kin.model.jointPlacements[1].translation[:2], ARM_BASES[side][:2], atol=1e-12)


def test_hand_q_sets_the_mimic_followers():
    q = hand_q("left", [1.0, 0.5, 0.4, 0.3, 0.2, 0.1])
    # figure order: thumb metacarpal, proximal, distal (= proximal), index prox, distal (1.155 x), ...
    np.testing.assert_allclose(q, [1.0, 0.5, 0.5, 0.4, 0.462, 0.3, 0.3465, 0.2, 0.231, 0.1, 0.1155])


@pytest.mark.parametrize("side", al.SIDES)
def test_solve_reaches_the_fk_of_random_configurations_from_nearby(side):
    kin = ArmKinematics(side)
    rng = np.random.default_rng(3)
    for _ in range(30):
        q_true = rng.uniform(kin.lower, kin.upper)
        q0 = np.clip(q_true + rng.normal(0.0, 0.1, 6), kin.lower, kin.upper)
        sol = kin.solve(kin.fk(q_true), q0)
        assert sol.converged, (q_true, sol)
        assert sol.pos_err < kin.params.pos_tol and sol.rot_err < kin.params.rot_tol
        reached = kin.fk(sol.q)
        assert np.linalg.norm(reached.translation - kin.fk(q_true).translation) == pytest.approx(sol.pos_err)


def test_solve_returns_the_start_unchanged_when_it_is_already_on_target():
    kin = ArmKinematics("left")
    q = np.array([0.1, 1.0, -1.2, 0.3, -0.4, 0.2])
    sol = kin.solve(kin.fk(q), q)
    assert sol.converged and sol.iterations == 0 and np.array_equal(sol.q, q)


def test_solve_stays_inside_a_narrowed_box_and_reports_the_residual():
    kin = ArmKinematics("right")
    q0 = np.array([0.0, 1.0, -1.0, 0.0, 0.3, 0.0])
    target = kin.fk(q0 + np.array([0.3, 0.2, -0.2, 0.1, 0.1, 0.1]))
    lo, hi = q0 - 0.02, q0 + 0.02
    sol = kin.solve(target, q0, lo, hi)
    assert not sol.converged
    assert np.all(sol.q >= lo - 1e-15) and np.all(sol.q <= hi + 1e-15)
    assert sol.pos_err == pytest.approx(np.linalg.norm(kin.fk(sol.q).translation - target.translation))
    assert sol.rot_err == pytest.approx(np.linalg.norm(pin.log6(kin.fk(sol.q).actInv(target)).vector[3:]))
    with pytest.raises(ValueError, match="box is empty"):
        kin.solve(target, q0, q0 + 0.1, q0 - 0.1)


def test_ik_tuple_form_matches_solve():
    kin = ArmKinematics("left")
    q_true = np.array([0.2, 1.3, -1.0, 0.1, 0.2, 0.3])
    q, ok, err = kin.ik(kin.fk(q_true), q_true + 0.05)
    sol = kin.solve(kin.fk(q_true), q_true + 0.05)
    assert ok == sol.converged and err == sol.pos_err and np.array_equal(q, sol.q)

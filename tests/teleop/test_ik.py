"""Dual-arm IK for teleop (H_arm := IK(X*), paper eq. (8), Appendix A) on robot_model's Pinocchio model: reaches
the FK of random valid configurations, respects joint-rate and joint limits, holds on unreachable targets."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.teleop.ik import DualArmIK, IKConfig
from shared import action_layout as al

Q_START = np.array([0.0, 1.2, -1.0, 0.0, 0.6, 0.0])  # palm ~(0.27, +-0.27, 0.24): over the table


@pytest.fixture()
def ik():
    return DualArmIK(IKConfig(dt=1 / 90))


def _q24(left, right) -> np.ndarray:
    q = al.REST.copy()
    q[al.LEFT_ARM], q[al.RIGHT_ARM] = left, right
    return q


def test_eq8_reaches_the_fk_of_random_valid_configurations(ik):
    """Without a rate limit (one solve may move any distance) from a start 0.1 rad (sigma) away per joint."""
    free = DualArmIK(IKConfig(max_joint_rate=1e6))
    rng = np.random.default_rng(2)
    for _ in range(20):
        q_true = {s: rng.uniform(free.kin[s].lower, free.kin[s].upper) for s in al.SIDES}
        targets = {s: free.fk(s, q_true[s]) for s in al.SIDES}
        q0 = {s: np.clip(q_true[s] + rng.normal(0, 0.1, 6), free.kin[s].lower, free.kin[s].upper) for s in al.SIDES}
        res = free.solve(targets, _q24(q0["left"], q0["right"]))
        for s in al.SIDES:
            r = res.arms[s]
            assert r.status == "converged", r
            reached = free.fk(s, r.q)
            assert np.linalg.norm(reached.translation - targets[s].translation) < free.config.solver.pos_tol
            assert np.linalg.norm(pin.log3(reached.rotation.T @ targets[s].rotation)) < free.config.solver.rot_tol


def test_eq8_joint_rate_limit_per_step_then_converges(ik):
    """A wrist turn of 0.3 rad about the palm's y axis at once (the pose filter would never send that much in
    1/90 s): each step moves at most 3.14 rad/s / 90 Hz = 0.0349 rad per joint, the arm is rate-limited, then
    tracking, then converged, never held; the other arm, already on target, keeps its command bit for bit."""
    x0 = ik.fk("left", Q_START)
    target = pin.SE3(x0.rotation @ pin.exp3(np.array([0.0, 0.3, 0.0])), x0.translation)
    q = _q24(Q_START, Q_START)
    step = al.ARM_MAX_RATE / 90
    statuses = []
    for _ in range(30):
        res = ik.solve({"left": target, "right": ik.fk("right", Q_START)}, q)
        new = res.write_into(q.copy())
        assert np.max(np.abs(new[al.LEFT_ARM] - q[al.LEFT_ARM])) <= step + 1e-12
        assert res.arms["right"].status == "converged" and np.array_equal(new[al.RIGHT_ARM], Q_START)
        q = new
        statuses.append(res.arms["left"].status)
        if statuses[-1] == "converged":
            break
    assert statuses[0] == "rate_limited" and statuses[-1] == "converged" and "held" not in statuses
    assert len(statuses) > 3  # 0.3 rad of wrist turn cannot be done in a few 0.035 rad steps


def test_eq8_holds_the_previous_command_on_an_unreachable_target(ik):
    q = _q24(Q_START, Q_START)
    far = pin.SE3(ik.fk("left", Q_START).rotation, np.array([1.5, 0.27, 0.3]))  # 1.2 m beyond the workspace
    res = ik.solve({"left": far, "right": ik.fk("right", Q_START)}, q)
    left = res.arms["left"]
    assert left.held and res.held == ("left",)
    assert np.array_equal(left.q, Q_START)
    assert left.pos_err > 1.0 and "out of reach" in left.reason
    assert res.arms["right"].status == "converged"


def test_eq8_holds_rather_than_swinging_to_a_distant_ik_branch(ik):
    """A 0.8 rad turn about the palm's x axis is reachable, but only ~1.2 rad of joint motion away: hold."""
    x0 = ik.fk("right", Q_START)
    turned = pin.SE3(x0.rotation @ pin.exp3(np.array([0.8, 0.0, 0.0])), x0.translation)
    r = ik.solve_arm("right", turned, Q_START)
    assert r.held and "would swing" in r.reason and np.array_equal(r.q, Q_START)


def test_eq8_near_the_wrist_singularity_the_arm_chases_a_counter_rotation_instead_of_holding(ik):
    """Joint 5 at 0.036 rad (wrist singular): a small turn of the hand needs joints 4 and 6 to counter-rotate by
    ~1 rad while the palm stays put (captured from the pick_place expert). It is the same IK branch (the palm
    sweeps 1 cm off its line on the way, limit 2 cm), so the arm steps toward it at the joint-rate limit and
    arrives; it never holds."""
    q0 = np.array([0.846, 1.845, -1.082, -1.072, 0.036, 0.431])
    target = ik.fk("right", np.array([0.895, 1.869, -1.233, -0.075, 0.267, -0.629]))
    ik.reset()
    q, statuses = _q24(Q_START, q0), []
    for _ in range(60):
        res = ik.solve({"left": ik.fk("left", Q_START), "right": target}, q)
        new = res.write_into(q.copy())
        assert np.max(np.abs(new[al.RIGHT_ARM] - q[al.RIGHT_ARM])) <= al.ARM_MAX_RATE / 90 + 1e-12
        q, status = new, res.arms["right"].status
        statuses.append(status)
        if status == "converged":
            break
    assert "held" not in statuses and statuses[0] == "rate_limited" and statuses[-1] == "converged"
    assert 0.5 < ik.sweep("right", q0, q[al.RIGHT_ARM]) * 100 < 2.0  # cm


def test_eq8_commands_stay_within_joint_limits(ik):
    """Start with joint5 0.01 rad below its limit (1.22 rad) and ask for random nearby poses: every command is
    within the limits, and some sit at the limit (the box is what stops them)."""
    rng = np.random.default_rng(8)
    q_arm = np.array([0.0, 1.2, -1.0, 0.0, 1.21, 0.0])
    q = _q24(q_arm, q_arm)
    at_limit = 0
    for _ in range(60):
        targets = {}
        for s in al.SIDES:
            x = ik.fk(s, q[al.GROUP[f"{s}_arm"].slice])
            targets[s] = pin.SE3(x.rotation @ pin.exp3(rng.normal(0, 0.05, 3)), x.translation + rng.normal(0, 0.005, 3))
        q = ik.solve(targets, q).write_into(q.copy())
        assert al.within_limits(q, tol=0.0)
        arms = np.r_[q[al.LEFT_ARM], q[al.RIGHT_ARM]]
        lo, hi = np.r_[al.ARM_LOWER, al.ARM_LOWER], np.r_[al.ARM_UPPER, al.ARM_UPPER]
        at_limit += int(np.sum(np.isclose(arms, hi, atol=1e-12) | np.isclose(arms, lo, atol=1e-12)))
    assert at_limit > 0


def test_eq8_no_target_holds_and_bad_input_names_the_field(ik):
    q = _q24(Q_START, Q_START)
    res = ik.solve({"left": None, "right": ik.fk("right", Q_START)}, q)
    assert res.arms["left"].held and "not tracked" in res.arms["left"].reason
    assert np.array_equal(res.arms["left"].q, Q_START)
    with pytest.raises(ValueError, match=r"q_prev: expected shape \(24,\)"):
        ik.solve({}, np.zeros(12))
    with pytest.raises(ValueError, match="hold_pos_err"):
        IKConfig(hold_pos_err=0.0)

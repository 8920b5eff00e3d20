"""The retargeting pipeline (calibration -> filter -> RelPose -> IK -> hands) into one A_t (paper eq. (6)):
starts exactly at the robot's pose, applies the pivot, holds untracked sides, names bad input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.teleop.filters import FilterParams
from services.teleop.poses import SideInput, side_inputs
from services.teleop.retarget import RetargetConfig, Retargeter
from shared import action_layout as al
from shared.messages import HandInput, OperatorInput

Q_ARM = np.array([0.0, 1.2, -1.0, 0.0, 0.6, 0.0])
RHO = np.array([0.0, -0.02, 0.09])  # controller origin 9 cm from the wrist centre
CENTRE = {"left": np.array([0.4, 0.2, 1.0]), "right": np.array([0.4, -0.2, 1.0])}


def q_robot() -> np.ndarray:
    q = al.REST.copy()
    q[al.LEFT_ARM], q[al.RIGHT_ARM] = Q_ARM, Q_ARM
    return q


def wrist_turn(turn=np.zeros(3), fingers=0.3, tracked=True, shift=np.zeros(3)) -> dict[str, SideInput]:
    """The operator turns the left wrist by ``turn`` (rotation vector) about its centre; the controller, 9 cm
    from the centre, swings: x^c = c - Q rho."""
    out = {}
    for side in al.SIDES:
        rot = pin.exp3(np.asarray(turn, float)) if side == "left" else np.eye(3)
        centre = CENTRE[side] + (shift if side == "left" else 0.0)
        out[side] = SideInput(centre - rot @ RHO, rot, np.full(6, fingers), tracked or side == "right")
    return out


def settle(r: Retargeter, inputs, n=150):
    for _ in range(n):
        out = r.step(inputs)
    return out


def test_start_returns_the_robot_pose_for_the_arms_and_hand_retargeting_for_the_hands():
    r = Retargeter(pivots={s: RHO for s in al.SIDES})
    out = r.start(q_robot(), wrist_turn(fingers=0.3))
    np.testing.assert_array_equal(out.action[al.LEFT_ARM], Q_ARM)
    np.testing.assert_array_equal(out.action[al.RIGHT_ARM], Q_ARM)
    np.testing.assert_allclose(out.action[al.LEFT_HAND], [0.3] * 6)  # glove calibration: identity
    assert out.action.shape == (al.ACTION_DIM,) and al.within_limits(out.action)


def test_the_pivot_keeps_a_pure_wrist_rotation_from_moving_the_palm():
    """Turning 0.4 rad about x around the wrist centre: with rho the palm turns in place; without, it moves 3.7 cm."""
    turn = np.array([0.4, 0.0, 0.0])
    moved = {}
    for name, pivots in (("with_pivot", {s: RHO for s in al.SIDES}), ("without", None)):
        r = Retargeter(pivots=pivots)
        r.start(q_robot(), wrist_turn())
        out = settle(r, wrist_turn(turn))
        palm0 = r.ik.fk("left", Q_ARM)
        palm = r.ik.fk("left", out.action[al.LEFT_ARM])
        moved[name] = float(np.linalg.norm(palm.translation - palm0.translation))
        assert out.ik.arms["left"].status in ("converged", "tracking"), out.ik.arms["left"]
        np.testing.assert_allclose(palm.rotation, pin.exp3(turn) @ palm0.rotation, atol=0.01)
    assert moved["with_pivot"] < 1e-3
    # by hand: |(I - Rx(0.4)) rho| = 2 sin(0.2) |rho_yz| = 2 * 0.1987 * 0.0922 = 0.0366 m
    assert moved["without"] == pytest.approx(2 * np.sin(0.2) * np.hypot(0.02, 0.09), abs=1e-3)


def test_an_untracked_side_holds_then_reacquires_rate_limited():
    params = FilterParams()
    r = Retargeter(RetargetConfig(filter=params))
    first = r.start(q_robot(), wrist_turn())
    lost = r.step(wrist_turn(shift=np.array([0.1, 0.0, 0.0]), fingers=0.9, tracked=False))
    np.testing.assert_array_equal(lost.action[al.LEFT_ARM], first.action[al.LEFT_ARM])
    np.testing.assert_array_equal(lost.action[al.LEFT_HAND], first.action[al.LEFT_HAND])
    assert lost.ik.arms["left"].held and lost.filtered["left"] is None
    # the tracked side keeps going, its hand command low-pass filtered: 0.35 * 0.9 + 0.65 * 0.3 = 0.51
    np.testing.assert_allclose(lost.action[al.RIGHT_HAND], [0.51] * 6)
    prev = r.filters["left"]._x.copy()
    back = r.step(wrist_turn(shift=np.array([0.1, 0.0, 0.0])))  # 10 cm away when tracking returns
    step = np.linalg.norm(back.filtered["left"].position - prev)
    assert back.filtered["left"].translation_limited and step == pytest.approx(params.v_max * params.dt)


def test_hand_commands_are_low_pass_filtered_from_the_anchor():
    """Sec. III-D's light low-pass on the hand commands: the EMA of eq. (22) with alpha_hand (0.35 at 90 Hz)."""
    r = Retargeter(pivots={s: RHO for s in al.SIDES})
    assert r.start(q_robot(), wrist_turn(fingers=0.3)).action[al.LEFT_HAND] == pytest.approx([0.3] * 6)
    # 0.35 * 0.9 + 0.65 * 0.3 = 0.51, then 0.35 * 0.9 + 0.65 * 0.51 = 0.6465
    assert r.step(wrist_turn(fingers=0.9)).action[al.LEFT_HAND] == pytest.approx([0.51] * 6)
    assert r.step(wrist_turn(fingers=0.9)).action[al.LEFT_HAND] == pytest.approx([0.6465] * 6)
    unfiltered = Retargeter(RetargetConfig(filter=FilterParams(alpha_hand=1.0)))
    unfiltered.start(q_robot(), wrist_turn(fingers=0.3))
    assert unfiltered.step(wrist_turn(fingers=0.9)).action[al.RIGHT_HAND] == pytest.approx([0.9] * 6)
    # takeover: the robot's hand command exactly, then the change of the operator's signal, filtered
    q = q_robot()
    q[al.LEFT_HAND] = 0.5
    held = r.take_over(q, wrist_turn(fingers=0.2))
    np.testing.assert_array_equal(held.action[al.LEFT_HAND], q[al.LEFT_HAND])
    # anchored: 0.5 + (h_f - 0.2), h_f = 0.35 * 0.6 + 0.65 * 0.2 = 0.34 -> 0.64
    assert r.step(wrist_turn(fingers=0.6)).action[al.LEFT_HAND] == pytest.approx([0.64] * 6)


def test_operator_input_messages_feed_the_retargeter():
    msg = OperatorInput.create(operator_id="op1", left=HandInput(pos=CENTRE["left"], quat_wxyz=[1.0, 0, 0, 0]),
                               right=HandInput(pos=CENTRE["right"], quat_wxyz=[0.0, 0, 0, 1.0]))
    inputs = side_inputs(msg)
    np.testing.assert_allclose(inputs["right"].rotation, np.diag([-1.0, -1.0, 1.0]), atol=1e-15)  # 180 deg about z
    out = Retargeter().start(q_robot(), inputs)
    np.testing.assert_array_equal(out.action[al.LEFT_ARM], Q_ARM)


def test_bad_use_and_bad_input_are_clear_errors():
    r = Retargeter()
    with pytest.raises(RuntimeError, match="start"):
        r.step(wrist_turn())
    with pytest.raises(ValueError, match="not tracked; cannot anchor"):
        r.start(q_robot(), wrist_turn(tracked=False))
    with pytest.raises(ValueError, match="inputs: missing side"):
        r.start(q_robot(), {"left": wrist_turn()["left"]})
    with pytest.raises(ValueError, match=r"q_robot: expected shape \(24,\)"):
        r.start(np.zeros(12), wrist_turn())
    with pytest.raises(ValueError, match="pivots\\[left\\]"):
        Retargeter(pivots={"left": [0.0, 0.1]})
    with pytest.raises(ValueError, match="position: contains NaN"):
        SideInput([np.nan, 0, 0], np.eye(3), [0.0])
    with pytest.raises(ValueError, match="fingers: expected 1..32 signals, got 33"):
        SideInput([0, 0, 0], np.eye(3), np.zeros(33))
    with pytest.raises(ValueError, match="ik.dt"):
        RetargetConfig(filter=FilterParams(dt=1 / 30))
    assert RetargetConfig().with_dt(1 / 30).ik.dt == pytest.approx(1 / 30)

"""The operator side of takeover on hand-made event sequences and a manual clock (``TakeoverSession``): preview
before the request, the anchored command exactly the robot's at t_take (paper eq. (20), Appendix A), rejection
with a reason and a retry, release by button / HTTP / tracking loss, HOLD re-sending the last safe command."""

from __future__ import annotations

import numpy as np
import pytest

from services.teleop.hygiene import InputHygiene
from services.teleop.retarget import RetargetConfig, Retargeter
from services.teleop.session import SessionConfig, TakeoverSession, misalignment
from shared import action_layout as al
from tests.teleop.helpers import ManualClock, packet, side

TICK_MS = 1000.0 / 30.0
Q_ARM = np.array([0.0, 1.2, -1.0, 0.0, 0.6, 0.0])


def q_robot(offset: float = 0.0) -> np.ndarray:
    q = al.REST.copy()
    q[al.LEFT_ARM], q[al.RIGHT_ARM] = Q_ARM + offset, Q_ARM
    return q


class Rig:
    """A session fed one packet per 30 Hz tick (the left hand moving ``dx`` per tick along x when asked)."""

    def __init__(self, **config):
        self.clock = ManualClock()
        self.session = TakeoverSession(Retargeter(RetargetConfig().with_dt(al.CONTROL_DT)),
                                       InputHygiene(clock=self.clock), SessionConfig(operator_id="op1", **config),
                                       clock=lambda: self.clock() * 1e-9)
        self.seq, self.x = 0, 0.3

    def tick(self, *, send=True, dx=0.0, tracked=True, buttons=None, mode=None, robot=None, fingers=0.1):
        self.clock.advance(TICK_MS)
        if robot is not None or mode is not None:
            self.session.on_observation(q_robot() if robot is None else robot, mode or "idle")
        packets = []
        if send:
            self.seq, self.x = self.seq + 1, self.x + dx
            packets = [packet(self.seq, self.clock(), left=side((self.x, 0.2, 1.0), tracked=tracked,
                                                                fingers=(fingers,) * 6, name="left"),
                              right=side((0.3, -0.2, 1.0), fingers=(fingers,) * 6, name="right"), buttons=buttons)]
        return self.session.step(packets)

    def to_preview(self):
        self.session.on_observation(q_robot(), "idle")
        for _ in range(4):
            out = self.tick()
        assert self.session.phase == "preview"
        return out

    def engage(self):
        self.to_preview()
        self.session.request()
        out = self.tick()
        assert out.events == (("request", ""),) and self.session.phase == "requested"
        self.session.on_event("engaged", "op1")
        assert self.tick().command is None and self.session.phase == "anchoring"  # waits for a teleop observation
        return self.tick(mode="teleop", robot=q_robot())


def test_nothing_is_sent_before_a_robot_command_and_good_input():
    rig = Rig()
    assert rig.tick().command is None and rig.session.phase == "idle"  # no observation yet
    rig.session.on_observation(q_robot(), "policy")
    outs = [rig.tick() for _ in range(3)]  # the gate needs 3 good packets
    assert outs[-1].command is not None and rig.session.phase == "preview"


def test_the_preview_starts_at_the_robot_command_and_follows_the_operator():
    rig = Rig()
    first = rig.to_preview().command
    arms = np.r_[al.LEFT_ARM, al.RIGHT_ARM]
    np.testing.assert_allclose(first[arms], q_robot()[arms], atol=1e-9)  # start(): arms at the robot's pose at t0
    np.testing.assert_allclose(first[al.LEFT_HAND], 0.1, atol=1e-9)  # hands absolute before takeover (eq. (8))
    moved = [rig.tick(dx=0.002).command for _ in range(10)]
    assert np.abs(moved[-1][al.LEFT_ARM] - first[al.LEFT_ARM]).max() > 1e-3
    np.testing.assert_allclose(moved[-1][al.RIGHT_ARM], first[al.RIGHT_ARM], atol=1e-9)  # the right hand stood still


def test_engaged_anchors_exactly_at_the_robot_command_then_follows_relative_motion():
    rig = Rig()
    rig.to_preview()
    for _ in range(20):  # the operator drifts away from where the preview started
        rig.tick(dx=0.002)
    rig.session.request()
    assert rig.tick().events == (("request", ""),)
    rig.session.on_event("engaged", "op1")
    rig.tick(mode="policy")  # an observation from before the robot switched: not the anchor
    take = q_robot(0.05)
    out = rig.tick(mode="teleop", robot=take)
    assert rig.session.phase == "engaged"
    np.testing.assert_array_equal(out.command, al.clip(take))  # eq. (20) at t_take: no jump
    after = [rig.tick(dx=0.002).command for _ in range(5)]
    steps = np.abs(np.diff(np.array([out.command, *after]), axis=0))
    assert steps[:, al.LEFT_ARM].max() > 0 and np.all(steps <= al.MAX_RATE * al.CONTROL_DT + 1e-9)


def test_a_rejection_keeps_the_reason_and_a_later_request_is_allowed():
    rig = Rig()
    rig.to_preview()
    rig.session.request()
    rig.tick()
    rig.session.on_event("rejected", "op1", "not aligned: left_j1 differs by 0.5 rad")
    out = rig.tick()
    assert rig.session.phase == "preview" and "left_j1" in rig.session.last_reason and out.command is not None
    rig.session.request()
    assert rig.tick().events == (("request", ""),)
    assert rig.session.counters["requests"] == 2 and rig.session.counters["robot_rejected"] == 1


def test_other_operators_decisions_are_ignored():
    rig = Rig()
    rig.to_preview()
    rig.session.request()
    rig.tick()
    rig.session.on_event("engaged", "someone_else")
    rig.tick()
    assert rig.session.phase == "requested"


def test_auto_request_asks_only_when_aligned_and_waits_after_a_rejection():
    rig = Rig(auto_request=True, retry_after_s=0.5)
    rig.session.on_observation(q_robot(), "policy")
    assert not any(rig.tick().events for _ in range(3))  # the third starts the preview
    assert rig.tick().events == (("request", ""),)  # the preview starts aligned: asked at once
    rig.session.on_event("rejected", "op1", "held by another operator")
    rig.tick()
    assert rig.session.phase == "preview" and all(not rig.tick().events for _ in range(10))  # 0.33 s < 0.5 s
    rig.session.on_observation(q_robot(0.5), "policy")  # the policy moved the robot away from the preview
    assert misalignment(q_robot(0.5), rig.session.preview, 0.35, 0.35).startswith("left_")
    assert all(not rig.tick().events for _ in range(10))
    rig.session.on_observation(q_robot(), "policy")  # aligned again
    assert rig.tick().events == (("request", ""),)


def test_auto_request_realigns_a_preview_left_behind_by_the_policy():
    """The policy moved the robot 0.5 rad since t0: after realign_after_s (0.5 s) of misalignment the preview is
    re-anchored at the robot's command there, hands included (the operator lining up), and the request follows."""
    rig = Rig(auto_request=True, realign_after_s=0.5, retry_after_s=0.0)
    rig.session.on_observation(q_robot(0.5), "policy")
    rig.tick()
    rig.session.on_observation(q_robot(), "policy")  # where the preview is anchored: t0
    rig.tick()
    rig.tick()
    assert rig.session.phase == "preview"
    moved = q_robot(0.5)
    moved[al.LEFT_HAND] = 0.95  # and closes the hand (the operator's glove stays open)
    rig.session.on_observation(moved, "policy")  # then the policy moves on
    events = [rig.tick().events for _ in range(20)]
    first = next(i for i, e in enumerate(events) if e)
    assert events[first] == (("request", ""),) and 0.5 <= (first + 1) * TICK_MS / 1000 <= 0.5 + 3 * TICK_MS / 1000
    assert rig.session.counters["realigned"] == 1
    assert not misalignment(moved, rig.session.preview, 0.35, 0.35)


def test_while_waiting_for_the_answer_no_preview_is_sent():
    """The preview goes with the request; one sent after it could reach the robot after it engaged and be
    executed as a teleop command (a jump from the command at t_take): nothing is sent until the answer."""
    rig = Rig()
    rig.to_preview()
    rig.session.request()
    out = rig.tick(dx=0.002)
    assert out.events == (("request", ""),) and out.command is not None
    assert all(rig.tick(dx=0.002).command is None for _ in range(5)) and rig.session.phase == "requested"
    rig.session.on_event("rejected", "op1", "misaligned")
    assert rig.tick().command is not None and rig.session.phase == "preview"


def test_a_request_without_an_answer_is_given_up():
    rig = Rig(reply_timeout_s=0.2)
    rig.to_preview()
    rig.session.request()
    rig.tick()
    for _ in range(8):
        rig.tick()
    assert rig.session.phase == "preview" and rig.session.counters["request_timeouts"] == 1


@pytest.mark.parametrize("how", ["http", "button"])
def test_release_by_the_operator_sends_released_and_goes_back_to_preview(how):
    rig = Rig()
    rig.engage()
    if how == "http":
        rig.session.release()
        out = rig.tick()
    else:
        out = rig.tick(buttons={"release": 1.0})
        assert not rig.tick(buttons={"release": 1.0}).events  # held down: one edge, one release
    assert out.events == (("released", "operator"),) and out.command is None
    assert rig.session.phase == "preview"


def test_the_engage_button_requests_on_its_rising_edge():
    rig = Rig()
    rig.to_preview()
    assert rig.tick(buttons={"engage": 1.0}).events == (("request", ""),)
    assert rig.tick(buttons={"engage": 1.0}).events == ()


def test_hold_resends_the_last_safe_command_then_tracking_loss_releases_the_robot():
    rig = Rig()
    rig.engage()
    for _ in range(3):
        rig.tick(dx=0.002)
    held, states = [], []
    for _ in range(10):  # 0.33 s: bridged, then past the gap budget (hold), before the release
        held.append(rig.tick(send=False))
        states.append(rig.session.hygiene.gate.state)
    first_hold = states.index("hold")
    assert first_hold > 0 and set(states[first_hold:]) == {"hold"}
    for out in held[first_hold:]:  # the last command sent before the hold, every tick
        np.testing.assert_array_equal(out.command, held[first_hold - 1].command)
    outs = [rig.tick(send=False) for _ in range(25)]  # past release_after_s (1 s)
    at = [i for i, o in enumerate(outs) if o.events]
    assert len(at) == 1 and outs[at[0]].events == (("released", "tracking lost"),)
    assert rig.session.phase == "idle" and "tracking lost" in rig.session.last_reason
    assert all(o.command is None for o in outs[at[0]:])
    for _ in range(4):  # input comes back: a fresh preview at the robot's current command, no request
        out = rig.tick()
    assert rig.session.phase == "preview" and not out.events


def test_the_robot_releasing_us_reanchors_the_preview():
    rig = Rig()
    rig.engage()
    rig.session.on_event("released", "op1", "episode reset")
    rig.session.on_observation(q_robot(0.2), "idle")  # the reset moved the robot
    out = rig.tick()
    assert rig.session.phase == "preview" and "episode reset" in rig.session.last_reason
    arms = np.r_[al.LEFT_ARM, al.RIGHT_ARM]
    np.testing.assert_allclose(out.command[arms], q_robot(0.2)[arms], atol=1e-9)



def test_engaged_commands_never_move_faster_than_the_robot_allows():
    rig = Rig()
    start = rig.engage().command
    outs = [rig.tick(fingers=0.9) for _ in range(20)]  # the glove closes at once; eq. (20) would jump with it
    cmds = np.array([start, *(o.command for o in outs)])
    steps = np.abs(np.diff(cmds, axis=0))
    assert steps.max() == pytest.approx(0.99 * al.HAND_MAX_RATE * al.CONTROL_DT)
    assert np.all(steps <= 0.99 * al.MAX_RATE * al.CONTROL_DT + 1e-12)
    assert cmds[-1][al.LEFT_HAND].min() > start[al.LEFT_HAND].max() + 0.3  # it got there, at the rate limit
    assert rig.session.counters["rate_limited"] > 0


def test_a_request_on_a_held_input_tick_is_sent_when_the_input_is_usable_again():
    """POST /v1/takeover landing while input hygiene holds the input (a tracking gap) is kept, not dropped: the
    first tick with a usable preview sends it."""
    rig = Rig()
    rig.to_preview()
    for _ in range(6):  # past the gap budget: the input is held
        rig.tick(send=False)
    assert rig.session.hygiene.gate.state == "hold"
    rig.session.request()
    outs = [rig.tick(send=False) for _ in range(2)] + [rig.tick() for _ in range(4)]
    sent = [i for i, o in enumerate(outs) if o.events == (("request", ""),)]
    assert len(sent) == 1 and sent[0] >= 2, [o.events for o in outs]
    assert rig.session.phase == "requested" and rig.session.counters["requests"] == 1
    assert rig.session.counters["requests_expired"] == 0


def test_a_request_that_cannot_be_sent_expires_with_a_reason():
    rig = Rig(request_wait_s=0.2)
    rig.to_preview()
    for _ in range(6):
        rig.tick(send=False)
    rig.session.request()
    outs = [rig.tick(send=False) for _ in range(8)]  # 0.27 s of held input
    assert not any(o.events for o in outs)
    assert rig.session.counters["requests_expired"] == 1 and "request expired" in rig.session.last_reason
    outs = [rig.tick() for _ in range(4)]  # input back: the expired request is not sent late
    assert not any(o.events for o in outs) and rig.session.counters["requests"] == 0


def test_a_release_cancels_a_pending_request():
    rig = Rig()
    rig.to_preview()
    for _ in range(6):
        rig.tick(send=False)
    rig.session.request()
    rig.tick(send=False)
    rig.session.release()
    outs = [rig.tick() for _ in range(4)]
    assert not any(o.events for o in outs) and rig.session.counters["requests"] == 0


def test_a_misalignment_rejection_lines_the_preview_up_with_the_robot_for_the_next_press():
    """Without --auto-request too: the policy moved the robot since the preview's t0, the robot rejects the request
    as not aligned, and the next tick's preview starts at the robot's command (arms and hands, eq. (20)), so the
    operator's second press is within the tolerances."""
    rig = Rig()
    rig.to_preview()
    moved = q_robot(0.5)
    moved[al.LEFT_HAND] = 0.8
    rig.session.on_observation(moved, "policy")
    rig.session.request()
    rig.tick()
    rig.session.on_event("rejected", "op1", "not aligned: left_j1 differs from the robot command by 0.500 rad")
    out = rig.tick()
    assert rig.session.phase == "preview" and rig.session.counters["realigned"] == 1
    assert "not aligned" in rig.session.last_reason
    np.testing.assert_allclose(out.command, al.clip(moved), atol=1e-9)
    assert not misalignment(moved, out.command, 0.35, 0.35)
    rig.session.request()
    assert rig.tick().events == (("request", ""),)


def test_other_rejections_keep_the_preview_where_it_is():
    rig = Rig()
    rig.to_preview()
    rig.session.request()
    rig.tick()
    rig.session.on_event("rejected", "op1", "robot is held by operator 'op2'")
    rig.tick()
    assert rig.session.phase == "preview" and rig.session.counters["realigned"] == 0

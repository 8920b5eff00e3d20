"""The operator's pivot-calibration routine in the takeover session (paper eq. (21), Appendix A): packets of a
wrist kept still while the hand turns recover the known pivot, go into the retargeter (the preview re-anchored)
and into the calibration file (merged, atomic, validated on load); a moving wrist, too few poses or a held robot
fail with the reason; no takeover is requested while it runs."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

from services.teleop.calibration_routine import PivotRoutine, load_calibration, save_calibration
from services.teleop.hygiene import InputHygiene
from services.teleop.retarget import RetargetConfig, Retargeter
from services.teleop.session import SessionConfig, TakeoverSession
from shared import action_layout as al
from tests.teleop.helpers import ManualClock, packet, side
from tests.teleop.test_session import TICK_MS, q_robot

RHO = {"left": np.array([0.01, -0.02, 0.09]), "right": np.array([-0.015, 0.02, 0.08])}
WRIST = {"left": np.array([0.3, 0.2, 1.0]), "right": np.array([0.3, -0.2, 1.0])}


def controller(side_name: str, k: int, rng, drift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """x^c = x^w - Q^c rho for a hand turning about two axes, 1 mm of tracker noise (plus ``drift`` m/tick)."""
    t = k / 30.0
    q = pin.exp3(np.array([0.5 * np.sin(2.1 * t), 0.4 * np.sin(3.3 * t), 0.2 * np.cos(1.3 * t)]))
    x = WRIST[side_name] + np.array([drift * k, 0, 0]) - q @ RHO[side_name] + rng.normal(0, 0.001, 3)
    return x, pin.Quaternion(q).coeffs()[[3, 0, 1, 2]]  # (w, x, y, z)


class Rig:
    def __init__(self, tmp_path=None, **config):
        self.clock = ManualClock()
        path = None if tmp_path is None else str(tmp_path / "op1.json")
        self.session = TakeoverSession(Retargeter(RetargetConfig().with_dt(al.CONTROL_DT)),
                                       InputHygiene(clock=self.clock),
                                       SessionConfig(operator_id="op1", calibration_file=path, **config),
                                       clock=lambda: self.clock() * 1e-9)
        self.session.on_observation(q_robot(), "policy")
        self.seq, self.rng = 0, np.random.default_rng(0)

    def tick(self, drift: float = 0.0, buttons=None):
        self.clock.advance(TICK_MS)
        self.seq += 1
        sides = {}
        for s in al.SIDES:
            x, quat = controller(s, self.seq, self.rng, drift)
            sides[s] = side(x, quat, name=s)
        return self.session.step([packet(self.seq, self.clock(), buttons=buttons, **sides)])

    def run(self, seconds: float, **kw):
        return [self.tick(**kw) for _ in range(int(seconds * 30))]


def test_the_routine_recovers_the_pivots_and_the_preview_uses_them(tmp_path):
    rig = Rig(tmp_path)
    rig.run(0.2)
    assert rig.session.phase == "preview"
    rig.session.calibration.start(duration_s=2.0)
    rig.run(1.0)
    assert rig.session.calibration.status()["state"] == "running" and rig.session.phase == "preview"
    before = rig.session.retargeter.anchor
    rig.run(40 / 30)
    status = rig.session.calibration.status()
    assert status["state"] == "done", status
    for s in al.SIDES:
        got = np.asarray(status["sides"][s]["rho"])
        assert np.linalg.norm(got - RHO[s]) < 0.004, (s, got)  # 1 mm noise on 60 poses
        assert np.array_equal(rig.session.retargeter.pivots[s], got)
        assert status["sides"][s]["poses"] >= 59 and status["sides"][s]["residual_m"] < 0.003
    after = rig.session.retargeter.anchor  # re-anchored with the new pivots: at the (still) wrist centre
    assert after is not before and rig.session.phase == "preview"
    for s in al.SIDES:
        assert np.linalg.norm(after.source[s].translation - WRIST[s]) < 0.005
        assert np.linalg.norm(before.source[s].translation - WRIST[s]) > 0.02  # the controller, not the wrist
    assert rig.session.counters["calibrations"] == 1
    saved = load_calibration(tmp_path / "op1.json")
    assert all(np.allclose(saved[s], status["sides"][s]["rho"]) for s in al.SIDES)


def test_a_one_side_run_keeps_the_other_side_in_the_file(tmp_path):
    path = tmp_path / "op1.json"
    rig = Rig(tmp_path)
    rig.run(0.2)
    rig.session.calibration.start(duration_s=1.5)
    rig.run(1.7)
    first = json.loads(path.read_text())["sides"]
    rig.session.calibration.start(duration_s=1.5, sides=["left"])
    rig.run(1.7)
    second = json.loads(path.read_text())["sides"]
    assert second["right"] == first["right"] and second["left"] != first["left"]
    assert not list(tmp_path.glob("*.tmp"))


def test_a_moving_wrist_fails_naming_the_residual_and_keeps_the_old_pivots():
    rig = Rig()
    rig.run(0.2)
    rig.session.calibration.start(duration_s=1.5)
    rig.run(1.7, drift=0.002)  # the wrist walks 2 mm per tick (10 cm over the routine)
    status = rig.session.calibration.status()
    assert status["state"] == "failed" and "the wrist moved" in status["error"] and status["error"].startswith("left")
    assert all(np.array_equal(rig.session.retargeter.pivots[s], np.zeros(3)) for s in al.SIDES)


def test_the_button_starts_it_and_no_takeover_is_requested_while_it_runs():
    rig = Rig(auto_request=True, arm_tolerance=10.0, hand_tolerance=10.0)
    rig.run(0.2, buttons={"calibrate": 1.0})  # held down: one rising edge
    assert rig.session.calibration.status()["state"] == "running"
    outs = rig.run(5.5)
    assert rig.session.calibration.status()["state"] == "done"
    first_request = next(i for i, o in enumerate(outs) if ("request", "") in o.events)
    assert first_request >= (5.0 - 0.2) * 30 - 2  # not before the 5 s default routine ended


def test_asking_while_held_fails_and_a_short_run_names_the_poses():
    rig = Rig()
    rig.run(0.2)
    rig.session.request()
    rig.tick()
    assert rig.session.phase == "requested"  # the robot may be ours from now on
    rig.session.calibration.start(duration_s=1.0)
    rig.tick()
    status = rig.session.calibration.status()
    assert status["state"] == "failed" and "release it first" in status["error"]
    routine = PivotRoutine(["right"], 1.0, started=0.0)
    with pytest.raises(ValueError, match=r"right: 0 tracked poses in 1 s, need 30"):
        routine.finish()
    with pytest.raises(ValueError, match="duration_s"):
        PivotRoutine(["left"], 0.1, started=0.0)
    with pytest.raises(ValueError, match="sides"):
        PivotRoutine(["up"], 1.0, started=0.0)


def test_a_bad_calibration_file_names_the_field(tmp_path):
    path = tmp_path / "c.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match="cannot read"):
        load_calibration(path)
    doc = {"format": "ew2d-teleop-calibration", "version": 1, "sides": {"left": {"rho": [0, 0]}}}
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"sides\.left\.rho"):
        load_calibration(path)
    save_calibration(path, {**doc, "sides": {"right": {"rho": [0.0, 0.1, 0.2]}}})  # the bad one is set aside
    assert list(load_calibration(path)) == ["right"] and (tmp_path / "c.json.bad").exists()

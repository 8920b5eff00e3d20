"""The expert's operator-like variation (services/robot_sim/tasks/variation.py) and its home move to the start joints."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from shared import action_layout as al
from shared.episodes import EpisodeStore
from services.robot_sim.config import SimConfig
from services.robot_sim.expert import Expert, run_expert_episode
from services.robot_sim.mujoco_robot import MujocoRobot
from services.robot_sim.tasks.script import Waypoint
from services.robot_sim.tasks.variation import NONE, OperatorVariation, is_free_space, vary

ORIGIN = pin.SE3(np.eye(3), np.array([0.3, 0.0, 0.2]))


def _plan() -> list[Waypoint]:
    return [
        Waypoint(1.0, ORIGIN, None, "hover", joint_space=True),
        Waypoint(0.8, ORIGIN, None, "descend"),
        Waypoint(0.5, None, np.ones(6), "close"),
        Waypoint(1.2, ORIGIN, None, "carry", joint_space=True),
        Waypoint(0.6, ORIGIN, None, "retreat"),
        Waypoint(1.5, ORIGIN, None, "home", joint_space=True, home=True),
    ]


def _target(wp: Waypoint) -> np.ndarray:
    pose = wp.pose(None) if callable(wp.pose) else wp.pose
    return pose.translation


def test_none_keeps_the_plan():
    plan = _plan()
    out = vary(plan, NONE, np.random.default_rng(0))
    assert [w.label for w in out] == [w.label for w in plan]
    assert [w.duration for w in out] == [w.duration for w in plan]
    assert all(o.pose is p.pose for o, p in zip(out, plan))


def test_only_free_space_moves_are_offset_and_within_bounds():
    v = OperatorVariation(pause_prob=0.0)
    for seed in range(50):
        out = vary(_plan(), v, np.random.default_rng(seed))
        by = {w.label: w for w in out}
        assert by["descend"].pose is ORIGIN and by["home"].pose is ORIGIN and by["close"].pose is None
        for label, xy in (("hover", v.approach_xy_m), ("carry", v.offset_xy_m), ("retreat", v.offset_xy_m)):
            d = _target(by[label]) - ORIGIN.translation
            assert np.all(np.abs(d[:2]) <= xy + 1e-12) and abs(d[2]) <= v.offset_z_m + 1e-12, (label, d)
    assert [is_free_space(w) for w in _plan()] == [True, False, False, True, True, False]


def test_an_exact_joint_space_move_keeps_its_target():
    """The place moves' aimed descent is a joint-space move whose end is the object's set-down point: no offset."""
    aimed = Waypoint(1.5, ORIGIN, None, "lower", joint_space=True, exact=True)
    assert not is_free_space(aimed) and is_free_space(Waypoint(1.5, ORIGIN, None, "lower", joint_space=True))
    for seed in range(20):
        out = vary([aimed], OperatorVariation(pause_prob=1.0), np.random.default_rng(seed))
        assert [w.label for w in out] == ["lower"] and out[0].pose is ORIGIN


def test_the_place_moves_aim_the_held_object_and_leave_the_descent_unvaried():
    from services.robot_sim.tasks.grasp import place
    labels = [w.label for w in place((0.3, -0.2), 0.02, 0.2, body="toy")]
    assert labels == ["carry", "aim", "lower", "adjust", "set_down", "release", "open", "retreat"]
    assert [w.label for w in place((0.3, -0.2), 0.02, 0.2)] == ["carry", "lower", "release", "open", "retreat"]
    lower = place((0.3, -0.2), 0.02, 0.2, body="toy")[2]
    assert lower.joint_space and lower.exact and not is_free_space(lower)


class _Scene:
    """What ``place``'s aimed moves read: the commanded palm pose and the held object's measured pose."""
    def __init__(self, palm, obj):
        self.current_pose = pin.SE3(np.eye(3), np.array(palm, float))
        self._obj = pin.SE3(np.eye(3), np.array(obj, float))

    def pose(self, body):
        assert body == "toy"
        return self._obj


def test_the_aim_moves_the_palm_by_the_object_error():
    from services.robot_sim.tasks.grasp import ADJUST_DZ, DROP_DZ, GRASP_DZ, place
    wps = place((0.30, -0.20), 0.02, 0.20, body="toy")
    scene = _Scene(palm=(0.31, -0.18, 0.20), obj=(0.33, -0.17, 0.17))  # object 3 cm / 3 cm off the target
    aim = wps[1].pose(scene).translation
    np.testing.assert_allclose(aim, [0.28, -0.21, 0.20], atol=1e-12)  # palm - (object - target), at carry height
    low = wps[2].pose(scene).translation
    np.testing.assert_allclose(low, [0.28, -0.21, 0.02 + GRASP_DZ + DROP_DZ + ADJUST_DZ], atol=1e-12)
    set_down = wps[4].pose(scene).translation  # straight down from where the palm is commanded
    np.testing.assert_allclose(set_down, [0.31, -0.18, 0.02 + GRASP_DZ + DROP_DZ], atol=1e-12)


def test_pace_and_jitter_bound_every_duration():
    v = OperatorVariation(pause_prob=0.0)
    lo, hi = v.pace[0] * (1 - v.duration_jitter), v.pace[1] * (1 + v.duration_jitter)
    paces = []
    for seed in range(50):
        out = vary(_plan(), v, np.random.default_rng(seed))
        ratios = np.array([o.duration / p.duration for o, p in zip(out, _plan())])
        assert np.all((ratios >= lo - 1e-12) & (ratios <= hi + 1e-12))
        paces.append(ratios.mean())
    assert np.ptp(paces) > 0.1  # episodes differ in pace


def test_pauses_come_only_before_free_space_moves():
    out = vary(_plan(), OperatorVariation(pause_prob=1.0), np.random.default_rng(3))
    labels = [w.label for w in out]
    assert labels == ["pause_before_hover", "hover", "descend", "close", "pause_before_carry", "carry",
                      "pause_before_retreat", "retreat", "home"]
    pauses = [w for w in out if w.label.startswith("pause")]
    assert all(w.pose is None and w.hand is None and 0.2 <= w.duration <= 0.8 for w in pauses)


@pytest.mark.parametrize("field,value", [("pace", (0.0, 1.0)), ("pace", (1.2, 1.0)), ("duration_jitter", 1.0),
                                         ("pause_prob", 1.5), ("pause_s", (0.5, 0.1)), ("offset_xy_m", -0.01)])
def test_bad_settings_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        OperatorVariation(**{field: value})


def _commands(seed: int, variation) -> np.ndarray:
    with MujocoRobot(SimConfig(task="open_box", render=False)) as robot:
        info = robot.reset("open_box", seed)
        expert, cmds = Expert(robot, variation=variation, seed=seed), []
        while len(cmds) < info["max_steps"] and not expert.done:
            cmds.append(robot.send_joint_target(expert.act()))
        return np.array(cmds), expert.q_start


def test_home_ends_at_the_start_joints_and_variation_is_seeded():
    plain, q0 = _commands(1, None)
    np.testing.assert_allclose(plain[-1][al.LEFT_ARM], q0[al.LEFT_ARM], atol=1e-9)  # not another IK branch
    np.testing.assert_allclose(plain[-1][al.RIGHT_ARM], q0[al.RIGHT_ARM], atol=1e-9)
    a, _ = _commands(1, OperatorVariation())
    b, _ = _commands(1, OperatorVariation())
    c, _ = _commands(2, OperatorVariation())
    np.testing.assert_array_equal(a, b)
    assert len(a) != len(plain) or np.abs(a - plain).max() > 1e-3
    assert len(a) != len(c) or np.abs(a - c).max() > 1e-3
    np.testing.assert_allclose(a[-1][al.LEFT_ARM], q0[al.LEFT_ARM], atol=1e-9)


def test_varied_episode_records_its_variation(tmp_path):
    store = EpisodeStore(tmp_path)
    v = OperatorVariation(pace=(0.9, 1.1))
    result = run_expert_episode(SimConfig(task="pick_place", image_hw=(48, 64)), 4, store=store, variation=v)
    assert result["success"]
    meta = store.load(store.episode_indices()[0]).meta
    assert meta["variation"]["pace"] == [0.9, 1.1] and meta["variation"]["approach_xy_m"] == v.approach_xy_m

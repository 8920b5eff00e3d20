"""The DAgger failure detector on hand-made task-status sequences: stalled, dropped, timeout, and what must not
fire (progress, success, a placed object, a hold never confirmed)."""

from __future__ import annotations

import pytest

from training.dagger.detector import DetectorConfig, FailureDetector, TaskSample, detector_config

DT = 0.1  # seconds per step in these sequences
SUB = ("grasp_lift", "place")


def sample(step, score=0, done=(), held=None, success=False) -> TaskSample:
    return TaskSample(step, score, success, {n: n in done for n in SUB}, held)


def run(det: FailureDetector, samples):
    """The first (step, Failure) that fires, or None."""
    for s in samples:
        f = det.update(s)
        if f is not None:
            return s.step, f
    return None


def detector(max_steps=1000, **kw) -> FailureDetector:
    base = dict(stall_s=2.0, drop_s=0.5, grasp_confirm_s=0.3, timeout_fraction=0.9, hold_subtask="grasp_lift", dt=DT)
    return FailureDetector(DetectorConfig(**{**base, **kw}), max_steps)


def test_a_score_that_does_not_move_for_stall_s_is_stalled_at_exactly_that_step():
    step, f = run(detector(), [sample(k) for k in range(100)])
    assert (step, f.reason, f.step) == (20, "stalled", 20) and "unchanged since step 0" in f.detail


def test_progress_restarts_the_stall_clock():
    seq = [sample(k) for k in range(15)] + [sample(k, 5, ("grasp_lift",), held=True) for k in range(15, 60)]
    step, f = run(detector(rules=("stalled",)), seq)
    assert f.reason == "stalled" and step == 35


def test_an_object_let_go_after_the_grasp_is_dropped_after_drop_s():
    seq = ([sample(k, held=False) for k in range(5)] + [sample(k, held=True) for k in range(5, 10)]
           + [sample(k, held=False) for k in range(10, 30)])
    step, f = run(detector(), seq)
    assert f.reason == "dropped" and step == 9 + 5  # last held at 9, 0.5 s later


def test_a_touch_shorter_than_the_grasp_confirmation_is_not_a_grasp():
    seq = [sample(k, held=k in (3, 4)) for k in range(19)]  # two steps held (0.2 s < 0.3 s)
    assert run(detector(), seq) is None


def test_a_latched_hold_subtask_counts_as_grasped_and_a_placed_object_is_not_dropped():
    lifted = [sample(k, 5, ("grasp_lift",), held=k < 8) for k in range(15)]
    assert run(detector(), lifted)[1].reason == "dropped"
    placed = [sample(k, 5, ("grasp_lift",), held=True) for k in range(8)] + \
        [sample(k, 10, ("grasp_lift", "place"), held=False) for k in range(8, 19)]
    assert run(detector(), placed) is None


def test_unknown_hold_state_never_drops_and_no_hold_subtask_disables_the_rule():
    seq = [sample(k, 5, ("grasp_lift",), held=None) for k in range(19)]
    assert run(detector(), seq) is None
    seq = [sample(k, held=k < 5) for k in range(19)]
    assert run(detector(hold_subtask=None), seq) is None


def test_timeout_fires_at_the_fraction_of_max_steps():
    seq = [sample(k, score=k // 10) for k in range(200)]  # always progressing: no stall
    step, f = run(detector(max_steps=100, timeout_fraction=0.5), seq)
    assert (step, f.reason) == (50, "timeout")


def test_nothing_fires_on_success_and_a_failure_is_sticky_until_reset():
    det = detector()
    assert run(det, [sample(k, 10, SUB, success=True) for k in range(100)]) is None
    det = detector()
    step, f = run(det, [sample(k) for k in range(25)])
    assert det.update(sample(30, 5, ("grasp_lift",))) is f
    det.reset()
    assert det.failure is None and det.update(sample(31)) is None


def box_sample(step, done=(), held=None) -> TaskSample:
    names = ("open_lid", "take_out", "place")
    return TaskSample(step, 4 * ("open_lid" in done), False, {n: n in done for n in names}, held)


def test_touching_the_object_before_the_earlier_subtask_is_out_of_order():
    det = lambda **kw: detector(hold_subtask="take_out", stall_s=100.0, **kw)  # noqa: E731
    seq = [box_sample(k, held=False) for k in range(6)] + [box_sample(6, held=True)]
    step, f = run(det(), seq)  # the lid not open yet, the toy touched: at once, no confirmation wait
    assert (step, f.reason) == (6, "out_of_order") and "before open_lid" in f.detail
    after = [box_sample(k, held=False) for k in range(4)] + [box_sample(k, ("open_lid",), held=True)
                                                               for k in range(4, 12)]
    assert run(det(), after) is None  # the lid open first: a grasp in its turn
    assert run(det(), [box_sample(k, held=None) for k in range(10)]) is None  # hold state unknown
    assert run(det(rules=("stalled", "dropped", "timeout")), seq) is None
    assert run(detector(stall_s=100.0), [sample(k, held=True) for k in range(10)]) is None  # first subtask: inert


def test_rules_select_what_may_fire():
    assert run(detector(max_steps=30, rules=("timeout",)), [sample(k) for k in range(40)])[1].reason == "timeout"


@pytest.mark.parametrize("kw, field", [({"stall_s": 0}, "stall_s"), ({"timeout_fraction": 1.5}, "timeout_fraction"),
                                       ({"rules": ("bored",)}, "rules"), ({"drop_s": -1}, "drop_s")])
def test_bad_configuration_names_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        DetectorConfig(**kw)


def test_status_dicts_are_read_and_a_missing_field_is_named():
    s = TaskSample.from_status({"step": 3, "score": 5, "success": False, "subtasks": {"grasp_lift": True},
                                "task": "pick_place"}, held=True)
    assert (s.step, s.score, s.held, dict(s.subtasks)) == (3, 5, True, {"grasp_lift": True})
    with pytest.raises(ValueError, match="status.subtasks"):
        TaskSample.from_status({"step": 1, "score": 0, "success": False})
    with pytest.raises(KeyError, match="valid: open_box, pick_place"):
        detector_config("stack_cups")



@pytest.mark.parametrize("task, seeds", [("pick_place", (200003,)),
                                         ("open_box", (200004, 200009, 200002, 200010, 200016))])
def test_the_task_defaults_do_not_fire_on_the_scripted_expert(task, seeds):
    """A demonstrator doing the task is no failure: the slowest seeds measured (the longest wait between subtask
    latches, 4.7 s / 6.9 s with operator variation) run to success without the default detector firing.
    open_box 200002 / 200010 / 200016: with the take-out's fingers straight the expert's hand stayed on the box's
    rim there (blocked, and the seed failed); with the curled pre-shape they succeed."""
    from services.robot_sim.config import SimConfig
    from services.robot_sim.expert import Expert
    from services.robot_sim.mujoco_robot import MujocoRobot
    from services.robot_sim.tasks.variation import OperatorVariation
    from training.dagger.scene import task_sample
    with MujocoRobot(SimConfig(task=task, render=False)) as robot:
        for seed in seeds:
            info = robot.reset(task, seed)
            expert, det = Expert(robot, variation=OperatorVariation(), seed=seed), FailureDetector(
                detector_config(task), info["max_steps"])
            for k in range(info["max_steps"]):
                robot.send_joint_target(expert.act())
                sample = task_sample(robot)
                f = det.update(sample)
                assert f is None, f"{task} seed {seed}: fired on the expert: {f}"
                if sample.success:
                    break
            assert sample.success, f"{task} seed {seed}: the expert did not succeed"


def gap_sample(step, gap) -> TaskSample:
    return TaskSample(step, 0, False, {n: False for n in SUB}, None, gap)


def test_an_arm_short_of_its_command_for_blocked_s_is_blocked_and_a_dip_restarts_the_clock():
    det = lambda: detector(stall_s=100.0, blocked_m=0.06, blocked_s=0.5)  # noqa: E731
    step, f = run(det(), [gap_sample(k, 0.07 if k >= 5 else 0.01) for k in range(30)])
    assert (step, f.reason) == (10, "blocked") and "since step 5" in f.detail  # 0.5 s at 0.1 s per step
    dip = [gap_sample(k, 0.05 if k == 8 else (0.07 if k >= 5 else 0.0)) for k in range(30)]
    assert run(det(), dip)[0] == 14  # over again from step 9
    assert run(det(), [gap_sample(k, 0.06) for k in range(30)]) is None  # at the threshold: not beyond it
    assert run(det(), [gap_sample(k, None) for k in range(30)]) is None  # no gap known: the rule is inert
    assert run(detector(stall_s=100.0, rules=("stalled",)), [gap_sample(k, 1.0) for k in range(30)]) is None


def test_status_arm_gap_is_read_and_validated():
    base = {"step": 3, "score": 0, "success": False, "subtasks": {}}
    assert TaskSample.from_status({**base, "arm_gap_m": 0.125}).arm_gap_m == 0.125
    assert TaskSample.from_status(base, arm_gap_m=0.5).arm_gap_m == 0.5
    assert TaskSample.from_status(base).arm_gap_m is None
    for bad in (-0.1, "far", True, float("nan")):
        with pytest.raises(ValueError, match="status.arm_gap_m"):
            TaskSample.from_status({**base, "arm_gap_m": bad})
    with pytest.raises(ValueError, match="blocked_m"):
        DetectorConfig(blocked_m=0)


def test_arm_gap_is_the_palm_chord_of_a_base_rotation_on_the_arm_that_moved():
    """Turning joint 1 (a vertical axis) by theta moves the palm on a circle of radius r about that axis:
    the gap is the chord 2 r sin(theta / 2), whichever arm turned, and 0 with no difference."""
    import numpy as np
    import pinocchio as pin

    from shared import action_layout as al
    from training.dagger.scene import _palm_kinematics, arm_gap

    q = al.REST.copy()
    assert arm_gap(q, q) == 0.0
    for side, sl in (("left", al.LEFT_ARM), ("right", al.RIGHT_ARM)):
        kin = _palm_kinematics(side)
        pin.forwardKinematics(kin.model, kin.data, kin.full_q(q[sl]))
        axis_at, axis = kin.data.oMi[1].translation, kin.data.oMi[1].rotation[:, 2]
        p = kin.fk(q[sl]).translation - axis_at
        r = np.linalg.norm(p - axis * (p @ axis))
        cmd = q.copy()
        cmd[sl.start] += 0.5
        assert arm_gap(q, cmd) == pytest.approx(2 * r * np.sin(0.25), abs=1e-9)
    with pytest.raises(ValueError, match="q and command"):
        arm_gap(q[:12], q)


def test_an_arm_pushed_into_the_table_fires_blocked_and_the_same_motion_in_free_space_does_not():
    """MuJoCo: the right shoulder ramped (at the safety layer's joint-rate scale) to 2.6 rad drives the hand into
    the table, which holds it there: blocked; ramped to 1.2 rad it moves freely and tracks its command."""
    import numpy as np

    from services.robot_sim.config import SimConfig
    from services.robot_sim.mujoco_robot import MujocoRobot
    from shared import action_layout as al
    from training.dagger.scene import task_sample

    def fired(shoulder: float):
        robot.reset("open_box", 100000)
        target = robot.read_state().q.copy()
        target[al.RIGHT_ARM.start + 1] = shoulder
        det = FailureDetector(detector_config("open_box"), 900)
        for _ in range(90):
            last = robot.read_state().last_command
            robot.send_joint_target(last + np.clip(target - last, -0.05, 0.05))
            f = det.update(task_sample(robot))
            if f is not None:
                return f
        return None

    with MujocoRobot(SimConfig(task="open_box", render=False)) as robot:
        assert fired(1.2) is None
        f = fired(2.6)
    assert f is not None and f.reason == "blocked"


def test_the_dagger_sim_service_status_carries_the_arm_gap_the_process_loop_reads():
    """robot_sim under DAgger reports ``arm_gap_m`` in its task status (the episode API's status reply), so
    ``TaskSample.from_status`` gives the process loop's detector the blocked rule: 0 at rest, > 0 once a command
    is ahead of the arm."""
    import numpy as np

    from services.robot_sim.config import SimConfig
    from shared import action_layout as al
    from training.dagger.sim_service import SceneReportingRobot

    with SceneReportingRobot(SimConfig(task="open_box", render=False)) as robot:
        robot.reset("open_box", 100000)
        robot.send_joint_target(robot.read_state().q)
        assert TaskSample.from_status(robot.task_status()).arm_gap_m == pytest.approx(0.0, abs=1e-3)
        cmd = robot.read_state().q.copy()
        cmd[al.RIGHT_ARM.start] += 0.3  # one 33 ms tick cannot turn the base this far
        robot.send_joint_target(cmd)
        assert TaskSample.from_status(robot.task_status()).arm_gap_m > 0.01
        assert np.isfinite(robot.task_status()["arm_gap_m"])

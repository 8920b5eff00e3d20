"""Task scoring: sequential subtasks summing to 10, latching, the two tasks' conditions, the registry."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from shared import action_layout as al
from services.robot_sim.config import SimConfig
from services.robot_sim.mujoco_robot import MujocoRobot
from services.robot_sim.tasks import Progress, Subtask, Task, make_task, task_names
from services.robot_sim.tasks.objects import set_free_pose


class _Scripted(Task):
    name = "scripted"
    subtasks = (Subtask("a", 4), Subtask("b", 3), Subtask("c", 3))

    def __init__(self):
        super().__init__()
        self.truth = {"a": False, "b": False, "c": False}

    def add_to_spec(self, spec):
        pass

    def randomize(self, model, data, rng):
        pass

    def conditions(self, model, data):
        return dict(self.truth)


def test_subtasks_latch_in_order_and_score_their_points():
    task = _Scripted()
    p = Progress(task)
    task.truth.update(b=True, c=True)  # later subtasks alone count for nothing
    p.update(None, None, 1)
    assert p.score == 0 and not p.success
    task.truth.update(a=True)
    p.update(None, None, 2)
    assert p.score == 10 and p.success and p.done_step == {"a": 2, "b": 2, "c": 2}
    task.truth.update(a=False, b=False, c=False)  # latched: losing the condition later keeps the points
    p.update(None, None, 3)
    assert p.score == 10


def test_points_must_sum_to_ten():
    class Bad(_Scripted):
        subtasks = (Subtask("a", 4), Subtask("b", 3))

    with pytest.raises(ValueError, match="10"):
        Bad()


def test_registry_lists_valid_tasks():
    assert set(task_names()) == {"open_box", "pick_place"}
    with pytest.raises(KeyError, match="valid: open_box, pick_place"):
        make_task("cut_tape")
    for name in task_names():
        assert sum(s.points for s in make_task(name).subtasks) == 10
    assert len(make_task("open_box").subtasks) >= 3


def test_open_box_lid_slid_by_hand_scores_the_first_subtask():
    with MujocoRobot(SimConfig(task="open_box", render=False)) as r:
        info = r.reset(seed=4)
        assert "lid" in info["instruction"] and info["subtasks"] == {"open_lid": 4, "take_out": 3, "place": 3}
        assert r.task.toy_in_box(r.model, r.data)
        with r.lock:
            r.data.joint("lid_slide").qpos[0] = 0.18
            mujoco.mj_forward(r.model, r.data)
        r.send_joint_target(al.REST)
        st = r.task_status()
        assert st["subtasks"] == {"open_lid": True, "take_out": False, "place": False} and st["score"] == 4
        d = r.task_diagnostics()  # what the scoring reads, as numbers: the lid open 0.18 m, the toy still in its box
        assert d["lid_opening_m"] == pytest.approx(0.18, abs=0.01) and not d["toy_touched"]
        assert d["toy_to_pad_m"] > 0.045 and d["toy_height_m"] < 0.01
        toy = r.data.body("toy").xpos[:2]
        pad = r.task.pad_xy(r.data)
        assert (d["pad_x_m"], d["pad_y_m"]) == pytest.approx(tuple(pad), abs=1e-4)
        assert (d["toy_to_pad_dx_m"], d["toy_to_pad_dy_m"]) == pytest.approx(tuple(toy - pad), abs=1e-4)
        assert d["toy_to_pad_m"] == pytest.approx(float(np.hypot(*(toy - pad))), abs=2e-4)


def test_pick_place_block_dropped_on_the_pad_needs_the_grasp_first():
    with MujocoRobot(SimConfig(task="pick_place", render=False)) as r:
        r.reset(seed=2)
        with r.lock:
            pad = r.task.pad_xy(r.data)
            set_free_pose(r.model, r.data, "block", (pad[0], pad[1], 0.021))
            mujoco.mj_forward(r.model, r.data)
            cond = r.task.conditions(r.model, r.data)
        for _ in range(5):
            r.send_joint_target(al.REST)
        assert cond == {"grasp_lift": False, "place": True}
        st = r.task_status()
        assert st["score"] == 0  # placing without the grasp scores nothing
        d = r.task_diagnostics()  # on the pad, resting, not touched
        assert d["block_to_pad_m"] < 0.01 and abs(d["block_height_m"]) < 0.005 and d["block_touched"] is False


def test_object_poses_are_randomised_within_the_workspace():
    with MujocoRobot(SimConfig(task="open_box", render=False)) as r:
        boxes = []
        for seed in range(6):
            r.reset(seed=seed)
            boxes.append(r.task.box_xy(r.model))
            assert r.task.toy_in_box(r.model, r.data)
        boxes = np.array(boxes)
        assert boxes.std(axis=0).min() > 0.005

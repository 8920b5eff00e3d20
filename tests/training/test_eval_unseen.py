"""The unseen object set: held-out colours and shapes that no data source draws, the same layouts as the seen set
for a seed, the seen set unchanged, and the scripted expert still solving an unseen episode."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from services.robot_sim.__main__ import mujoco_robot
from services.robot_sim.avatar import SKIN_TONES
from services.robot_sim.config import SimConfig
from services.robot_sim.mujoco_robot import MujocoRobot
from services.robot_sim.settings import parse_args
from services.robot_sim.tasks import make_task
from services.robot_sim.tasks.object_sets import UNSEEN_COLOURS, UNSEEN_SHAPES
from services.robot_sim.tasks.objects import body_pose
from training.data.generate.hb_scene import COLOURS, TABLE_TONES
from training.eval import EXPERT, evaluate_lockstep

pytest.importorskip("mujoco")
SEEN_TASK_COLOURS = [(0.85, 0.15, 0.12), (0.9, 0.35, 0.6), (0.2, 0.7, 0.3), (0.72, 0.55, 0.35), (0.78, 0.62, 0.40),
                     (0.25, 0.35, 0.75)]  # block, toy, pads, box, lid, handle


def test_held_out_colours_are_far_from_every_training_colour():
    training = [*COLOURS.values(), *TABLE_TONES, *SKIN_TONES, *SEEN_TASK_COLOURS]
    for name, c in UNSEEN_COLOURS.items():
        nearest = min(np.linalg.norm(np.subtract(c, t)) for t in training)
        assert nearest >= 0.35, (name, nearest)
        assert not all(0.2 <= v <= 0.6 for v in c), name  # outside the HB floor's random range
    for a, b in itertools.combinations(UNSEEN_COLOURS.values(), 2):
        assert np.linalg.norm(np.subtract(a, b)) > 0.35


@pytest.mark.parametrize("task, body", [("pick_place", "block"), ("open_box", "toy")])
def test_unseen_objects_differ_from_seen_on_the_same_layout(task, body):
    looks = {}
    for objects in ("seen", "unseen"):
        with MujocoRobot(SimConfig(task=task, objects=objects, render=False)) as r:
            r.reset(seed=100003)
            t = r.task
            geom = t._block_geom if task == "pick_place" else t._toy_geom
            looks[objects] = (r.model.geom_type[geom], r.model.geom_size[geom].copy(), r.model.geom_rgba[geom].copy(),
                              body_pose(r.data, body)[0], r.instruction)
    seen, unseen = looks["seen"], looks["unseen"]
    assert not np.allclose(seen[2], unseen[2])  # another colour ...
    assert min(np.abs(unseen[2][:3] - np.array(c)).max() for c in UNSEEN_COLOURS.values()) < 1e-6
    assert seen[0] != unseen[0] or not np.allclose(seen[1], unseen[1])  # ... and another shape or size
    np.testing.assert_allclose(seen[3][:2], unseen[3][:2], atol=0.01)  # where the seen object lay
    if task == "pick_place":
        assert "red block" in seen[4] and "red block" not in unseen[4]


def test_unseen_shapes_are_not_the_training_shapes():
    kinds = {s.kind for shapes in UNSEEN_SHAPES.values() for s in shapes}
    assert kinds <= {"ellipsoid", "hex_prism", "box"}
    for s in (s for shapes in UNSEEN_SHAPES.values() for s in shapes if s.kind == "box"):
        assert s.half[1] > 0.045  # longer than every HB box (half y <= 45 mm) and the seen 90 mm bar
        assert s.half[2] == 0.02  # the seen half height, which the expert's plans lift and place by


def test_the_expert_solves_an_unseen_episode():
    report = evaluate_lockstep(EXPERT, "pick_place", [100000], objects="unseen")
    assert report["objects"] == "unseen" and report["episodes"][0]["success"]


def test_bad_object_set_names_the_field():
    with pytest.raises(ValueError, match="objects: unknown object set 'novel'"):
        SimConfig(objects="novel")
    with pytest.raises(ValueError, match="objects: unknown object set"):
        make_task("open_box", objects="novel")


def test_robot_sim_service_flag_selects_the_object_set():
    with mujoco_robot(parse_args(["--task", "pick_place", "--objects", "unseen", "--no-render"])) as robot:
        assert robot.config.objects == "unseen" and robot.task.objects == "unseen"
        assert "red block" not in robot.instruction
    with pytest.raises(SystemExit):
        parse_args(["--objects", "novel"])

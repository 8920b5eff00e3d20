"""The authored MuJoCo model matches the Pinocchio model of ``robot_model`` built from the same figures (FK, mimic
structure, masses). The Pinocchio-only checks live in ``tests/robot_model``."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from robot_model.figures import FINGERS, PIPER, REVO2
from robot_model.kinematics import ArmKinematics, hand_q
from shared import action_layout as al
from services.robot_sim.config import SimConfig
from services.robot_sim.model import names
from services.robot_sim.model.scene import build_model


@pytest.fixture(scope="module")
def mj():
    m = build_model(SimConfig(render=False))
    return m, mujoco.MjData(m)


def _set(m, d, side, q_arm, hand_rad):
    for f, v in zip(PIPER, q_arm):
        d.joint(names.arm_joint(side, f.name)).qpos = v
    for f, v in zip(REVO2[side], hand_q(side, hand_rad)):
        d.joint(names.hand_joint(side, f.name)).qpos = v
    mujoco.mj_kinematics(m, d)


@pytest.mark.parametrize("side", al.SIDES)
def test_fk_matches_pinocchio_on_random_configurations(mj, side):
    m, d = mj
    kin = ArmKinematics(side)
    rng = np.random.default_rng(7)
    for _ in range(25):
        q_arm = rng.uniform(kin.lower, kin.upper)
        hand = rng.uniform(0, 1, 6) * np.asarray(al.HAND_JOINT_UPPER)
        _set(m, d, side, q_arm, hand)
        pairs = [("flange", None, names.link_body(side, 6)), ("hand_base", None, names.hand_body(side)),
                 ("palm", names.palm_site(side), None)]
        pairs += [(f"{f}_tip", names.tip_site(side, f), None) for f in FINGERS]
        for frame, site, body in pairs:
            ref = kin.fk(q_arm, frame, hand)
            x = d.site(site) if site else d.body(body)
            pos, rot = x.xpos, (x.xmat if site else x.xmat).reshape(3, 3)
            np.testing.assert_allclose(pos, ref.translation, atol=1e-9, err_msg=frame)
            np.testing.assert_allclose(rot, ref.rotation, atol=1e-9, err_msg=frame)


def test_model_structure_two_arms_two_hands(mj):
    m, _ = mj
    robot_nq = 2 * (6 + 11)
    assert m.nu == al.ACTION_DIM
    assert m.neq == 10  # 5 mimic followers per hand
    for i, joint in enumerate(names.actuated_joints()):
        assert m.actuator(i).name == al.NAMES[i]
        assert m.joint(m.actuator_trnid[i, 0]).name == joint
    hinge_robot = [m.joint(j).name for j in range(m.njnt) if m.joint(j).name.startswith(("left_", "right_"))]
    assert len(hinge_robot) == robot_nq
    for side in al.SIDES:
        assert m.body(names.link_body(side, 6)).mass[0] == pytest.approx(0.150)
        assert m.body(names.hand_body(side)).mass[0] == pytest.approx(0.238)
    for cam in names.CAMERAS:
        assert m.camera(cam).fovy[0] == pytest.approx(42.5)


def test_mimic_followers_track_their_leaders_under_physics(mj):
    m, _ = mj
    d = mujoco.MjData(m)
    d.ctrl[al.RIGHT_HAND] = np.asarray(al.HAND_JOINT_UPPER) * 0.6
    for _ in range(600):
        mujoco.mj_step(m, d)
    for follower, leader, mult in names.mimic_joints("right"):
        assert d.joint(follower).qpos[0] == pytest.approx(mult * d.joint(leader).qpos[0], abs=0.02)
    assert d.joint(names.hand_joint("right", "index_proximal")).qpos[0] == pytest.approx(0.6 * 1.41, abs=0.05)

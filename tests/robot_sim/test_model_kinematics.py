"""The authored MuJoCo model matches a Pinocchio model built from the same figures (FK, mimic structure)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from shared import action_layout as al
from services.robot_sim.config import SimConfig
from services.robot_sim.kinematics import ArmKinematics, build_arm_model, hand_q
from services.robot_sim.model import names
from services.robot_sim.model.figures import FINGERS, PIPER, REVO2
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
    hand = d.ctrl[al.RIGHT_HAND]
    d.ctrl[al.RIGHT_HAND] = np.asarray(al.HAND_JOINT_UPPER) * 0.6
    assert hand is not None
    for _ in range(600):
        mujoco.mj_step(m, d)
    for follower, leader, mult in names.mimic_joints("right"):
        assert d.joint(follower).qpos[0] == pytest.approx(mult * d.joint(leader).qpos[0], abs=0.02)
    assert d.joint(names.hand_joint("right", "index_proximal")).qpos[0] == pytest.approx(0.6 * 1.41, abs=0.05)


def test_pinocchio_model_has_the_figures_limits():
    model = build_arm_model("right")
    assert model.nq == 17
    np.testing.assert_allclose(model.lowerPositionLimit[:6], al.ARM_LOWER)
    np.testing.assert_allclose(model.upperPositionLimit[:6], al.ARM_UPPER)

"""MuJoCo HAL backend: MIT PD law (paper eq. (18), Appendix A), torque limits, lockstep timing, layout of state,
clipping, reset."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from shared import action_layout as al
from services.robot_sim.config import SimConfig, get_config
from services.robot_sim.mujoco_robot import HAND_SCALE, MujocoRobot, pd_torque, to_joint_space


@pytest.fixture(scope="module")
def robot():
    with MujocoRobot(SimConfig(task="pick_place", render=False)) as r:
        yield r


def test_pd_torque_hand_computed():
    """Paper eq. (18): tau = Kp (q_hat - q) - Kd dq; 2 * 0.75 - 0.5 * 0.5 = 1.25, clipped to 1.0 by the limit."""
    assert pd_torque(2.0, 0.5, 1.0, 0.25, 0.5) == pytest.approx(1.25)
    np.testing.assert_allclose(pd_torque([2.0, 2.0], [0.5, 0.5], [1.0, -1.0], [0.25, 0.0], [0.5, 0.0], [1.0, 1.0]),
                               [1.0, -1.0])


def test_actuator_forces_follow_eq18(robot):
    robot.reset(seed=3)
    rng = np.random.default_rng(0)
    cfg = robot.config
    for _ in range(5):
        target = np.clip(al.REST + rng.normal(0, 0.3, al.ACTION_DIM), al.LOWER, al.UPPER)
        robot.send_joint_target(target)
        with robot.lock:
            m, d = robot.model, robot.data
            mujoco.mj_forward(m, d)
            qj = d.qpos[robot._qadr]
            dqj = d.qvel[robot._dadr]
            expected = pd_torque(np.array(cfg.kp), np.array(cfg.kd), to_joint_space(target), qj, dqj,
                                 np.array(cfg.torque_limit))
            np.testing.assert_allclose(d.actuator_force, expected, rtol=1e-9, atol=1e-9)


def test_torque_limits_hold_on_a_large_step(robot):
    robot.reset(seed=1)
    far = al.REST.copy()
    far[al.LEFT_ARM] = [1.5, 1.5, -1.5, 1.0, 1.0, 2.0]
    far[al.RIGHT_HAND] = 1.0
    robot.send_joint_target(far)
    with robot.lock:
        f = robot.data.actuator_force.copy()
    limit = np.array(robot.config.torque_limit)
    assert np.all(np.abs(f) <= limit + 1e-9)
    assert np.isclose(np.abs(f[al.LEFT_ARM][0]), limit[0])  # saturated


def test_lockstep_advances_one_control_period_per_command(robot):
    robot.reset(seed=0)
    assert robot.physics_time == 0.0
    for k in range(1, 4):
        robot.send_joint_target(al.REST)
        assert robot.physics_time == pytest.approx(k * al.CONTROL_DT, abs=1e-9)


def test_substeps_follow_physics_dt():
    cfg = SimConfig(task="pick_place", render=False, physics_dt=1 / 300)
    assert cfg.substeps == 10
    with MujocoRobot(cfg) as r:
        assert r.model.opt.timestep == pytest.approx(1 / 300)
        r.send_joint_target(al.REST)
        assert r.physics_time == pytest.approx(1 / 30)
    with pytest.raises(ValueError, match="integer"):
        SimConfig(physics_dt=1 / 700)


def test_state_uses_the_shared_layout_and_tracks_targets(robot):
    robot.reset(seed=0)
    target = al.REST.copy()
    target[al.RIGHT_ARM] = [0.3, 0.8, -0.7, 0.2, -0.3, 0.4]
    target[al.LEFT_HAND] = [0.2, 0.4, 0.5, 0.5, 0.5, 0.5]
    for _ in range(45):
        sent = robot.send_joint_target(target)
    np.testing.assert_allclose(sent, target)
    st = robot.read_state()
    assert st.q.shape == st.dq.shape == (al.ACTION_DIM,)
    np.testing.assert_allclose(st.q[al.RIGHT_ARM], target[al.RIGHT_ARM], atol=0.02)
    np.testing.assert_allclose(st.q[al.LEFT_HAND], target[al.LEFT_HAND], atol=0.03)  # normalised hand units
    np.testing.assert_allclose(st.last_command, target)
    assert np.abs(st.dq).max() < 0.2
    with robot.lock:
        index_distal = robot.data.joint("left_hand_index_distal").qpos[0]
    assert index_distal == pytest.approx(1.155 * 0.5 * HAND_SCALE[al.index("left_hand_index")], abs=0.03)


def test_out_of_range_targets_are_clipped_and_reported(robot):
    robot.reset(seed=0)
    q = al.REST.copy()
    q[al.index("left_joint2")] = 9.0
    q[al.index("right_hand_index")] = 1.7
    sent = robot.send_joint_target(q)
    assert sent[al.index("left_joint2")] == pytest.approx(al.UPPER[al.index("left_joint2")])
    assert sent[al.index("right_hand_index")] == 1.0
    with pytest.raises(ValueError):
        robot.send_joint_target(np.full(al.ACTION_DIM, np.nan))
    with pytest.raises(ValueError):
        robot.send_joint_target(np.zeros(5))


def test_reset_randomises_by_seed(robot):
    def block(seed):
        robot.reset(seed=seed)
        with robot.lock:
            return robot.data.body("block").xpos.copy()

    a, b, a2 = block(11), block(12), block(11)
    np.testing.assert_array_equal(a, a2)
    assert np.linalg.norm(a - b) > 1e-3
    info = robot.reset(seed=11)
    assert info["instruction"] == robot.instruction and info["seed"] == 11
    assert robot.task_status()["score"] == 0


def test_config_registry_names_valid_entries():
    assert get_config("pick_place_fast").render is False
    with pytest.raises(KeyError, match="valid: .*open_box"):
        get_config("nope")
    with pytest.raises(ValueError, match="kp"):
        SimConfig(kp=(1.0,) * 3)
    with pytest.raises(ValueError, match="cameras"):
        SimConfig(cameras=("top", "side"))

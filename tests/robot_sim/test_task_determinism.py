"""Same seed + same commands -> the same physics, bit for bit; different seeds -> different scenes."""

from __future__ import annotations

import numpy as np

from shared import action_layout as al
from services.robot_sim.config import SimConfig
from services.robot_sim.expert import Expert
from services.robot_sim.mujoco_robot import MujocoRobot


def _rollout(seed: int, steps: int = 90) -> tuple[np.ndarray, np.ndarray]:
    with MujocoRobot(SimConfig(task="pick_place", render=False, seed=seed)) as r:
        expert = Expert(r)
        qs, cmds = [], []
        for _ in range(steps):
            cmds.append(r.send_joint_target(expert.act()))
            with r.lock:
                qs.append(r.data.qpos.copy())
        return np.array(qs), np.array(cmds)


def test_same_seed_same_trajectory():
    qa, ca = _rollout(5)
    qb, cb = _rollout(5)
    np.testing.assert_array_equal(ca, cb)
    np.testing.assert_array_equal(qa, qb)


def test_different_seed_different_scene():
    qa, _ = _rollout(5, steps=2)
    qb, _ = _rollout(6, steps=2)
    assert np.abs(qa[-1] - qb[-1]).max() > 1e-3


def test_reset_to_the_same_seed_repeats_the_episode():
    with MujocoRobot(SimConfig(task="open_box", render=False)) as r:
        runs = []
        for _ in range(2):
            r.reset(seed=9)
            for _ in range(20):
                r.send_joint_target(al.REST)
            with r.lock:
                runs.append(r.data.qpos.copy())
        np.testing.assert_array_equal(runs[0], runs[1])

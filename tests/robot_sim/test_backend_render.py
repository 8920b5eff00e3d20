"""Headless rendering of the three cameras (EGL, OSMesa fallback), off the control thread, configurable size."""

from __future__ import annotations

import os
import threading

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from shared import action_layout as al  # noqa: E402
from services.robot_sim.config import SimConfig  # noqa: E402
from services.robot_sim.mujoco_robot import MujocoRobot  # noqa: E402


@pytest.fixture(scope="module")
def robot():
    with MujocoRobot(SimConfig(task="pick_place", image_hw=(60, 80))) as r:
        yield r


def test_three_cameras_render_rgb_of_the_configured_size(robot):
    imgs = robot.read_cameras()
    assert set(imgs) == {"top", "wrist_left", "wrist_right"}
    for name, img in imgs.items():
        assert img.shape == (60, 80, 3) and img.dtype == np.uint8, name
        assert img.std() > 5.0, f"{name} is a flat image"
    assert not np.array_equal(imgs["top"], imgs["wrist_right"])


def test_default_size_is_240_by_320():
    assert SimConfig().image_hw == (240, 320)


def test_wrist_camera_moves_with_the_arm(robot):
    robot.reset(seed=0)
    before = robot.read_cameras()["wrist_right"].astype(int)
    q = al.REST.copy()
    q[al.RIGHT_ARM] = [0.6, 1.2, -1.0, 0.0, -0.6, 0.0]
    for _ in range(30):
        robot.send_joint_target(q)
    after = robot.read_cameras()["wrist_right"].astype(int)
    assert np.abs(after - before).mean() > 3.0


def test_rendering_from_another_thread_while_stepping(robot):
    robot.reset(seed=2)
    frames, errors = [], []

    def render_loop():
        try:
            for _ in range(6):
                frames.append(robot.read_cameras())
        except Exception as e:  # noqa: BLE001
            errors.append(e)

    t = threading.Thread(target=render_loop)
    t.start()
    q = al.REST.copy()
    q[al.LEFT_ARM] = [0.3, 0.9, -0.8, 0.0, 0.4, 0.0]
    steps = 0
    while t.is_alive() or steps < 10:
        robot.send_joint_target(q)
        steps += 1
    t.join()
    assert not errors and len(frames) == 6
    assert all(f["top"].shape == (60, 80, 3) for f in frames)


def test_render_disabled_is_a_clear_error():
    with MujocoRobot(SimConfig(task="pick_place", render=False)) as r:
        with pytest.raises(RuntimeError, match="render"):
            r.read_cameras()

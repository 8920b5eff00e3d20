"""The scripted IK expert solves both tasks on a fixed seed set (measured rate asserted >= 80 %), records episodes.

pick_place runs 10 seeds, open_box 10 seeds, all with render=False (about 1 s of CPU per open_box episode).
"""

from __future__ import annotations

import numpy as np
import pytest

from shared import action_layout as al
from shared.episodes import EpisodeStore
from services.robot_sim.config import SimConfig
from services.robot_sim.expert import run_expert_episode
from services.robot_sim.mujoco_robot import MujocoRobot

SEEDS = tuple(range(10))


@pytest.mark.parametrize("task", ["pick_place", "open_box"])
def test_expert_success_rate_on_fixed_seeds(task):
    cfg = SimConfig(task=task, render=False)
    with MujocoRobot(cfg) as robot:
        results = [run_expert_episode(cfg, seed, robot=robot) for seed in SEEDS]
    rate = np.mean([r["success"] for r in results])
    scores = [r["score"] for r in results]
    print(f"{task}: success {rate:.0%} over seeds {SEEDS}, scores {scores}")
    assert rate >= 0.8, f"{task} expert success {rate:.0%} < 80 % (scores {scores})"
    assert all(r["score"] == 10 for r in results if r["success"])


def test_open_box_expert_sets_the_toy_near_the_pad_centre():
    """The place moves aim the toy's own centre at the pad (closed loop, ``grasp.place(body=...)``). Measured on
    seeds 0-5: the toy ends 0.8-3.0 cm from the centre (mean 1.7), 6/6 solved; aiming the palm instead, 5/6 and
    3.3-5.3 cm (mean 3.9), so the bounds below fail on the old moves."""
    cfg = SimConfig(task="open_box", render=False)
    with MujocoRobot(cfg) as robot:
        results = [run_expert_episode(cfg, seed, robot=robot) for seed in SEEDS[:6]]
    dist = [r["diagnostics"]["toy_to_pad_m"] for r in results if r["success"]]
    print("toy to pad centre [m]:", dist)
    assert len(dist) >= 5
    assert np.mean(dist) < 0.025 and max(dist) < 0.035, dist


def test_expert_episode_is_recorded_with_images_and_sent_commands(tmp_path):
    cfg = SimConfig(task="pick_place", image_hw=(48, 64))
    store = EpisodeStore(tmp_path)
    result = run_expert_episode(cfg, 3, store=store)
    assert result["success"]
    ep = store.load(store.episode_indices()[0])
    assert ep.meta["source"] == "R" and ep.meta["task"] == "pick_place" and ep.meta["seed"] == 3
    assert ep.meta["success"] is True and ep.meta["score"] == 10
    assert ep.meta["instruction"].startswith("pick up the red block")
    assert len(ep.q) == result["steps"] and ep.action.shape == (result["steps"], al.ACTION_DIM)
    assert set(ep.cameras) == {"top", "wrist_left", "wrist_right"}
    assert ep.frame("top", 10).shape == (48, 64, 3)
    assert al.within_limits(ep.action, tol=1e-5)
    # the stored action is the command that was sent: the next state moves towards it
    t = 100
    err_next = np.abs(ep.q[t + 5, al.RIGHT_ARM] - ep.action[t + 4, al.RIGHT_ARM]).mean()
    err_far = np.abs(ep.q[t + 5, al.RIGHT_ARM] - ep.action[t - 60, al.RIGHT_ARM]).mean()
    assert err_next < err_far

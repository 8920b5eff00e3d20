"""Human recording -> episodes through the teleop library: a clean operator (no style, no tracker noise) in a rotated
tracking frame, with controllers whose pivot is found by the calibration sweep, reproduces the expert's commands;
a styled, noisy human does not (its own actions); episodes keep their raw signals beside the steps."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from services.robot_sim.avatar import HumanScene
from services.robot_sim.tasks import make_task
from services.teleop.expert_replay import ExpertTrajectory
from services.teleop.retarget import Retargeter
from shared import action_layout as al
from shared.episodes import EpisodeStore
from training.data.generate.convert import filter_at, load_signals, retarget_timeline, whole_segment, write_episodes
from training.data.generate.human import Rig, record
from training.data.generate.ht import CONTROLLER_GLOVE, HAND_TRACKING, expert_plan
from training.data.generate.style import HumanStyle, StyleDraw, styled

CLEAN = HumanStyle(speed=(1.0, 1.0), pace_wobble=0.0, hesitations_per_10s=0.0, lead_in_s=(0.0, 0.0), offset_m=0.0,
                   offset_rad=0.0, finger_gain=(1.0, 1.0))
SIDES = (("left", al.LEFT_ARM, al.LEFT_HAND), ("right", al.RIGHT_ARM, al.RIGHT_HAND))


@pytest.fixture(scope="module")
def plan():
    actions, info = expert_plan("pick_place", 1)
    assert info["expert_success"]
    return actions, info


def recording(plan, tracker, style=CLEAN, seed=1, source="G"):
    actions, info = plan
    traj = ExpertTrajectory.from_actions(actions)
    motion = styled(traj, StyleDraw.sample(style, traj.duration, seed), style)
    with HumanScene(make_task("pick_place"), seed=info["scene_seed"], renderer=False) as scene:
        return record(scene, motion, Rig("robot", tracker), source=source, instruction="pick", seed=seed,
                      render=False, meta={"task": "pick_place"})


def clean(tracker):
    geometry = dataclasses.replace(tracker.geometry, tracking_yaw=0.7, tracking_offset=(0.1, -0.2, 0.3))
    return dataclasses.replace(tracker, position_noise_m=0.0, rotation_noise_rad=0.0, finger_noise=0.0,
                               loss_rate_hz=0.0, drop_prob=0.0, geometry=geometry)


@pytest.mark.parametrize("tracker", [CONTROLLER_GLOVE, HAND_TRACKING], ids=["controller_glove", "hand_tracking"])
def test_a_clean_operator_reproduces_the_expert_commands(plan, tracker):
    """Tolerance (that of tests/teleop/test_replay_pipeline.py): the palm within 1 cm on average and 4 cm at worst
    of the expert's, arm joints within 0.05 rad on average, hands within 0.03. What remains is the eq. (22) filter
    (run at 30 Hz with the time constant it has at 90 Hz) and its rate limits on the expert's fastest moves.
    Measured: right palm 2.4 mm mean, 2.3 cm max, joints 0.015 rad; the still left arm and both hands exact."""
    rec = recording(plan, clean(tracker))
    _, got = retarget_timeline(rec)
    ref = plan[0]
    n = min(len(got), len(ref))
    ik = Retargeter().ik
    traj = ExpertTrajectory.from_actions(ref)
    for side, arm, hand in SIDES:
        palm = np.array([ik.fk(side, q).translation for q in got[:n, arm]])
        err = np.linalg.norm(palm - traj.positions[side][:n], axis=1)
        assert err.mean() < 0.01 and err.max() < 0.04, (side, err.mean(), err.max())
        assert np.abs(got[:n, arm] - ref[:n, arm]).mean() < 0.05, side
        assert np.abs(got[:n, hand] - ref[:n, hand]).max() < 0.03, side


def test_a_human_has_its_own_actions(plan):
    """Style (pace, pauses, deviations) and tracker noise: other durations and actions, still within limits."""
    rec = recording(plan, HAND_TRACKING, style=HumanStyle(), seed=4, source="HT")
    _, got = retarget_timeline(rec)
    ref = plan[0]
    assert abs(len(got) - len(ref)) > 5 or np.abs(got[: len(ref)] - ref[: len(got)]).mean() > 0.01
    assert np.all(np.isfinite(got)) and al.within_limits(got)
    assert np.abs(np.diff(got[:, al.RIGHT_ARM], axis=0)).mean() > 0  # noise moves the commands


def test_filter_at_keeps_the_time_constant():
    f = filter_at(1 / 30)
    assert f.dt == pytest.approx(1 / 30) and 1 - f.alpha_x == pytest.approx((1 - 0.35) ** 3)


def test_episodes_keep_the_raw_signals(plan, tmp_path):
    rec = recording(plan, CONTROLLER_GLOVE, seed=2)
    seg = whole_segment(rec)
    store = EpisodeStore(tmp_path)
    [path] = write_episodes(store, rec, [seg], retarget_timeline(rec), seed=2)
    ep = store.load(0)
    assert ep.source == "G" and ep.meta["segments_total"] == 1 and len(ep) == len(seg.t)
    assert np.array_equal(ep.q[1:], ep.action[:-1]) and ep.meta["q_source"] == "previous_action"
    sig = load_signals(path)
    assert sig.num_rows == len(ep)
    np.testing.assert_allclose(np.stack(sig.column("right_wrist_pos").to_numpy(zero_copy_only=False)),
                               rec.wrist_pos["right"][seg.pose_idx])
    np.testing.assert_allclose(sig.column("pose_t").to_numpy(), rec.pose_t[seg.pose_idx])
    assert np.stack(sig.column("left_fingers").to_numpy(zero_copy_only=False)).shape == (len(ep), 6)

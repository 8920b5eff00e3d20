"""The synthetic operator: an expert episode (robot_sim's scripted expert, source "R") replayed as an XR
controller and a glove would send it. Deterministic for a seed; its noise, latency, drops, reordering, tracking
loss and device clock follow its config; the wrist, the pivot and the finger signals invert what the retargeting
library computes; as an InputSource it delivers by arrival time on the receiver's clock."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from services.robot_sim.config import SIM_CONFIGS
from services.robot_sim.expert import run_expert_episode
from services.teleop.calibration import calibrate_pivot, corrected_wrist
from services.teleop.expert_replay import ExpertTrajectory, OperatorGeometry, hand_signals
from services.teleop.hand import HandCalibration, hand_retarget
from services.teleop.synthetic import (
    SYNTHETIC_CONFIGS, SyntheticConfig, SyntheticOperator, get_synthetic_config, loss_intervals, synthesize,
)
from shared import action_layout as al
from shared.episodes import EpisodeStore
from tests.teleop.helpers import T0, ManualClock

STILL = np.array([0.0, 1.2, -1.0, 0.0, 0.6, 0.0])


@pytest.fixture(scope="module")
def expert(tmp_path_factory):
    store = EpisodeStore(tmp_path_factory.mktemp("expert"))
    result = run_expert_episode(SIM_CONFIGS["pick_place_fast"], 0, store=store, stop_on_success=True)
    assert result["success"]
    return store.load(0)


def still_trajectory(seconds: float) -> ExpertTrajectory:
    a = np.tile(al.REST, (int(seconds / al.CONTROL_DT) + 1, 1))
    a[:, al.LEFT_ARM] = a[:, al.RIGHT_ARM] = STILL
    a[:, al.LEFT_HAND] = a[:, al.RIGHT_HAND] = 0.4
    return ExpertTrajectory.from_actions(a)


def fields(e):
    p = e.packet
    return (p.seq, p.device_ns, p.arrival_ns, e.dropped, e.reordered,
            *(np.concatenate([s.position, s.quat_wxyz, s.fingers, [s.tracked]]).tobytes() for s in (p.left, p.right)))


def test_the_same_seed_gives_the_same_stream_and_each_effect_draws_on_its_own():
    traj = still_trajectory(3.0)
    cfg = get_synthetic_config("harsh")
    a, b = synthesize(traj, cfg, 7, start_ns=T0), synthesize(traj, cfg, 7, start_ns=T0)
    assert [fields(e) for e in a] == [fields(e) for e in b]
    assert [fields(e) for e in a] != [fields(e) for e in synthesize(traj, cfg, 8, start_ns=T0)]
    more_drops = synthesize(traj, dataclasses.replace(cfg, drop_prob=0.3), 7, start_ns=T0)  # only drops change
    assert [fields(e)[5:] for e in a] == [fields(e)[5:] for e in more_drops]
    assert sum(e.dropped for e in more_drops) > sum(e.dropped for e in a)


def test_noise_latency_drops_reordering_and_the_device_clock_match_the_config():
    cfg = SyntheticConfig(position_noise_m=2e-3, rotation_noise_rad=0.01, finger_noise=0.03, latency_s=0.02,
                          jitter_s=0.004, reorder_prob=0.05, drop_prob=0.1, clock_offset_s=3.0)
    ems = synthesize(still_trajectory(40.0), cfg, 3, start_ns=T0)
    n = len(ems)
    assert n == 3601
    dp = np.array([e.packet.side(s).position - e.clean[s][0] for e in ems for s in al.SIDES])
    dr = np.array([pin.log3(e.clean[s][1].T @ e.packet.side(s).rotation) for e in ems for s in al.SIDES])
    df = np.array([e.packet.side(s).fingers - e.clean[s][2] for e in ems for s in al.SIDES])
    np.testing.assert_allclose(dp.std(axis=0), 2e-3, rtol=0.05)
    np.testing.assert_allclose(dr.std(axis=0), 0.01, rtol=0.05)
    np.testing.assert_allclose(df.std(axis=0), 0.03, rtol=0.05)
    assert np.abs(dp.mean(axis=0)).max() < 4 * 2e-3 / np.sqrt(len(dp))
    sent_s = np.array([(e.packet.device_ns - T0) * 1e-9 - 3.0 for e in ems])  # the device clock, 3 s ahead
    np.testing.assert_allclose(sent_s, np.arange(n) / 90.0, atol=1e-9)
    latency = np.array([(e.packet.arrival_ns - T0) * 1e-9 - t for e, t in zip(ems, sent_s) if not e.reordered])
    assert latency.min() >= 0.02 - 1e-9
    assert latency.mean() == pytest.approx(0.024, abs=4 * 0.004 / np.sqrt(len(latency)))
    assert latency.std() == pytest.approx(0.004, rel=0.06)
    for name, p in (("dropped", 0.1), ("reordered", 0.05)):
        frac = np.mean([getattr(e, name) for e in ems])
        assert abs(frac - p) < 4 * np.sqrt(p * (1 - p) / n), name


def test_tracking_loss_events_follow_the_rate_and_a_lost_side_is_sent_untracked_at_its_last_pose():
    spans = loss_intervals(2e4, 0.5, 0.2, np.random.default_rng(1))
    assert len(spans) == pytest.approx(2e4 * 0.5 / (1 + 0.5 * 0.2), rel=0.05)  # starts while tracked, at 0.5 Hz
    assert np.mean([b - a for a, b in spans]) == pytest.approx(0.2, rel=0.05)
    ems = synthesize(still_trajectory(20.0), SyntheticConfig(position_noise_m=1e-3, loss_rate_hz=0.5), 2)
    tracked = np.array([e.packet.right.tracked for e in ems])
    assert 0.02 < 1 - tracked.mean() < 0.25
    for prev, e in zip(ems, ems[1:]):
        if not e.packet.right.tracked:
            np.testing.assert_array_equal(e.packet.right.position, prev.packet.right.position)


def test_the_wrist_fingers_and_pivot_invert_the_retargeting_library(expert):
    traj = ExpertTrajectory.from_episode(expert)
    geo = OperatorGeometry(tracking_yaw=0.7)
    cfg = SyntheticConfig(geometry=geo)
    ems = synthesize(traj, cfg, 0)
    for e in ems[::3][:len(expert)]:  # the samples at the control steps (90 Hz vs 30 Hz)
        k = e.packet.seq // 3
        for side in al.SIDES:
            x_c, q_c, b = e.clean[side]
            palm = traj.positions[side][k]
            wrist = corrected_wrist(x_c, q_c, geo.pivot)  # paper eq. (21): back to the wrist centre
            np.testing.assert_allclose(geo.robot_frame @ (wrist - geo.tracking_offset), palm, atol=1e-9)
            np.testing.assert_allclose(hand_retarget(b, cfg.calibration), traj.hands[side][k], atol=1e-9)
    sweep = synthesize(traj.wrist_sweep(), get_synthetic_config("realistic"), 1)
    cal = calibrate_pivot([e.packet.left.position for e in sweep], [e.packet.left.rotation for e in sweep])
    np.testing.assert_allclose(cal.rho, geo.pivot, atol=2e-3)  # 1 mm tracker noise


def test_hand_signals_invert_hand_retargeting_for_a_glove_and_for_a_controller():
    m = np.array([0.2, 0.7, 0.7, 0.2, 0.2, 0.2])  # what a controller can express: two groups
    for cal in (HandCalibration.glove(), HandCalibration.controller(),
                HandCalibration.from_samples([0.1] * 6, [0.9, 0.8, 0.7, 0.9, 0.9, 0.6], [(c,) for c in range(6)])):
        np.testing.assert_allclose(hand_retarget(hand_signals(m, cal), cal), m, atol=1e-12)
    np.testing.assert_allclose(hand_signals(m, HandCalibration.controller()), [0.7, 0.2])


def test_as_an_input_source_it_delivers_by_arrival_time_on_the_receiver_clock():
    clock = ManualClock()
    op = SyntheticOperator(still_trajectory(2.0), "realistic", seed=5, clock=clock, sleep=clock.sleep)
    assert op.poll() == [] and op.start_ns == clock()
    first = op.poll(timeout=1.0)  # sleeps (the manual clock advances) until the first arrival
    assert len(first) == 1 and first[0].arrival_ns == clock() and first[0].seq == 0
    clock.advance(3000)
    rest = op.poll()
    arrivals = [p.arrival_ns for p in rest]
    assert arrivals == sorted(arrivals) and op.done and op.poll() == []
    s = op.stats()
    assert s["delivered"] + s["dropped"] == s["scheduled"] == 181
    seqs = [p.seq for p in first + rest]
    assert len(set(seqs)) == len(seqs) and (s["reordered"] == 0 or seqs != sorted(seqs))
    assert {p.stream for p in rest} == {"synthetic-5"} and {p.transport for p in rest} == {"synthetic"}


def test_configs_are_named_and_validated():
    assert set(SYNTHETIC_CONFIGS) == {"clean", "realistic", "harsh"}
    with pytest.raises(KeyError, match="valid: clean, realistic, harsh"):
        get_synthetic_config("noisy")
    with pytest.raises(ValueError, match=r"drop_prob: must be in \[0, 1\)"):
        SyntheticConfig(drop_prob=1.0)
    with pytest.raises(ValueError, match="jitter_s: must be finite and >= 0"):
        SyntheticConfig(jitter_s=-0.1)
    with pytest.raises(ValueError, match="hand: expected 'glove' or 'controller'"):
        SyntheticConfig(hand="mitten")


def test_only_robot_episodes_are_replayed(tmp_path):
    store = EpisodeStore(tmp_path)
    with store.begin_episode(source="G") as w:
        for _ in range(2):
            w.add_step(q=al.REST, action=al.REST)
    with pytest.raises(ValueError, match="episode.source: expected a robot"):
        ExpertTrajectory.from_episode(store.load(0))

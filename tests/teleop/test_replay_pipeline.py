"""The synthetic operator through input hygiene and the retargeter, as the teleop loop will run them: the clean
operator's signals of an expert episode reproduce the expert's commands within a stated tolerance; with a
realistic operator every reordered packet is rejected, counted, never executed, and every lost seq is counted."""

from __future__ import annotations

import numpy as np
import pytest

from services.robot_sim.config import SIM_CONFIGS
from services.robot_sim.expert import run_expert_episode
from services.teleop.expert_replay import ExpertTrajectory
from services.teleop.hygiene import InputHygiene
from services.teleop.retarget import RetargetConfig, Retargeter
from services.teleop.synthetic import SyntheticOperator, get_synthetic_config
from shared import action_layout as al
from shared.episodes import EpisodeStore
from tests.teleop.helpers import ManualClock

TICK_MS = 1000.0 / 90.0


@pytest.fixture(scope="module")
def expert(tmp_path_factory):
    store = EpisodeStore(tmp_path_factory.mktemp("expert"))
    assert run_expert_episode(SIM_CONFIGS["pick_place_fast"], 1, store=store, stop_on_success=True)["success"]
    return store.load(0)


def run_loop(expert, config_name: str, seed: int = 0):
    """Poll -> hygiene -> retarget every 1/90 s on a manual clock; returns (times, actions, states, hygiene)."""
    traj = ExpertTrajectory.from_episode(expert)
    cfg = get_synthetic_config(config_name)
    clock = ManualClock()
    op = SyntheticOperator(traj, cfg, seed, clock=clock, sleep=clock.sleep)
    hygiene = InputHygiene(clock=clock)
    r = Retargeter(RetargetConfig(frame=cfg.geometry.robot_frame, hands={s: cfg.calibration for s in al.SIDES}),
                   pivots={s: np.asarray(cfg.geometry.pivot) for s in al.SIDES})
    times, actions, states, action = [], [], [], None
    while not op.done:
        d = hygiene.step(op.poll())
        states.append(d.state)
        if d.inputs is not None:
            action = (r.start(expert.action[0], d.inputs) if action is None else r.step(d.inputs)).action
        if action is not None:
            times.append((clock() - op.start_ns) * 1e-9)
            actions.append(action)
        clock.advance(TICK_MS)
    return np.array(times), np.array(actions), states, hygiene, op


def test_the_clean_operator_reproduces_the_expert_commands(expert):
    """Tolerance: the palm within 1 cm on average and 4 cm at worst of the expert's palm at the same time, the
    arm joints within 0.05 rad on average, the hands within 0.07. What remains is the paper eq. (22) filter's lag
    (~2 samples at 90 Hz) and its 0.8 m/s / 3 rad/s limits where the expert moves faster (its free-space moves
    turn joint 6 at up to 3.3 rad/s); on the hands the low-pass's lag at the expert's 2 /s, by hand
    (1 - 0.35) / 0.35 samples x 11.1 ms x 2 /s = 0.041, plus one bridged tick (0.022). Measured: right palm 5.6 mm
    mean, 2.6 cm max; joints 0.026 rad mean; hands 0.062 max (0.025 without the hand low-pass; the left arm stays
    still: exact)."""
    times, actions, states, hygiene, _ = run_loop(expert, "clean")
    # bridging: a tick that falls just before its packet (the 90 Hz tick and the 90 Hz input beat) holds one tick
    assert set(states) <= {"waiting", "live", "bridging"} and hygiene.stats()["accepted"] == hygiene.stats()["offered"]
    traj = ExpertTrajectory.from_episode(expert)
    steps = times / al.CONTROL_DT
    inside = steps <= len(expert) - 1
    ref = np.array([np.interp(steps[inside], np.arange(len(expert)), expert.action[:, j]) for j in range(24)]).T
    got = actions[inside]
    r = Retargeter()
    for side, arm, hand in (("left", al.LEFT_ARM, al.LEFT_HAND), ("right", al.RIGHT_ARM, al.RIGHT_HAND)):
        palm = np.array([r.ik.fk(side, q).translation for q in got[:, arm]])
        want = np.array([traj.at(side, t)[0] for t in times[inside]])
        err = np.linalg.norm(palm - want, axis=1)
        assert err.mean() < 0.01 and err.max() < 0.04, (side, err.mean(), err.max())
        assert np.abs(got[:, arm] - ref[:, arm]).mean() < 0.05, side
        assert np.abs(got[:, hand] - ref[:, hand]).max() < 0.07, side  # filter lag 0.041 + a held tick 0.022


def test_a_realistic_operator_reordered_packets_are_rejected_and_every_lost_seq_is_counted(expert):
    times, actions, states, hygiene, op = run_loop(expert, "realistic", seed=3)
    s = hygiene.stats()
    delivered = sorted((e.packet for e in op.emissions if not e.dropped), key=lambda p: p.arrival_ns)
    newest, late = -1, 0  # by hand: a packet arriving after a higher seq is out of order
    for p in delivered:
        late += p.seq < newest
        newest = max(newest, p.seq)
    assert late > 0 and s["out_of_order"] == late and s["duplicate"] == 0
    assert s["accepted"] + s["out_of_order"] == len(delivered) == s["offered"]
    dropped_inside = sum(e.dropped for e in op.emissions if e.packet.seq < newest)
    assert s["missing"] == dropped_inside + late  # seqs never seen in order: dropped, or arrived late
    assert np.all(np.isfinite(actions)) and al.within_limits(actions)
    assert "live" in states and s["releases"] == 0

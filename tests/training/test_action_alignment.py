"""What kept the human sources' action distributions away from the robot's (docs/action_alignment_study.md): the
rest posture is a singular configuration of the Piper arm (joint 5 at 0 puts joints 4 and 6 on one axis; the
weighted palm Jacobian's smallest singular value is 0.0013 there, 0.05-0.1 over the table), so exact IK turns a
person's 0.05 rad wrist wobble, or a tracker's 0.02 rad noise, into joint-4/joint-6 swings of half a radian and
more, and a random walk that nothing brings back. The conversion of human demonstrations now prefers the anchor's
posture there (``DEMO_POSTURE``); away from singular configurations it is the exact IK, bit for bit."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from services.robot_sim.avatar import HumanScene
from services.robot_sim.tasks import make_task
from services.teleop.expert_replay import ExpertTrajectory
from services.teleop.ik import DEMO_POSTURE, DualArmIK, IKConfig, min_singular_value
from shared import action_layout as al
from training.data.generate.convert import retarget_timeline, retargeter_for
from training.data.generate.ht import expert_plan, tracker_for
from training.data.generate.human import Rig, record
from training.data.generate.style import HumanStyle, StyleDraw, deviation_scale, styled
from training.metrics.alignment_study import CLEAN, EXACT, clean_replay

L = al.LEFT_ARM
WRIST = [0, 3, 4, 5]  # joints 1, 4, 5, 6: the ones that swing near the rest posture
OVER_TABLE = np.array([0.0, 1.2, -1.0, 0.0, 0.6, 0.0])


def left_ik(posture: dict) -> DualArmIK:
    ik = DualArmIK(IKConfig(dt=1 / 30, **posture))
    ik.reset(al.REST)
    return ik


def drive_left(ik: DualArmIK, targets) -> np.ndarray:
    """Left-arm commands for a sequence of left palm targets (the right arm held on its rest pose)."""
    q, out, right = al.REST.copy(), [], ik.fk("right", al.REST[al.RIGHT_ARM])
    for t in targets:
        res = ik.solve({"left": t, "right": right}, q)
        assert not res.arms["left"].held, res.arms["left"].reason
        q = res.write_into(q.copy())
        out.append(q[L].copy())
    return np.array(out)


def test_the_rest_posture_is_singular_and_the_table_is_not():
    kin = DualArmIK().kin["left"]
    assert min_singular_value(kin, al.REST[L], 0.3) < 0.002 < DEMO_POSTURE["posture_sv"]
    assert min_singular_value(kin, OVER_TABLE, 0.3) > DEMO_POSTURE["posture_sv"]


@pytest.mark.parametrize("posture, swing", [(EXACT, (0.3, np.inf)), (DEMO_POSTURE, (0.0, 0.1))],
                         ids=["exact_swings", "posture_stays"])
def test_a_small_wrist_circle_at_rest(posture, swing):
    """The palm at its rest pose turned by 0.05 rad about an axis circling in the palm's y-z plane (one turn per
    2.5 s, 5 s): exact IK follows the circle's direction with joints 4 and 6 (> 0.3 rad); the posture-preferring
    IK keeps every joint within 0.1 rad of rest. Both reach the palm within 0.01 rad."""
    ik = left_ik(posture)
    x0 = ik.fk("left", al.REST[L])
    turns = [0.05 * min(1.0, k / 15) * np.array([0.0, np.cos(2 * np.pi * k / 75), np.sin(2 * np.pi * k / 75)])
             for k in range(150)]
    targets = [pin.SE3(x0.rotation @ pin.exp3(w), x0.translation) for w in turns]
    q = drive_left(ik, targets)
    dev = np.abs(q - al.REST[L]).max(axis=0)
    assert swing[0] < max(dev[3], dev[5]) < swing[1], dev
    if posture is DEMO_POSTURE:
        assert dev.max() < 0.1, dev
    for qk, t in zip(q, targets):
        assert np.linalg.norm(pin.log3(ik.fk("left", qk).rotation.T @ t.rotation)) < 0.01


def test_tracker_noise_at_rest_no_longer_random_walks_the_wrist():
    """10 s at rest with hand-tracking noise (3 mm, 0.02 rad per sample, seeded): exact IK lets joints 4/6 wander
    (sd > 0.2 rad); the posture-preferring IK keeps joints 1, 4, 5, 6 within sd 0.05 rad."""
    rng = np.random.default_rng(0)
    x0 = DualArmIK().fk("left", al.REST[L])
    targets = [pin.SE3(x0.rotation @ pin.exp3(rng.normal(0, 0.02, 3)), x0.translation + rng.normal(0, 0.003, 3))
               for _ in range(300)]
    exact, posture = drive_left(left_ik(EXACT), targets), drive_left(left_ik(DEMO_POSTURE), targets)
    assert exact[:, [3, 5]].std(axis=0).min() > 0.2
    assert posture[:, WRIST].std(axis=0).max() < 0.05


def test_away_from_singular_configurations_nothing_changes():
    """Over the table (smallest singular value above posture_sv) both IKs send the same commands, bit for bit."""
    rng = np.random.default_rng(3)
    x0 = DualArmIK().fk("left", OVER_TABLE)
    targets = [pin.SE3(x0.rotation @ pin.exp3(rng.normal(0, 0.03, 3)), x0.translation + rng.normal(0, 0.004, 3))
               for _ in range(30)]
    runs = []
    for posture in (EXACT, DEMO_POSTURE):
        ik, q = left_ik(posture), al.REST.copy()
        q[L] = OVER_TABLE
        out = []
        for t in targets:
            q = ik.solve({"left": t, "right": ik.fk("right", al.REST[al.RIGHT_ARM])}, q).write_into(q.copy())
            out.append(q.copy())
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1])


def test_a_person_holding_still_at_rest_converts_to_a_still_robot():
    """The whole conversion path (hand tracking with its noise and dropouts in a rotated tracking frame, filter,
    RelPose, IK): 8 s of a hand held still at rest. Exact IK swings joints 4/6 by more than 0.5 rad (measured
    1.1-1.5 rad over seeds 5-7); the demo conversion keeps joints 1, 4, 6 within 0.1 rad of rest (measured <= 0.09)
    and joint 5, which takes the tracked tilt, within 0.2 (<= 0.14)."""
    traj = ExpertTrajectory.from_actions(np.repeat(al.REST[None], 240, axis=0))
    with HumanScene(make_task("open_box"), seed=0, renderer=False) as scene:
        rec = record(scene, styled(traj, StyleDraw.sample(CLEAN, traj.duration, 5), CLEAN),
                     Rig("ego", tracker_for("HT", 5)), source="HT", instruction="", seed=5, render=False,
                     meta={"task": "open_box"})
    assert retargeter_for(rec).ik.config.posture_weight == DEMO_POSTURE["posture_weight"]
    _, demo = retarget_timeline(rec)
    _, exact = retarget_timeline(rec, retargeter=retargeter_for(rec, posture=EXACT))
    dev = {k: np.abs(a[:, L] - al.REST[L]).max(axis=0) for k, a in (("demo", demo), ("exact", exact))}
    assert dev["exact"][3] > 0.5 and dev["exact"][5] > 0.5, dev
    assert dev["demo"][[0, 3, 5]].max() < 0.1 and dev["demo"][4] < 0.2, dev


def test_the_converted_expert_plan_reproduces_the_expert_on_its_branch():
    """The open_box expert's own plan performed cleanly (no style, no noise) and converted: both arms within 0.05 rad
    per joint on average of the expert's commands, the left arm's joint-4/joint-6 split included (the expert's home
    move ends at the start joints, where the conversion rests; it used to end at another IK branch of the rest palm
    pose, (-0.25, +0.25)); the palm within 1 cm."""
    actions, info = expert_plan("open_box", 0)
    got = clean_replay("open_box", actions, info["scene_seed"])["no style, posture IK"][0]
    n = min(len(got), len(actions))
    err = np.abs(got[:n] - actions[:n])
    assert err[:, al.RIGHT_ARM].mean(axis=0).max() < 0.05, err[:, al.RIGHT_ARM].mean(axis=0)
    assert err[:, L].mean(axis=0).max() < 0.05, err[:, L].mean(axis=0)
    ik = DualArmIK()
    palm = [np.linalg.norm(ik.fk("left", a).translation - ik.fk("left", b).translation)
            for a, b in zip(got[:n, L], actions[:n, L])]
    assert np.mean(palm) < 0.01


def test_a_still_hand_keeps_a_fraction_of_the_style_deviation():
    """deviation_scale: 0.3 (still_deviation) on a still hand, 1 from 0.05 m/s on, a 0.5 s smooth ramp between;
    a person performing a plan that only rests deviates from it by at most 0.3 x 8 mm x sqrt(3) x 2 (each axis's
    wave is a difference of two sines), a moving one by up to the full 8 mm per axis."""
    style = HumanStyle()
    path = np.zeros((90, 3))
    path[30:60, 0] = np.linspace(0.0, 0.3, 30)  # 0.3 m in 1 s: 0.3 m/s
    path[60:, 0] = 0.3
    scale = deviation_scale(path, 1 / 30, style)
    assert np.allclose(scale[:20], 0.3) and np.allclose(scale[38:52], 1.0) and np.allclose(scale[70:], 0.3)
    assert np.all(np.abs(np.diff(scale)) <= 0.7 / 15 + 1e-9)  # at most (1 - 0.3) / 15 samples per sample
    still = ExpertTrajectory.from_actions(np.repeat(al.REST[None], 300, axis=0))
    moved = styled(still, StyleDraw.sample(style, still.duration, 3), style)
    dev = np.linalg.norm(moved.positions["left"] - still.positions["left"][0], axis=1)
    assert dev.max() <= 0.3 * style.offset_m * np.sqrt(3) * 2 + 1e-9
    full = styled(still, StyleDraw.sample(style, still.duration, 3), HumanStyle(still_deviation=1.0))
    assert np.linalg.norm(full.positions["left"] - still.positions["left"][0], axis=1).max() > dev.max() * 2

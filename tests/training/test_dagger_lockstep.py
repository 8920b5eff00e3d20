"""DAgger in one process: a policy that holds still drives pick_place through the robot runtime; the detector
fires, the synthetic operator takes over through the teleop session (preview -> request -> engaged, anchored at
the robot's command), recovers to success and releases; the stored episode is intervention-tagged exactly on the
engaged ticks and no command jumps above the safety rate limit at the takeover. Plus the recovery strategies, the
store surviving a killed collector, and a rerun skipping done seeds."""

from __future__ import annotations

import json
import signal

import numpy as np
import pytest

from services.robot_sim.config import SimConfig
from services.robot_sim.expert import Expert
from services.robot_sim.mujoco_robot import MujocoRobot
from services.teleop.recorder import load_signals
from shared import action_layout as al
from shared.episodes import EpisodeStore
from shared.messages import Observation
from tests.conftest import eventually, spawn, stop, wait_line
from tests.training.eval_rig import CAMERA_HW, one_thread, tiny_checkpoint  # noqa: F401 (fixture)
from training.dagger.config import DaggerConfig
from training.dagger.lockstep import LockstepEpisode, collect_dagger, record
from training.dagger.policies import as_chunk_fn, hold_policy
from training.dagger.recovery import plan_recovery
from training.dagger.scene import capture, object_held

RATE_LIMIT = al.MAX_RATE * al.CONTROL_DT
SIM = SimConfig(task="pick_place", render=False)


@pytest.fixture(scope="module")
def episode():
    with MujocoRobot(SIM) as robot, MujocoRobot(SIM) as shadow:
        ep = LockstepEpisode(as_chunk_fn(hold_policy)[0], "pick_place", 1, DaggerConfig(), robot, shadow)
        steps, result = ep.run()
        yield ep, steps, result


def test_the_detector_fires_the_takeover_engages_through_the_preview_and_the_expert_recovers(episode):
    ep, steps, r = episode
    assert r["detector_reason"] == "stalled" and r["plan_ok"] and r["success"] and r["score"] == 10
    c = ep.runtime.counters
    # the operator's preview reached the robot before the request (stored, not executed), the mux judged the
    # request against it and engaged once; the operator released (not the watchdog, not a reset)
    assert c["teleop_ignored"] >= 1 and c["takeover_engaged"] == 1 and c["takeover_rejected"] == 0
    assert c["takeover_released"] == 1 and r["end"] == "released"
    assert [e.kind for e in ep.sink.events] == ["engaged"]
    assert r["requests"] == 1 and r["engagements"] == 1
    assert r["detector_step"] < r["takeover_step"] < r["detector_step"] + 15  # the takeover follows the detection
    assert ep.runtime.mode == "policy"  # handed back


def test_intervention_is_true_exactly_on_the_ticks_the_robot_ran_in_teleop(episode):
    _, steps, r = episode
    flags = np.array([s.intervention for s in steps])
    modes = np.array([b.obs.mode == "teleop" for b in steps[1:]])  # obs after tick t carries tick t's mode
    assert np.array_equal(flags[:-1], modes)
    k = r["takeover_step"]
    assert not flags[:k].any() and flags[k:k + r["intervention_steps"]].all()
    assert flags.sum() == r["intervention_steps"] > 100


def test_no_command_jump_above_the_rate_limit_and_the_safety_layer_never_acted(episode):
    ep, steps, r = episode
    acts = np.array([s.action for s in steps])
    k = r["takeover_step"]
    around = np.abs(np.diff(acts[k - 5:k + 30], axis=0))
    assert np.all(around <= RATE_LIMIT + 1e-6), (around / RATE_LIMIT).max()
    assert np.array_equal(acts[k], acts[k - 1])  # the first engaged tick executes the robot's command exactly
    assert ep.runtime.safety.counters["rate_limited"] == 0 and r["takeover_step_ratio"] <= 1.0


def test_the_recorded_episode_keeps_the_flags_the_meta_and_the_operator_signals(episode, tmp_path):
    ep, steps, r = episode
    store = EpisodeStore(tmp_path / "dagger")
    index = record(store, steps, {**r}, DaggerConfig(), "hold_policy")
    e = store.load(index)
    assert np.array_equal(e.intervention, [s.intervention for s in steps])
    assert np.allclose(e.action, [s.action for s in steps], atol=1e-6)
    m = e.meta
    assert (m["source"], m["generator"], m["task"], m["seed"], m["detector_reason"]) == ("R", "dagger", "pick_place",
                                                                                         1, "stalled")
    assert m["takeover_step"] == r["takeover_step"] and m["recovered"] is True and m["success"] is True
    assert m["intervention_steps"] == r["intervention_steps"]
    sig = load_signals(e)
    assert sig.has_packet[e.intervention].mean() > 0.9 and not sig.has_packet[~e.intervention].any()


def test_collect_keeps_successful_recoveries_and_a_rerun_skips_done_seeds(tmp_path):
    store = EpisodeStore(tmp_path / "dagger")
    first = collect_dagger(hold_policy, "pick_place", [2], store)
    assert (first["episodes_run"], first["recoveries_succeeded"], first["episodes_kept"]) == (1, 1, 1)
    assert first["detector_fires"] == {"stalled": 1} and first["intervention_steps"] > 100
    again = collect_dagger(hold_policy, "pick_place", [2], store)
    assert again["episodes_run"] == 0 and again["skipped_seeds"] == [2] and len(store) == 1


def test_an_object_already_held_is_carried_to_the_goal_instead_of_dropped():
    with MujocoRobot(SIM.with_(seed=1)) as robot, MujocoRobot(SIM) as shadow:
        robot.reset("pick_place", 1)
        expert = Expert(robot)
        for _ in range(110):  # closed on the block, not lifted yet
            robot.send_joint_target(expert.act())
        assert object_held(robot) and robot.task_status()["score"] == 0
        plan = plan_recovery(shadow, capture(robot), 600)
        assert plan.ok and plan.strategy == "carry" and plan.tried == ("direct", "carry"), plan.detail


def test_the_store_survives_a_killed_collector_and_the_rerun_finishes_the_rest(tmp_path):
    out = tmp_path / "dagger"
    args = ("--policy", "hold", "--task", "pick_place", "--episodes", "3", "--seed-base", "10", "--out", str(out))
    proc = spawn("training.dagger", *args, env={"MUJOCO_GL": "egl"})
    try:
        eventually(lambda: (out / "episodes").is_dir() and len(EpisodeStore(out)) >= 1, 120.0, "a first episode")
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        stop(proc)
    store = EpisodeStore(out)
    done = {store.load(i).meta["seed"] for i in store.episode_indices()}
    assert done and all(len(store.load(i)) > 100 for i in store.episode_indices())
    rerun = spawn("training.dagger", *args, env={"MUJOCO_GL": "egl"})
    try:
        summary = json.loads(wait_line(rerun, "episodes_run", timeout=120))
        assert rerun.wait(30) == 0
    finally:
        stop(rerun)
    assert set(summary["skipped_seeds"]) >= done and summary["episodes_run"] == 3 - len(summary["skipped_seeds"])
    assert sorted(store.load(i).meta["seed"] for i in store.episode_indices()) == [10, 11, 12]


def test_bad_collector_input_names_the_field(tmp_path):
    with pytest.raises(ValueError, match="chunk_every"):
        DaggerConfig(chunk_every=0)
    with pytest.raises(ValueError, match="strategies"):
        DaggerConfig(strategies=("pray",))
    with pytest.raises(TypeError, match="policy"):
        as_chunk_fn(42)
    infer, _ = as_chunk_fn(lambda obs: np.zeros((5, 3)))
    obs = Observation.create(robot_id="r0", q=np.zeros(24), dq=np.zeros(24), last_command=np.zeros(24))
    with pytest.raises(ValueError, match=r"policy: expected finite \(T, 24\)"):
        infer(obs)
    with pytest.raises(KeyError, match="valid: open_box, pick_place"):
        collect_dagger(hold_policy, "stack_cups", [1], EpisodeStore(tmp_path / "s"))


def test_cameras_render_at_the_checkpoints_resolution(tmp_path, one_thread):  # noqa: F811 (fixture)
    """A checkpoint is only served observations at its camera_hw; collecting with one must render at it (the
    default image size, 240 x 320, made the policy reject every observation)."""
    ckpt = tiny_checkpoint(tmp_path / "tiny.safetensors")
    assert DaggerConfig().image_hw_for(ckpt) == CAMERA_HW == DaggerConfig().image_hw_for(str(ckpt))
    assert DaggerConfig(image_hw=(60, 80)).image_hw_for(ckpt) == (60, 80)
    assert DaggerConfig().image_hw_for(hold_policy) == (240, 320)
    with pytest.raises(ValueError, match="not a readable safetensors"):
        DaggerConfig().image_hw_for(tmp_path / "missing.safetensors")
    store = EpisodeStore(tmp_path / "dagger")
    summary = collect_dagger(ckpt, "pick_place", [3], store, DaggerConfig(render=True, keep_failed=True))
    assert summary["episodes_run"] == 1
    (index,) = store.episode_indices()  # the untrained policy stalls; the kept (recovered or not) takeover episode
    assert store.load(index).frames("top")[0].shape == (*CAMERA_HW, 3)


def test_a_recovery_after_the_lid_is_open_moves_the_right_arm_at_once():
    """The open_box expert planned from an open lid does not redo the lid sequence (6.5 s in which the right arm
    waited: in the recoveries those still ticks were the take-out's labels)."""
    sim = SimConfig(task="open_box", render=False, seed=3)
    with MujocoRobot(sim) as robot, MujocoRobot(sim) as shadow:
        robot.reset("open_box", 3)
        expert = Expert(robot)
        for _ in range(900):
            robot.send_joint_target(expert.act())
            if robot.task_status()["subtasks"]["open_lid"]:
                break
        assert robot.task_status()["subtasks"]["open_lid"] and not robot.task_status()["subtasks"]["take_out"]
        plan = plan_recovery(shadow, capture(robot), 900)
        assert plan.ok and plan.strategy == "direct", plan.detail
        right = plan.actions[:, al.RIGHT_ARM]
        first_move = int(np.argmax(np.abs(np.diff(right, axis=0)).sum(1) > 1e-3))
        assert 0 < first_move < 45, first_move  # within 1.5 s (it was about 190 ticks)

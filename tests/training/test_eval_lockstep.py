"""The lock-step evaluator: the scripted expert (as a chunking policy through the robot_sim runtime) solves a seed;
an untrained test-tiny checkpoint runs a short episode with a well-formed, reproducible result; latency and cadence
behave as documented; bad arguments name the field."""

from __future__ import annotations

import numpy as np
import pytest

from shared import action_layout as al
from shared.messages import Observation
from training.eval import EXPERT, BatchPolicy, LockstepEvaluator, LockstepOptions, evaluate_lockstep
from training.eval.report import markdown
from tests.training.eval_rig import CAMERA_HW, one_thread, tiny_checkpoint  # noqa: F401 (fixture)

pytest.importorskip("mujoco")
KEYS = {"seed", "score", "success", "steps", "subtasks", "wall_s", "diagnostics"}


def test_the_expert_solves_a_seed_through_the_runtime():
    report = evaluate_lockstep(EXPERT, "pick_place", [100000])
    ep = report["episodes"][0]
    assert report["evaluator"] == "lockstep" and report["policy_id"] == "scripted_expert"
    assert ep["success"] and ep["score"] == 10 and ep["steps"] < 330  # ends on success, before the budget
    assert report["mean_score"] == 10.0 and report["success_rate"] == 1.0
    d = ep["diagnostics"]  # the end state: the block on the pad (within PLACE_TOL_M), resting, let go
    assert d["block_to_pad_m"] < 0.045 and d["block_height_m"] < 0.01 and d["block_touched"] is False
    assert "block_to_pad_m=" in markdown(report) and "block_touched=no" in markdown(report)
    done = ep["done_step"]  # when each subtask latched: in order, the last one at the episode's end
    assert list(done) == ["grasp_lift", "place"] and 0 < done["grasp_lift"] < done["place"] == ep["steps"]
    assert f"grasp_lift@{done['grasp_lift']}, place@{done['place']}" in markdown(report)


def test_untrained_checkpoint_short_episode_is_well_formed_and_reproducible(tmp_path, one_thread):
    ckpt = tiny_checkpoint(tmp_path / "tiny.safetensors")
    opts = LockstepOptions(max_steps=12, latency_ticks=2)
    with LockstepEvaluator(str(ckpt), "open_box", options=opts, device="cpu") as ev:
        a = ev.run([100000])
        chunks = ev.runtime.counters["chunks_accepted"]
        b = ev.run([100000])
    ep = a["episodes"][0]
    assert set(ep) == KEYS and ep["seed"] == 100000 and ep["steps"] == 12
    assert 0 <= ep["score"] <= 10 and isinstance(ep["success"], bool)
    assert set(ep["subtasks"]) == {"open_lid", "take_out", "place"}
    assert set(ep["diagnostics"]) == {"lid_opening_m", "toy_to_pad_m", "toy_height_m", "toy_touched",
                                      "toy_to_pad_dx_m", "toy_to_pad_dy_m", "pad_x_m", "pad_y_m", "arm_blocked_s"}
    assert a["checkpoint"] == str(ckpt) and a["policy_id"] == "tiny-untrained" and a["objects"] == "seen"
    assert a["settings"]["image_hw"] == list(CAMERA_HW) and a["settings"]["latency_ticks"] == 2
    assert chunks >= 4  # asap with a 2-tick inference: a chunk every other tick, the first ones executed
    strip = [{k: v for k, v in e.items() if k != "wall_s"} for e in (a["episodes"][0], b["episodes"][0])]
    assert strip[0] == strip[1]


def _constant_policy(calls: list):
    def fn(batch):
        calls.append(batch)
        assert batch["images"]["top"].shape == (1, 48, 64, 3) and batch["q"].shape == (1, al.ACTION_DIM)
        return np.tile(al.REST, (al.HORIZON, 1))
    return BatchPolicy(fn, cameras=("top",), camera_hw=CAMERA_HW, input_hw=CAMERA_HW)


@pytest.mark.parametrize("cadence, latency, want_chunks, skipped_each", [("every_k", 0, 3, 0), ("asap", 3, 4, 3)])
def test_cadence_and_latency(cadence, latency, want_chunks, skipped_each):
    calls: list = []
    opts = LockstepOptions(cadence=cadence, every_k=5, latency_ticks=latency, max_steps=12)
    with LockstepEvaluator(_constant_policy(calls), "pick_place", options=opts) as ev:
        ev.episode(100000)
        c = ev.runtime.counters
    assert len(calls) == want_chunks  # every_k 5 over 12 steps: steps 0, 5, 10; asap, 3 ticks each: 0, 3, 6, 9
    delivered = c["chunks_accepted"]  # a chunk due after the last tick is never delivered
    assert delivered >= 2 and c["chunk_steps_skipped"] == skipped_each * delivered


def test_an_arm_driven_into_the_table_is_reported_blocked_and_one_at_rest_is_not():
    """A policy whose chunks hold the right shoulder at 2.6 rad drives the hand into the table (the safety layer
    ramps it there): ``arm_blocked_s`` counts the stretch it is held there; REST throughout gives 0."""
    push = al.REST.copy()
    push[al.RIGHT_ARM.start + 1] = 2.6
    opts = LockstepOptions(cadence="every_k", every_k=10, max_steps=60)
    got = {}
    for name, target in (("rest", al.REST), ("push", push)):
        policy = BatchPolicy(lambda batch, t=target: np.tile(t, (al.HORIZON, 1)), cameras=("top",),
                             camera_hw=CAMERA_HW, input_hw=CAMERA_HW)
        with LockstepEvaluator(policy, "open_box", options=opts) as ev:
            got[name] = ev.episode(100000)["diagnostics"]["arm_blocked_s"]
    assert got["rest"] == 0.0
    assert 0.5 < got["push"] < 2.0  # 60 ticks = 2 s; the ramp down to the table takes some of them


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="latency_ticks"):
        LockstepOptions(latency_ticks=-1)
    with pytest.raises(ValueError, match="cadence"):
        LockstepOptions(cadence="sometimes")
    with pytest.raises(ValueError, match="max_steps"):
        LockstepOptions(max_steps=0)
    with pytest.raises(ValueError, match="task: unknown 'fly'"):
        LockstepEvaluator(EXPERT, "fly")
    with pytest.raises(ValueError, match="objects: unknown object set"):
        LockstepEvaluator(EXPERT, "pick_place", objects="all")
    with pytest.raises(TypeError, match="policy: expected"):
        LockstepEvaluator(42, "pick_place")
    with pytest.raises(ValueError, match="actions: the policy callable must return"):
        BatchPolicy(lambda b: np.zeros(3), cameras=("top",), camera_hw=CAMERA_HW).infer(_obs())


def _obs() -> Observation:
    z = np.zeros(al.ACTION_DIM, np.float32)
    return Observation.create(robot_id="r", q=z, dq=z, last_command=z,
                              images={"top": np.zeros((*CAMERA_HW, 3), np.uint8)})

"""kill -9 of the inference service mid-episode: the robot finishes the plan it holds, then holds the last safe
command within the watchdog's hold time (its own tick stamps are the evidence) and the commands stop changing; a
new inference process drives it again -- chunks accepted, policy mode -- with the same robot_sim process."""

from __future__ import annotations

import numpy as np

from tests.conftest import free_port
from tests.faults.rig import HOLD_AFTER_S, counter, running_stack

DT = 1 / 30


def test_killed_inference_hold_then_a_new_process_drives_again(tiny_ckpt):
    with running_stack(free_port(), tiny_ckpt) as st:
        accepted = st.policy_driving()
        st.kill("inference")
        with st.col.lock:
            n_status = len(st.col.status)
        hold = st.col.wait(lambda c: next((s for s in c.status[n_status:] if s.mode == "hold"), None), 15.0,
                           "the robot holding")
        last = max(st.chunks.snapshot(), key=lambda c: c.header.stamp_ns)  # the last chunk inference sent
        plan_end = last.obs_seq + len(last.actions)  # the last tick it planned (step 0 is for obs_seq + 1)
        st.col.wait(lambda c: sum(o.mode == "hold" for o in c.obs) >= 10, 10.0, "ten held ticks")
        with st.col.lock:
            by_tick = {o.header.seq: o for o in st.col.obs}
            # each tick's stamp: its observation's, else its status' (made right after it; both streams are
            # latest-only, so a rare one may be replaced before it is sent)
            stamp = {s.tick: s.header.stamp_ns for s in st.col.status} | {k: o.header.stamp_ns
                                                                            for k, o in by_tick.items()}
        k_hold = min([k for k, o in by_tick.items() if o.mode == "hold"] + [hold.tick])
        assert k_hold > plan_end
        # held on the first tick past the watchdog's hold time after the plan's last step (robot stamps; one
        # tick of slack between the tick-start clock the watchdog reads and the observation stamp)
        since = lambda k: (stamp[k] - stamp[plan_end]) / 1e9  # noqa: E731
        assert since(k_hold) >= HOLD_AFTER_S - DT and since(k_hold - 1) <= HOLD_AFTER_S + DT, (since(k_hold - 1),
                                                                                              since(k_hold))
        held = [o for k, o in sorted(by_tick.items()) if k >= k_hold and o.mode == "hold"]
        assert all(np.array_equal(held[0].last_command, o.last_command) for o in held)  # commands stopped
        assert hold.safety.watchdog_hold and hold.counters["chunks_accepted"] >= accepted

        seq_before = max(by_tick)
        before = hold.counters["chunks_accepted"]
        st.start_inference()
        back = st.col.wait(lambda c: c.status[-1] if c.status[-1].mode == "policy"
                           and counter(c, "chunks_accepted") >= before + 3 else None, 90.0, "the policy again")
        with st.col.lock:
            first_policy = next(o for o in st.col.obs if o.header.seq > k_hold and o.mode == "policy")
        assert st.alive() == {"router": None, "robot_sim": None, "inference": None}
        assert first_policy.header.seq > seq_before  # the same robot process: its tick count went on
        print(f"\nFAULT inference-kill: plan ended tick {plan_end}, hold at tick {k_hold} "
              f"({k_hold - plan_end} ticks, {since(k_hold) * 1e3:.0f} ms after the plan's last step); policy again "
              f"at tick {first_policy.header.seq} ({(first_policy.header.stamp_ns - stamp[k_hold]) / 1e9:.1f} s of hold, "
              f"a fresh process's start-up); chunks_accepted {before} -> {back.counters['chunks_accepted']}")

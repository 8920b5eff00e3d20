"""Malformed payloads flooded on every key the services subscribe to -- observations (inference, teleop), chunks,
teleop commands and takeover events (robot_sim, teleop), operator input (teleop), episode queries (robot_sim's
queryable) -- while the policy drives: the robot keeps ticking at the control rate by its own stamps and keeps
accepting chunks, every service's rejection counter rises by what it was sent, and nothing crashes."""

from __future__ import annotations

import re
import threading

import httpx
import numpy as np
import zenoh

from shared import codec
from shared.messages import (ActionChunk, HandInput, JointCommand, Observation, OperatorInput, TakeoverEvent)
from tests.conftest import eventually, free_port, spawn, wait_line
from tests.faults.rig import ROBOT, counter, running_stack
from tests.robot_sim.bus_client import KEYS
from tools.bad_payloads import bad_payloads

OPERATOR = "opflood"
BLOCK = zenoh.CongestionControl.BLOCK
ROUNDS = 12
Z = np.zeros(24)
HAND = HandInput(pos=np.zeros(3), quat_wxyz=[1, 0, 0, 0])
TOPICS = {  # key -> a valid example of what is published there
    KEYS.robot_obs(ROBOT): Observation.create(robot_id=ROBOT, q=Z, dq=Z, last_command=Z),
    KEYS.robot_chunk(ROBOT): ActionChunk.create(robot_id=ROBOT, obs_seq=0, obs_stamp_ns=0, actions=np.zeros((50, 24))),
    KEYS.robot_teleop_cmd(ROBOT): JointCommand.create(robot_id=ROBOT, q_target=Z),
    KEYS.robot_takeover(ROBOT): TakeoverEvent.create(robot_id=ROBOT, kind="request", operator_id=OPERATOR),
    KEYS.teleop_input(OPERATOR): OperatorInput.create(operator_id=OPERATOR, left=HAND, right=HAND),
}


def rejected_by_inference(http: httpx.Client) -> float:
    m = re.search(r"^ew2d_inference_zenoh_rejected (\S+)$", http.get("/metrics").text, re.M)
    return float(m.group(1))


def test_a_flood_of_malformed_payloads_on_every_topic(tiny_ckpt):
    with running_stack(free_port(), tiny_ckpt, inference_http=True) as st:
        teleop = st.procs["teleop"] = spawn("services.teleop", "--robot-id", ROBOT, "--operator-id", OPERATOR,
                                            "--source", "zenoh", "--port", "0", env=st.service_env)
        teleop_url = wait_line(teleop, "READY", timeout=120).split()[1]
        st.policy_driving()
        with httpx.Client(base_url=st.url, timeout=10) as infer, httpx.Client(base_url=teleop_url, timeout=10) as tel:
            eventually(lambda: tel.get("/healthz").json()["bus"] == "connected", 30.0, "teleop on the bus")
            infer0, robot0 = rejected_by_inference(infer), counter(st.col, "bad_messages")
            teleop0 = tel.get("/healthz").json()["input"].get("bus_rejected", 0)
            with st.col.lock:
                accepted0, tick0 = counter(st.col, "chunks_accepted"), st.col.obs[-1].header.seq
            payloads = {key: bad_payloads(ex, seed=i) for i, (key, ex) in enumerate(TOPICS.items())}
            queries = [b"\xc1", codec.packb([1, 2, 3]), codec.packb({"op": "nope"}), codec.packb({"op": 7}),
                       codec.packb({"op": "reset", "sed": 3}), codec.encode(TOPICS[KEYS.robot_teleop_cmd(ROBOT)])]
            sent, replies, stop = {k: 0 for k in payloads}, [], threading.Event()

            def flood():  # ROUNDS rounds of every case on every key, each round a burst, 0.1 s apart
                for _ in range(ROUNDS):
                    for key, cases in payloads.items():
                        for _case, data in cases:
                            st.session.put(key, data, congestion_control=BLOCK)  # every one delivered
                            sent[key] += 1
                    for q in queries:
                        replies.extend(r.ok.payload.to_bytes() if r.ok else b"err" for r in
                                       st.session.get(KEYS.robot_episode(ROBOT), payload=q, timeout=5.0))
                    if stop.wait(0.1):
                        return

            flooder = threading.Thread(target=flood, daemon=True)
            flooder.start()
            flooder.join(120)
            stop.set()
            n_robot = sum(sent[k] for k in (KEYS.robot_chunk(ROBOT), KEYS.robot_teleop_cmd(ROBOT),
                                            KEYS.robot_takeover(ROBOT)))
            st.col.wait(lambda c: counter(c, "bad_messages") >= robot0 + n_robot, 10.0,
                        f"the robot's rejections (from {robot0}, {n_robot} sent)")
            eventually(lambda: rejected_by_inference(infer) >= infer0 + sent[KEYS.robot_obs(ROBOT)], 10.0,
                       "the inference service's rejections")
            eventually(lambda: tel.get("/healthz").json()["input"]["bus_rejected"]
                       >= teleop0 + sent[KEYS.teleop_input(OPERATOR)], 10.0, "teleop's rejections")
            back = st.col.wait(lambda c: c.status[-1] if counter(c, "chunks_accepted") >= accepted0 + 3 else None,
                               30.0, "chunks accepted through the flood")
            assert tel.get("/healthz").json()["status"] == "ok"
            infer_rejected = rejected_by_inference(infer) - infer0
        with st.col.lock:
            obs = [o for o in st.col.obs if o.header.seq > tick0]
        gaps = np.diff([o.header.stamp_ns for o in obs]) / 1e9
        ticks = obs[-1].header.seq - obs[0].header.seq
        rate = ticks / ((obs[-1].header.stamp_ns - obs[0].header.stamp_ns) / 1e9)
        assert 0.5 / 30 < float(np.median(gaps)) < 2.0 / 30, gaps  # one observation per tick, as without the flood
        assert len(replies) == ROUNDS * len(queries) and all(b"error" in r for r in replies)
        assert st.alive() == {"router": None, "robot_sim": None, "inference": None, "teleop": None}
        assert back.counters["tick_errors"] == 0 and back.mode in ("policy", "hold")
        total = sum(sent.values()) + len(replies)
        print(f"\nFAULT malformed-flood: {total} bad inputs ({sent}, {len(replies)} episode queries); robot ticks "
              f"{ticks} at {rate:.1f} Hz by its stamps (median spacing {np.median(gaps) * 1e3:.1f} ms), bad_messages "
              f"+{counter(st.col, 'bad_messages') - robot0}, inference rejected +{infer_rejected:.0f}, "
              f"chunks_accepted {accepted0} -> {back.counters['chunks_accepted']}")

"""kill -9 of the zenoh router, a new one on the same port: every service reconnects by itself -- robot_sim
publishes observations again (its tick count went on: the same process), inference answers them with chunks the
robot accepts, the policy drives again -- and no service was restarted."""

from __future__ import annotations

from tests.conftest import free_port
from tests.faults.rig import ROBOT, ChunkLog, counter, running_stack
from tests.robot_sim.bus_client import client


def test_router_restart_every_service_reconnects(tiny_ckpt):
    port = free_port()
    with running_stack(port, tiny_ckpt) as st:
        st.policy_driving()
        pids = {n: p.pid for n, p in st.procs.items() if n != "router"}
        with st.col.lock:
            last_tick = st.col.obs[-1].header.seq
            accepted = counter(st.col, "chunks_accepted")
        st.kill("router")
        st.start_router()
        with client(f"tcp/127.0.0.1:{port}", ROBOT) as (session, col):  # a fresh client of the new router
            chunks = ChunkLog(session)
            try:
                first = col.wait(lambda c: c.obs[0] if c.obs else None, 30.0, "observations through the new router")
                # the baseline is the first status through the new router: the last one seen before the kill can
                # lag the robot's counter by a few chunks accepted just before the outage
                since = col.wait(lambda c: counter(c, "chunks_accepted") if c.status else None, 30.0,
                                 "a status through the new router")
                back = col.wait(lambda c: c.status[-1] if c.status and c.status[-1].mode == "policy"
                                and counter(c, "chunks_accepted") >= since + 3 else None, 60.0,
                                "the policy driving through the new router")
                got = col.wait(lambda _c: chunks.snapshot() or None, 30.0, "chunks seen through the new router")
            finally:
                chunks.close()
            with col.lock:
                resumed = next(o for o in col.obs if o.mode == "policy")
        assert first.header.seq > last_tick  # the robot ran on through the outage: the same process
        assert since >= accepted
        assert all(c.obs_seq > last_tick for c in got)  # answers to observations after the restart
        assert {n: p.pid for n, p in st.procs.items() if n != "router"} == pids
        assert st.alive() == {"robot_sim": None, "inference": None, "router": None}
        outage = (first.header.seq - last_tick) / 30
        print(f"\nFAULT router-restart: last tick seen {last_tick}, first through the new router {first.header.seq} "
              f"({outage:.1f} s of ticks unseen), mode then {first.mode!r}; policy again at tick {resumed.header.seq} "
              f"({(resumed.header.stamp_ns - first.header.stamp_ns) / 1e9:.2f} s later); watchdog holds "
              f"{back.counters['watchdog_holds']}, chunks_accepted {accepted} -> {back.counters['chunks_accepted']}")

"""A degraded link between the services and the router (``tools.relay``: 15 ms delay, 10 ms jitter, 300 ms
TCP-retransmit-like stalls on 2 % of the reads, every connection cut once the policy drives): robot_sim and inference connect
through it, the test's client directly to the router. The loop keeps running: chunks accepted across the stalls
and after a cut (the services reconnect by themselves), the robot in policy mode or holding and resuming; its
counters say how often the watchdog held and how many late chunk steps were skipped."""

from __future__ import annotations

import json
import signal

import numpy as np

from tests.conftest import free_port, spawn, stop, wait_line
from tests.faults.rig import counter, running_stack

LINK = ("--delay-ms", "15", "--jitter-ms", "10", "--stall-prob", "0.02", "--stall-ms", "300")


def test_the_loop_runs_on_through_delay_jitter_stalls_and_cut_connections(tiny_ckpt):
    port, relay_port = free_port(), free_port()
    relay = None

    def start_relay(stack):
        nonlocal relay
        relay = spawn("tools.relay", "--listen", f"127.0.0.1:{relay_port}", "--target", f"127.0.0.1:{port}",
                      "--seed", "1", *LINK)
        wait_line(relay, "READY", timeout=30)

    try:
        with running_stack(port, tiny_ckpt, service_port=relay_port, before_services=start_relay) as st:
            st.policy_driving(timeout=120.0)
            with st.col.lock:
                accepted, n_obs = counter(st.col, "chunks_accepted"), len(st.col.obs)
            relay.send_signal(signal.SIGUSR1)  # cut every connection (both services')
            assert "connections=2" in wait_line(relay, "CUT", timeout=30)
            back = st.col.wait(lambda c: c.status[-1] if c.status[-1].mode == "policy"
                               and counter(c, "chunks_accepted") >= accepted + 10 else None, 60.0,
                               "chunks accepted after the cut")
            with st.col.lock:
                seqs = np.array([o.header.seq for o in st.col.obs])
                modes = [o.mode for o in st.col.obs[n_obs:]]
                arrivals = [o.header.seq for o in st.col.obs[n_obs - 1:]]
            assert st.alive() == {"router": None, "robot_sim": None, "inference": None}
            assert "stopped" not in modes
        relay.send_signal(signal.SIGTERM)
        stats = json.loads(wait_line(relay, "STATS", timeout=10).split(" ", 1)[1])
        assert stats["cuts"] == 1 and stats["connections"] >= 4  # two services, connected again after the cut
        c = back.counters
        lost = int(np.sum(np.diff(seqs) - 1))
        print(f"\nFAULT degraded-link: relay {stats}; after the cut: chunks_accepted {accepted} -> "
              f"{c['chunks_accepted']}, watchdog_holds {c['watchdog_holds']}, chunk_steps_skipped "
              f"{c['chunk_steps_skipped']}, chunks_rejected {c['chunks_rejected']}, obs unseen by the direct client "
              f"{lost} of {seqs[-1] - seqs[0] + 1}, modes after the cut {sorted(set(modes))}, "
              f"longest run of unseen ticks across the cut {int(np.max(np.diff(arrivals))) - 1}")
    finally:
        if relay is not None:
            stop(relay)

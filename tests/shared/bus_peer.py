"""A second OS process for the bus tests: echoes every message type it receives and reports its counters.

    python -m tests.shared.bus_peer --mode peer --connect tcp/127.0.0.1:PORT [--max-payload N] [--instance ID]

Subscribes ``ew2dtest/in/<Type>`` for every message type (typed, validating subscribers), republishes each valid
message on ``ew2dtest/out/<Type>``, answers ``ew2dtest/stats`` with the subscribers' counters, holds a liveliness
token ``ew2d/alive/bus_peer/<instance>``. Prints READY, runs until SIGTERM.
"""

from __future__ import annotations

import argparse
import signal
import threading

from shared import codec
from shared.bus import BusSettings, Publisher, Subscriber, declare_alive, open_session, serve
from shared.keys import Keys
from shared.messages import MESSAGE_TYPES


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", default="peer")
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--max-payload", type=int, default=codec.DEFAULT_LIMITS.max_payload_bytes)
    ap.add_argument("--instance", default="p1")
    args = ap.parse_args()
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    settings = BusSettings(mode=args.mode, connect=args.connect, listen=[], multicast=False)
    limits = codec.Limits(max_payload_bytes=args.max_payload)
    with open_session(settings) as session:
        subs = {}
        for msg_type in MESSAGE_TYPES.values():
            name = msg_type.__name__
            pub = Publisher(session, f"ew2dtest/out/{name}", msg_type, image_format="raw", drop_when_congested=False)
            subs[name] = Subscriber(session, f"ew2dtest/in/{name}", msg_type, lambda m, k, p=pub: p.put(m),
                                    limits=limits)
        serve(session, "ew2dtest/stats", lambda req: {n: s.stats.as_dict() for n, s in subs.items()})
        token = declare_alive(session, Keys(), "bus_peer", args.instance)
        print("READY", flush=True)
        stop.wait()
        token.undeclare()


if __name__ == "__main__":
    main()

"""``python -m training.dagger.policy_service --policy hold|drift [--drift-rate R] [inference flags]``: the inference
service's Zenoh node (``services.inference.zenoh_node.ZenohNode`` over a ``PolicyHost``) serving one of the
deliberately bad policies of ``training.dagger.policies`` instead of a checkpoint, so the process loop can be
measured without a trained model. Prints ``READY zenoh`` once the bus is connected; SIGTERM stops it (exit 0)."""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading

import zenoh

from services.inference.__main__ import build_settings
from services.inference.host import PolicyHost
from services.inference.zenoh_node import ZenohNode
from shared.bus import BusConnection
from shared.keys import Keys
from training.dagger.policies import as_chunk_fn, drift_policy, hold_policy


class CallablePolicy:
    """A ``services.inference`` Policy around ``as_chunk_fn``."""

    def __init__(self, fn):
        self.infer, pid = as_chunk_fn(fn)
        self.metadata = {"policy_id": pid, "trained": False, "device": "cpu"}

    def reset(self) -> None:
        pass


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    p = argparse.ArgumentParser(prog="python -m training.dagger.policy_service")
    p.add_argument("--policy", choices=("hold", "drift"), required=True)
    p.add_argument("--drift-rate", type=float, default=0.05)
    a, rest = p.parse_known_args(argv)
    s = build_settings(rest)
    host = PolicyHost(CallablePolicy(hold_policy if a.policy == "hold" else drift_policy(a.drift_rate)),
                      instance=s.instance)
    keys, stop, ready = Keys.from_env(), threading.Event(), threading.Event()

    def on_connect(session: zenoh.Session, stack: contextlib.ExitStack) -> None:
        stack.enter_context(ZenohNode(session, keys, host, s))
        ready.set()

    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with BusConnection(keys=keys, service="inference", instance=s.instance, on_connect=on_connect):
        while not (ready.wait(0.1) or stop.is_set()):
            pass
        print("READY zenoh", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())

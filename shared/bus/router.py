"""An embedded zenoh router: a zenoh-python session in router mode, so the local loop needs no zenohd.

    python -m shared.bus --listen tcp/127.0.0.1:7447
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading

import zenoh

from shared.bus.settings import DEFAULT_ROUTER

log = logging.getLogger("ew2d.router")


class EmbeddedRouter:
    """Owns a router-mode session listening on ``listen`` (use with ``with``)."""

    def __init__(self, listen: list[str] | None = None, multicast: bool = False):
        self.listen = list(listen or [DEFAULT_ROUTER])
        conf = zenoh.Config()
        conf.insert_json5("mode", '"router"')
        conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        conf.insert_json5("connect/endpoints", "[]")
        conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
        self.session = zenoh.open(conf)

    def close(self) -> None:
        self.session.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="embedded zenoh router")
    ap.add_argument("--listen", action="append", help=f"endpoint to listen on (repeatable; default {DEFAULT_ROUTER})")
    ap.add_argument("--multicast", action="store_true", help="enable multicast scouting")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    with EmbeddedRouter(args.listen, args.multicast) as router:
        log.info("router %s listening on %s", router.session.zid(), ", ".join(router.listen))
        print("READY", flush=True)
        stop.wait()


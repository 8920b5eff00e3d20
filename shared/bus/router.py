"""An embedded zenoh router: a zenoh-python session in router mode, so the local loop needs no zenohd.

    python -m shared.bus --listen tcp/127.0.0.1:7447
    python -m shared.bus --listen tcp/0.0.0.0:7447 --connect tcp/host-a:7447     # a mesh: this router joins A's
    EW2D_ZENOH_TLS_ROOT_CA=ca.pem EW2D_ZENOH_TLS_CERTIFICATE=router.pem EW2D_ZENOH_TLS_PRIVATE_KEY=router.key \
    EW2D_ZENOH_TLS_MTLS=true EW2D_ZENOH_ACL_DRIVERS=teleop EW2D_ZENOH_ACL_ROBOTS=robot0 \
        python -m shared.bus --listen tls/0.0.0.0:7447                          # mutual TLS + ACL

The endpoints come from the flags only (a client's ``EW2D_ZENOH_CONNECT`` in the same environment names this
router, not one to join); TLS and the ACL come from the ``EW2D_ZENOH_TLS_*`` / ``EW2D_ZENOH_ACL_*`` settings.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading

import zenoh
from pydantic import ValidationError

from shared.bus.settings import DEFAULT_ROUTER, BusSettings, apply_security
from shared.keys import Keys

log = logging.getLogger("ew2d.router")


class EmbeddedRouter:
    """Owns a router-mode session listening on ``listen`` and joining the routers at ``connect`` (use with
    ``with``); ``settings`` gives TLS and the ACL (only those fields are read), ``keys`` the ACL's prefix."""

    def __init__(self, listen: list[str] | None = None, multicast: bool = False, *, connect: list[str] | None = None,
                 settings: BusSettings | None = None, keys: Keys | None = None):
        self.listen, self.connect = list(listen or [DEFAULT_ROUTER]), list(connect or [])
        conf = zenoh.Config()
        conf.insert_json5("mode", '"router"')
        conf.insert_json5("listen/endpoints", json.dumps(self.listen))
        conf.insert_json5("connect/endpoints", json.dumps(self.connect))
        conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast))
        if settings is not None:
            apply_security(conf, settings, keys, router=True)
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
    ap.add_argument("--connect", action="append", default=[],
                    help="another router to join (repeatable): routers connected this way form one bus")
    ap.add_argument("--multicast", action="store_true", help="enable multicast scouting")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    try:
        settings = BusSettings()  # TLS / ACL from EW2D_ZENOH_*
    except ValidationError as e:
        ap.error(f"bus settings (EW2D_ZENOH_*): {e}")
    if settings.acl:
        log.info("access control on: drivers %s, robots %s, routers %s", settings.acl_drivers, settings.acl_robots,
                 settings.acl_routers)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    with EmbeddedRouter(args.listen, args.multicast, connect=args.connect, settings=settings) as router:
        log.info("router %s listening on %s%s", router.session.zid(), ", ".join(router.listen),
                 f", joining {', '.join(router.connect)}" if router.connect else "")
        print("READY", flush=True)
        stop.wait()


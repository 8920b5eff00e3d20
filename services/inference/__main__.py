"""``python -m services.inference [--host H] [--port P] [--checkpoint PATH] ...``: the policy server.

Serves one policy over HTTP (/v1/act, /v1/metadata, /healthz, /metrics), the openpi-client websocket protocol (on
its own port, ``--ws-port``, and on the HTTP port's ``/`` and ``/ws``) and Zenoh (obs -> chunk), from one process.
Flags override ``EW2D_INFER_*`` env vars (``--help`` lists them); bus settings come from ``EW2D_ZENOH_*``. HTTP and
the websocket serve at once; the bus connects in the background (``/healthz`` says ``"bus": "connecting"`` until a
router answers) and reconnects after a router restart. Prints ``READY http://HOST:PORT ws://HOST:WS_PORT`` once both
sockets listen; SIGTERM / Ctrl-C stop it cleanly (exit 0).
"""

from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
from typing import Callable

import torch
import zenoh

from services.inference.app import create_app
from services.inference.host import PolicyHost
from services.inference.policy import LocalModelPolicy
from services.inference.settings import InferenceSettings
from services.inference.ws_server import OpenpiServer
from services.inference.zenoh_node import ZenohNode
from services.kit import serve_http
from shared.bus import BusConnection
from shared.keys import Keys
from shared.kit import parse_settings

log = logging.getLogger("ew2d.inference")


def build_settings(argv: list[str] | None = None) -> InferenceSettings:
    return parse_settings(InferenceSettings, argv, prog="python -m services.inference",
                          description="EgoWild2Dex policy server (HTTP, openpi websocket, Zenoh)")


def make_host(s: InferenceSettings) -> PolicyHost:
    kw = dict(device=s.device, seed=s.seed, num_steps=s.num_steps, clip_actions=s.clip_actions,
              noise_scale=s.noise_scale)
    if s.checkpoint is not None:
        policy = LocalModelPolicy.from_checkpoint(s.checkpoint, **kw)
    else:
        log.warning("no checkpoint given: serving a freshly initialised %s model (seed %d, trained=false)",
                    s.config, s.seed)
        policy = LocalModelPolicy.fresh(s.config, **kw)
    return PolicyHost(policy, loader=lambda p: LocalModelPolicy.from_checkpoint(p, **kw), instance=s.instance)


def serve(host: PolicyHost, s: InferenceSettings, *, bus_state: Callable[[], str] | None = None,
          stop: threading.Event | None = None) -> int:
    """HTTP (uvicorn, with the websocket routes) on ``s.port`` and the openpi websocket server on ``s.ws_port`` until
    SIGTERM / SIGINT or ``stop``; prints ``READY http://HOST:PORT ws://HOST:WS_PORT`` once both listen."""
    app = create_app(host, api_key=s.api_key, checkpoint_root=s.checkpoint_root, bus_state=bus_state,
                     max_body_bytes=int(s.max_body_mb * (1 << 20)))
    with OpenpiServer(host, s.host, s.ws_port, api_key=s.api_key) as ws:
        def ready(url: str) -> None:
            log.info("HTTP on %s; openpi websocket on %s (and on %s/ws)", url, ws.url, url.replace("http", "ws", 1))
            print(f"READY {url} {ws.url}", flush=True)

        return serve_http(app, s.host, s.port, stop=stop, on_ready=ready)


def run(s: InferenceSettings) -> int:
    torch.set_num_threads(s.torch_threads)
    host = make_host(s)
    log.info("policy %s on %s", host.metadata["policy_id"], host.metadata["device"])
    keys = Keys.from_env()

    def on_connect(session: zenoh.Session, stack: contextlib.ExitStack) -> None:
        stack.enter_context(ZenohNode(session, keys, host, s))
        log.info("zenoh: serving %s -> chunk", keys.robot_obs("*"))

    stop = threading.Event()
    with contextlib.ExitStack() as stack:
        bus = None
        if s.zenoh:
            bus = stack.enter_context(BusConnection(keys=keys, service="inference", instance=s.instance,
                                                    on_connect=on_connect))
        if s.http:
            return serve(host, s, bus_state=(lambda: bus.state) if bus is not None else None, stop=stop)
        signal.signal(signal.SIGTERM, lambda *a: stop.set())
        signal.signal(signal.SIGINT, lambda *a: stop.set())
        print("READY zenoh", flush=True)
        stop.wait()
    return 0


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return run(build_settings(argv))


if __name__ == "__main__":
    sys.exit(main())

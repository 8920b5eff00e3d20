"""``python -m services.inference [--host H] [--port P] [--checkpoint PATH] ...``: the policy server.

Serves one policy over Zenoh (obs -> chunk), HTTP (/v1/act, /v1/metadata, /healthz, /metrics) and the openpi-client
websocket protocol, from one process. Flags override ``EW2D_INFER_*`` env vars (see ``settings.py``); bus settings
come from ``EW2D_ZENOH_*``. Prints ``READY http://HOST:PORT`` once every transport is up; SIGTERM / Ctrl-C stop it
cleanly (the liveliness token ``{prefix}/alive/inference/{instance}`` goes away, the zenoh session is closed).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import sys
import threading

import torch

from services.inference.host import PolicyHost
from services.inference.policy import LocalModelPolicy
from services.inference.settings import InferenceSettings

log = logging.getLogger("ew2d.inference")

FLAGS = {  # flag -> (settings field, type, help)
    "--host": ("host", str, "HTTP bind address (default 127.0.0.1)"),
    "--port": ("port", int, "HTTP port (default 8000; 0 = any free port)"),
    "--checkpoint": ("checkpoint", str, "policy checkpoint (.safetensors); none = freshly initialised model"),
    "--config": ("config", str, "model config of the fresh model (cpu-small, gpu-base, ...)"),
    "--seed": ("seed", int, "weight-init seed of the fresh model and base of the noise seed"),
    "--num-steps": ("num_steps", int, "flow-matching Euler steps (default: the model config's)"),
    "--device": ("device", str, "auto | cpu | cuda[:N]"),
    "--torch-threads": ("torch_threads", int, "torch CPU threads (default 1)"),
    "--api-key": ("api_key", str, "require 'Authorization: Api-Key <key>' on HTTP and websocket"),
    "--instance": ("instance", str, "instance name (liveliness token, chunk source)"),
    "--cadence": ("cadence", str, "asap | every_k"),
    "--every-k": ("every_k", int, "cadence every_k: steps between chunks per robot"),
}


def build_settings(argv: list[str] | None = None) -> InferenceSettings:
    ap = argparse.ArgumentParser(description="EgoWild2Dex policy server")
    for flag, (_, typ, text) in FLAGS.items():
        ap.add_argument(flag, type=typ, default=None, help=text)
    ap.add_argument("--no-zenoh", action="store_true", help="serve HTTP/websocket only")
    ap.add_argument("--no-http", action="store_true", help="serve Zenoh only")
    args = vars(ap.parse_args(argv))
    given = {field: args[flag[2:].replace("-", "_")] for flag, (field, _, _) in FLAGS.items()}
    given = {k: v for k, v in given.items() if v is not None}
    if args["no_zenoh"]:
        given["zenoh"] = False
    if args["no_http"]:
        given["http"] = False
    return InferenceSettings(**given)


def make_policy(s: InferenceSettings) -> LocalModelPolicy:
    kw = dict(device=s.device, seed=s.seed, num_steps=s.num_steps, clip_actions=s.clip_actions)
    if s.checkpoint is not None:
        return LocalModelPolicy.from_checkpoint(s.checkpoint, **kw)
    log.warning("no checkpoint given: serving a freshly initialised %s model (seed %d, trained=false)", s.config, s.seed)
    return LocalModelPolicy.fresh(s.config, **kw)


def run(s: InferenceSettings) -> int:
    torch.set_num_threads(s.torch_threads)
    kw = dict(device=s.device, seed=s.seed, num_steps=s.num_steps, clip_actions=s.clip_actions)
    host = PolicyHost(make_policy(s), loader=lambda p: LocalModelPolicy.from_checkpoint(p, **kw), instance=s.instance)
    log.info("policy %s on %s", host.metadata["policy_id"], host.metadata["device"])
    stop = threading.Event()
    # our handlers first: uvicorn re-raises the signal it caught after its shutdown, which must not kill us
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())
    with contextlib.ExitStack() as stack:
        if s.zenoh:
            from shared.bus import BusSettings, declare_alive, open_session
            from shared.keys import Keys
            from services.inference.zenoh_node import ZenohNode

            keys = Keys.from_env()
            session = stack.enter_context(open_session(BusSettings()))
            node = stack.enter_context(ZenohNode(session, keys, host, s))
            token = declare_alive(session, keys, "inference", s.instance)
            stack.callback(token.undeclare)
            log.info("zenoh: serving %s -> chunk", keys.robot_obs("*"))
            _ = node
        if s.http:
            return _serve_http(s, host, stop)
        print("READY zenoh", flush=True)
        stop.wait()
    return 0


def _serve_http(s: InferenceSettings, host: PolicyHost, stop: threading.Event) -> int:
    import uvicorn

    from services.inference.app import create_app

    app = create_app(host, api_key=s.api_key, checkpoint_root=s.checkpoint_root)
    server = uvicorn.Server(uvicorn.Config(app, host=s.host, port=s.port, log_level="warning", lifespan="off",
                                           ws_max_size=64 << 20, timeout_graceful_shutdown=3))

    def announce() -> None:
        while not server.started and not server.should_exit:
            stop.wait(0.02)
        if server.started:
            port = server.servers[0].sockets[0].getsockname()[1] if server.servers else s.port
            print(f"READY http://{s.host}:{port}", flush=True)
        stop.wait()
        server.should_exit = True

    threading.Thread(target=announce, daemon=True).start()
    server.run()  # returns after SIGTERM / SIGINT (uvicorn's own handlers while it runs)
    stop.set()
    return 0


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return run(build_settings(argv))


if __name__ == "__main__":
    sys.exit(main())

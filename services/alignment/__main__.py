"""``python -m services.alignment [--host H] [--port P] [--checkpoint PATH_OR_NAME ...] [--device D]``.

Serves GeoFormer over HTTP (see ``app.py`` for the routes). Flags override ``EW2D_ALIGN_*`` env vars (see
``settings.py``; ``EW2D_ALIGN_CHECKPOINT`` takes a comma-separated list). Prints ``READY http://HOST:PORT`` once
the socket accepts connections; SIGTERM / Ctrl-C stop it.
"""

from __future__ import annotations

import argparse
import logging
import signal
import socket
import sys

import torch

from services.alignment.app import create_app
from services.alignment.engine import AlignmentEngine
from services.alignment.settings import AlignmentSettings

log = logging.getLogger("ew2d.alignment")


def build_settings(argv: list[str] | None = None) -> AlignmentSettings:
    ap = argparse.ArgumentParser(description="EgoWild2Dex alignment service (GeoFormer)")
    ap.add_argument("--host", help="bind address (default 127.0.0.1)")
    ap.add_argument("--port", type=int, help="port (default 8010; 0 = any free port)")
    ap.add_argument("--checkpoint", action="append", help="checkpoint path or name in --model-dir (repeatable)")
    ap.add_argument("--model-dir", help="folder where checkpoint names are looked up (default models/)")
    ap.add_argument("--device", help="auto | cpu | cuda[:N]")
    ap.add_argument("--api-key", help="require Authorization: Bearer <key> on /v1/*")
    ap.add_argument("--no-fused", action="store_true", help="eager inference instead of the fused path")
    ap.add_argument("--no-zenoh", action="store_true", help="no liveliness token on the bus")
    args = ap.parse_args(argv)
    given = {k: v for k, v in {"host": args.host, "port": args.port, "checkpoint": args.checkpoint,
                               "model_dir": args.model_dir, "device": args.device, "api_key": args.api_key}.items()
             if v is not None}
    if args.no_fused:
        given["fused"] = False
    if args.no_zenoh:
        given["zenoh"] = False
    return AlignmentSettings(**given)


def run(s: AlignmentSettings) -> int:
    import uvicorn

    if s.torch_threads:
        torch.set_num_threads(s.torch_threads)
    engine = AlignmentEngine(s.device, s.fused, s.model_dir, s.max_image_side, s.max_batch)
    for spec in s.checkpoint:
        log.info("loaded model %s on %s", engine.load(spec), engine.device)
    if not s.checkpoint:
        log.warning("no --checkpoint: serving no model (POST routes answer 503 until restarted with one)")
    app = create_app(engine, api_key=s.api_key, max_body_bytes=s.max_body_bytes, jpeg_quality=s.jpeg_quality)
    sock = socket.socket(socket.AF_INET6 if ":" in s.host else socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((s.host, s.port))
    sock.listen(128)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="off", timeout_graceful_shutdown=3))
    bus = _announce(s) if s.zenoh else None
    # uvicorn handles SIGTERM/SIGINT while it runs, then re-raises them to the handlers found before it started:
    # these no-op ones let run() return, so the token is withdrawn and the session closed before a clean exit 0.
    signal.signal(signal.SIGTERM, lambda *a: None)
    signal.signal(signal.SIGINT, lambda *a: None)
    print(f"READY http://{s.host}:{sock.getsockname()[1]}", flush=True)  # bound and listening: connects queue
    try:
        server.run(sockets=[sock])
    finally:
        if bus is not None:
            session, token = bus
            token.undeclare()
            session.close()
    return 0


def _announce(s: AlignmentSettings):
    """(session, liveliness token); without a reachable router: warn, and None (HTTP serves regardless)."""
    from shared.bus import BusSettings, declare_alive, open_session  # noqa: PLC0415
    from shared.keys import Keys  # noqa: PLC0415

    try:
        session = open_session(BusSettings())
    except Exception as e:  # the HTTP service does not need the bus
        log.warning("no zenoh session (%s): serving HTTP without a liveliness token", e)
        return None
    return session, declare_alive(session, Keys.from_env(), "alignment", s.instance)  # keep the token referenced


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    return run(build_settings(argv))


if __name__ == "__main__":
    sys.exit(main())

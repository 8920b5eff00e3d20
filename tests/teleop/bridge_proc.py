"""The websocket bridge as its own OS process, for the process tests (the teleop service mounts the same router):

    python -m tests.teleop.bridge_proc [--api-key KEY] [--port 0]

Serves ``bridge_app`` over a ``QueuedSource`` with the service kit's ``serve_http`` (prints ``READY http://...``),
until SIGTERM. Nothing polls the source: ``/healthz`` shows what arrived (``received``; the queue keeps the newest).
"""

from __future__ import annotations

import argparse
import logging

from services.kit import serve_http
from services.teleop.bridge import bridge_app
from services.teleop.sources import QueuedSource


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--api-key", default=None)
    ap.add_argument("--port", type=int, default=0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    return serve_http(bridge_app(QueuedSource("bridge"), args.api_key), "127.0.0.1", args.port)


if __name__ == "__main__":
    raise SystemExit(main())

"""``serve_http``: run a FastAPI app under uvicorn on a socket bound before the READY line is printed, so a client
that reads READY can connect at once (connects queue in the listen backlog), and stop on SIGTERM / SIGINT or an
external ``stop`` event with exit code 0."""

from __future__ import annotations

import logging
import signal
import socket
import threading
from typing import Callable

log = logging.getLogger("ew2d.kit.http")


def bind_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket on (host, port); port 0 picks a free one. OSError names the address on failure."""
    # IPPROTO_TCP explicitly: asyncio sets TCP_NODELAY on accepted connections only when the listening socket's
    # proto says TCP (the default 0 does not), and without it every small response waits ~40 ms for delayed ACKs
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as e:
        sock.close()
        raise OSError(e.errno, f"cannot bind HTTP on {host}:{port}: {e.strerror}") from None
    sock.listen(128)
    return sock


def serve_http(app, host: str, port: int, *, stop: threading.Event | None = None,
               on_ready: Callable[[str], None] | None = None, ws_max_size: int = 64 << 20) -> int:
    """Serve ``app`` until SIGTERM / SIGINT or ``stop`` is set; prints ``READY http://HOST:PORT`` once bound
    (or calls ``on_ready(url)`` instead). Call from the main thread. Returns 0."""
    import uvicorn  # noqa: PLC0415 (kept out of import time for tools that only build apps)

    sock = bind_socket(host, port)
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="off", ws_max_size=ws_max_size,
                                           timeout_graceful_shutdown=3))
    stop = stop or threading.Event()
    # uvicorn installs its own handlers while it runs and re-raises the signal to the ones found before it
    # started: these set ``stop`` so the re-raise is harmless and the caller's cleanup runs before exit 0.
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    signal.signal(signal.SIGINT, lambda *a: stop.set())

    def watch() -> None:
        stop.wait()
        server.should_exit = True

    threading.Thread(target=watch, name="http-stop", daemon=True).start()
    url = f"http://{host}:{sock.getsockname()[1]}"
    if on_ready is not None:
        on_ready(url)
    else:
        print(f"READY {url}", flush=True)
    try:
        server.run(sockets=[sock])
    finally:
        stop.set()
        sock.close()
    return 0

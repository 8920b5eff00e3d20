"""A zenoh session that a service can start without: opened in the background with backoff while the service
already serves (HTTP, its control loop), so a missing router is a state to report, not a crash.

    with BusConnection(BusSettings(), keys, service="inference", instance=inst, on_connect=start_node) as bus:
        ...                       # serve HTTP; bus.state is "connecting" until the router answers
    # on_connect(session, stack) runs once, on the connection thread, when the session opens; it enters what it
    # declares (subscribers, nodes) into ``stack``, which is closed before the session at exit.

A zenoh client session opens only when a router answers; once open it reconnects by itself after the router
restarts, re-declaring its subscribers, publishers, queryables and liveliness tokens, so ``on_connect`` runs once.
``state`` is "connected" while a router (client mode) or any router/peer (peer mode) is reachable, else
"connecting".
"""

from __future__ import annotations

import contextlib
import logging
import threading
from typing import Callable

import zenoh

from shared.bus.liveliness import declare_alive
from shared.bus.settings import BusSettings, zenoh_config
from shared.keys import Keys

log = logging.getLogger("ew2d.bus")
OnConnect = Callable[[zenoh.Session, contextlib.ExitStack], None]


class BusConnection:
    def __init__(self, settings: BusSettings | None = None, keys: Keys | None = None, *, service: str,
                 instance: str, on_connect: OnConnect | None = None, backoff_initial_s: float = 0.25,
                 backoff_max_s: float = 5.0, declare_token: bool = True):
        self.settings, self.keys = settings or BusSettings(), keys or Keys.from_env()
        self.service, self.instance, self.on_connect = service, instance, on_connect
        self.backoff_initial_s, self.backoff_max_s = backoff_initial_s, backoff_max_s
        self.declare_token = declare_token  # False when on_connect declares its own (robot_runtime.node does)
        self.session: zenoh.Session | None = None
        self.attempts = 0
        self.last_error = ""
        self.connected = threading.Event()  # set once the session is open and on_connect has run
        self._stack = contextlib.ExitStack()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "BusConnection":
        self._thread = threading.Thread(target=self._run, name=f"bus-{self.service}", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        delay = self.backoff_initial_s
        while not self._stop.is_set():
            self.attempts += 1
            try:
                session = zenoh.open(zenoh_config(self.settings))
            except Exception as e:  # no router yet (or a bad endpoint): report it and retry with backoff
                self.last_error = _short(e)
                if self.attempts == 1 or self.attempts % 20 == 0:
                    log.warning("%s: bus not reachable (%s); retrying every <= %.1f s", self.service,
                                self.last_error, self.backoff_max_s)
                self._stop.wait(delay)
                delay = min(delay * 2, self.backoff_max_s)
                continue
            with self._lock:
                if self._stop.is_set():
                    session.close()
                    return
                self.session = session
                try:
                    if self.declare_token:
                        token = declare_alive(session, self.keys, self.service, self.instance)
                        self._stack.callback(token.undeclare)
                    if self.on_connect is not None:
                        self.on_connect(session, self._stack)
                except Exception as e:
                    self.last_error = f"on_connect failed: {_short(e)}"
                    log.exception("%s: setting up the bus side failed; HTTP keeps serving", self.service)
                    return
            log.info("%s: bus connected after %d attempt(s)", self.service, self.attempts)
            self.connected.set()
            return

    @property
    def state(self) -> str:
        """"connected" | "connecting" (no router/peer reachable now, or not opened yet)."""
        s = self.session
        if s is None or not self.connected.is_set():
            return "connecting"
        if self.settings.mode == "router":
            return "connected"
        try:
            linked = bool(list(s.info.routers_zid())) or (self.settings.mode == "peer" and bool(list(s.info.peers_zid())))
        except Exception:  # a closing session
            return "connecting"
        return "connected" if linked else "connecting"

    def wait(self, timeout: float | None = None) -> bool:
        """Block until connected (True) or ``timeout`` s pass (False)."""
        return self.connected.wait(timeout)

    def describe(self) -> dict:
        return {"bus": self.state, "attempts": self.attempts, "last_error": self.last_error}

    def close(self) -> None:
        self._stop.set()
        with self._lock:  # waits for an on_connect in progress
            self._stack.close()
            if self.session is not None:
                try:
                    self.session.close()
                except Exception as e:  # already closed
                    log.debug("closing the session: %r", e)
                self.session = None
        if self._thread is not None:
            self._thread.join(5.0)

    def __enter__(self) -> "BusConnection":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def _short(e: Exception) -> str:
    """zenoh's error text without the Rust source location."""
    text = str(e).splitlines()[0] if str(e) else type(e).__name__
    return text.split(" at /")[0].strip()


"""Request/reply over zenoh queryables, with msgpack maps as payloads (arrays allowed, never pickle).

A handler returns a dict; if it raises, the caller receives ``{"error": "..."}`` and the service keeps serving.
"""

from __future__ import annotations

import logging
from typing import Any, Callable

import zenoh

from shared import codec
from shared.errors import DecodeError
from shared.kit import RateLimitedLog

log = logging.getLogger("ew2d.bus")


def serve(session: zenoh.Session, key: str, handler: Callable[[dict], dict]) -> zenoh.Queryable:
    """Declare a queryable that answers ``handler(request_dict)``; failed queries are logged rate-limited (the
    first few, then every 100th), so a flood of bad requests does not flood the log."""
    log_failed = RateLimitedLog(log)

    def on_query(query: zenoh.Query) -> None:
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            req = codec.unpack(raw) if raw else {}
            if not isinstance(req, dict):
                raise DecodeError("payload", "request must be a map", type(req).__name__)
            reply = handler(req)
        except Exception as e:  # reported to the caller, never raised into zenoh
            log_failed(logging.WARNING, "query on %s failed: %s", key, e)
            reply = {"error": f"{type(e).__name__}: {e}"}
        try:
            query.reply(query.key_expr, codec.packb(reply))
        finally:
            query.drop()  # zenoh finalises a query only when it is dropped; a lingering reference would stall it

    return session.declare_queryable(key, on_query)


class QueryError(RuntimeError):
    pass


def request(session: zenoh.Session, key: str, payload: dict[str, Any] | None = None, timeout: float = 5.0) -> dict:
    """Send one query and return the first reply as a dict; raises QueryError on error replies or no reply."""
    for reply in session.get(key, payload=codec.packb(payload or {}), timeout=timeout):
        if reply.ok is None:
            raise QueryError(f"{key}: error reply {reply.err.payload.to_bytes()!r}")
        out = codec.unpack(reply.ok.payload.to_bytes())
        if isinstance(out, dict) and "error" in out:
            raise QueryError(f"{key}: {out['error']}")
        return out
    raise QueryError(f"{key}: no reply within {timeout} s (is the service running?)")

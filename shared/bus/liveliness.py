"""Liveliness tokens: one per running service instance, at ``{prefix}/alive/{service}/{instance}``."""

from __future__ import annotations

import contextlib
import logging
from typing import Callable, Iterator

import zenoh

from shared.keys import Keys

log = logging.getLogger("ew2d.bus")


def declare_alive(session: zenoh.Session, keys: Keys, service: str, instance: str) -> zenoh.LivelinessToken:
    """Declare this process alive; the token disappears when it is undeclared or the process dies."""
    return session.liveliness().declare_token(keys.alive(service, instance))


def alive_services(session: zenoh.Session, keys: Keys, timeout: float = 1.0) -> list[tuple[str, str]]:
    """(service, instance) of every live token reachable now."""
    out = []
    for reply in session.liveliness().get(keys.all_alive(), timeout=timeout):
        if reply.ok is not None:
            try:
                out.append(keys.alive_parts(str(reply.ok.key_expr)))
            except ValueError:
                log.warning("ignoring odd liveliness key %s", reply.ok.key_expr)
    return sorted(set(out))


def watch_alive(session: zenoh.Session, keys: Keys, callback: Callable[[str, str, bool], None]):
    """Call ``callback(service, instance, alive)`` as tokens appear and vanish (current ones included)."""

    def on_sample(sample: zenoh.Sample) -> None:
        try:
            service, instance = keys.alive_parts(str(sample.key_expr))
            callback(service, instance, sample.kind == zenoh.SampleKind.PUT)
        except Exception as e:
            log.warning("liveliness callback failed for %s: %r", sample.key_expr, e)

    return session.liveliness().declare_subscriber(keys.all_alive(), on_sample, history=True)


@contextlib.contextmanager
def alive(session: zenoh.Session, keys: Keys, service: str, instance: str) -> Iterator[zenoh.LivelinessToken]:
    """``with alive(session, keys, "robot_sim", "robot0"):`` -- the token lives exactly as long as the block."""
    token = declare_alive(session, keys, service, instance)
    try:
        yield token
    finally:
        token.undeclare()

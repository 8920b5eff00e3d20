"""Zenoh bus helpers: sessions from settings, typed publishers/subscribers, liveliness, an embedded router."""

from shared.bus.connection import BusConnection
from shared.bus.liveliness import alive, alive_services, declare_alive, watch_alive
from shared.bus.pubsub import LatestSubscriber, Publisher, Subscriber, SubscriberStats
from shared.bus.query import request, serve
from shared.bus.router import EmbeddedRouter
from shared.bus.settings import BusSettings, open_session, zenoh_config

__all__ = [
    "BusConnection",
    "BusSettings",
    "alive",
    "EmbeddedRouter",
    "LatestSubscriber",
    "Publisher",
    "Subscriber",
    "SubscriberStats",
    "alive_services",
    "declare_alive",
    "open_session",
    "request",
    "serve",
    "watch_alive",
    "zenoh_config",
]

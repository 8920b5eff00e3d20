"""The service kit, transport-free parts (no fastapi, uvicorn or torch at import): the id and comma-list types,
settings from env vars plus generated command-line flags, a rate-limited logger and the API-key check.

The HTTP parts (``serve_http``, the FastAPI auth dependency) are in ``services.kit``; the torch device selection
is ``training.device.select_device``; the bus connection that tolerates a missing router is
``shared.bus.BusConnection``.
"""

from shared.kit.auth import authorized
from shared.kit.ratelog import RateLimitedLog
from shared.kit.settings import parse_settings
from shared.kit.types import ID_PATTERN, CommaList, Identifier, default_instance, split_list

__all__ = [
    "ID_PATTERN",
    "CommaList",
    "Identifier",
    "RateLimitedLog",
    "authorized",
    "default_instance",
    "parse_settings",
    "split_list",
]

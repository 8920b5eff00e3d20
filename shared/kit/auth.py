"""The API-key check every HTTP route and websocket handshake uses (the FastAPI dependency is in services.kit)."""

from __future__ import annotations

import hmac

SCHEMES = ("api-key", "bearer")
REFUSED = "authorization: missing or wrong API key (send 'Authorization: Api-Key <key>' or 'Bearer <key>')"


def authorized(header: str | None, api_key: str | None) -> bool:
    """True when no key is configured, or ``header`` is ``Api-Key <key>`` / ``Bearer <key>`` with the right key."""
    if not api_key:
        return True
    if not header or " " not in header.strip():
        return False
    scheme, _, token = header.strip().partition(" ")
    return scheme.lower() in SCHEMES and hmac.compare_digest(token.strip().encode(), api_key.encode())

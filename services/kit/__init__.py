"""The service kit, HTTP parts (FastAPI / uvicorn): ``serve_http`` with a pre-bound socket and the READY line,
and the one API-key dependency for HTTP routes and websocket handshakes. The transport-free parts are in
``shared.kit``. A library, not a service: every service (and a real robot driver service) imports it."""

from services.kit.auth import api_key_dependency, websocket_authorized
from services.kit.http import bind_socket, serve_http

__all__ = ["api_key_dependency", "bind_socket", "serve_http", "websocket_authorized"]

"""The service kit, HTTP parts (FastAPI / uvicorn): ``serve_http`` with a pre-bound socket and the READY line,
the one API-key dependency for HTTP routes and websocket handshakes, the control-plane dependency (routes that
change what drives the robot stay off without a key) and the request-size limit. The transport-free parts are in
``shared.kit``. A library, not a service: every service (and a real robot driver service) imports it."""

from services.kit.auth import api_key_dependency, control_plane_dependency, websocket_authorized
from services.kit.http import bind_socket, serve_http
from services.kit.limits import BodyLimit

__all__ = ["BodyLimit", "api_key_dependency", "bind_socket", "control_plane_dependency", "serve_http",
           "websocket_authorized"]

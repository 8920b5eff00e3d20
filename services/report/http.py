"""Small HTTP client helpers (stdlib only) for the run report: JSON calls and one multipart POST."""

from __future__ import annotations

import json
import urllib.error
import urllib.request
import uuid


class HttpError(RuntimeError):
    def __init__(self, url: str, status: int, detail: str):
        super().__init__(f"{url}: HTTP {status}: {detail}")
        self.status, self.detail = status, detail


def _detail(e: urllib.error.HTTPError) -> str:
    body = e.read().decode("utf-8", "replace")
    try:
        return str(json.loads(body).get("detail", body))
    except (ValueError, AttributeError):
        return body[:300]


def call_json(url: str, method: str = "GET", timeout: float = 10.0) -> dict:
    """The JSON answer of ``method url`` (an empty POST body); HttpError naming the service's ``detail``."""
    req = urllib.request.Request(url, method=method, data=b"" if method == "POST" else None)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return json.loads(r.read())
    except urllib.error.HTTPError as e:
        raise HttpError(url, e.code, _detail(e)) from None


def post_multipart(url: str, files: dict[str, tuple[str, bytes, str]], fields: dict[str, str],
                   timeout: float = 60.0) -> tuple[bytes, dict[str, str]]:
    """POST ``files`` ({name: (filename, bytes, content type)}) and ``fields`` as multipart/form-data; the body
    and the headers of the answer."""
    boundary = uuid.uuid4().hex
    parts = []
    for name, value in fields.items():
        parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n{value}\r\n'.encode())
    for name, (filename, data, ctype) in files.items():
        parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"; filename="{filename}"\r\n'
                     f"Content-Type: {ctype}\r\n\r\n".encode() + data + b"\r\n")
    body = b"".join(parts) + f"--{boundary}--\r\n".encode()
    req = urllib.request.Request(url, data=body, method="POST",
                                 headers={"Content-Type": f"multipart/form-data; boundary={boundary}"})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.read(), dict(r.headers.items())
    except urllib.error.HTTPError as e:
        raise HttpError(url, e.code, _detail(e)) from None

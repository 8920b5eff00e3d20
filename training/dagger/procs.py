"""HTTP calls of the DAgger process loop (its child processes: ``training.processes``)."""

from __future__ import annotations

import json
import urllib.error
import urllib.request


def http(url: str, method: str = "GET", timeout: float = 5.0) -> tuple[int, dict]:
    req = urllib.request.Request(url, method=method, data=b"" if method == "POST" else None)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"{}")



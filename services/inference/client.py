"""A remote Policy: ``HttpPolicy(url)`` implements the Policy interface by POSTing to a running server's
``/v1/act`` (msgpack), so a client, an evaluator, or another server (a proxy / recorder in front of a GPU box) can
use a remote model exactly like a local one.

    policy = HttpPolicy("http://gpu-box:8000", api_key="...")
    chunk = policy.infer(obs)          # ActionChunk
"""

from __future__ import annotations

from typing import Any

import httpx

from shared import codec
from shared.errors import DecodeError
from shared.messages import ActionChunk, Observation
from services.inference.policy import ObservationError


class HttpPolicy:
    def __init__(self, url: str, *, api_key: str | None = None, timeout: float = 10.0, image_format: str = "jpeg"):
        headers = {"authorization": f"Api-Key {api_key}"} if api_key else {}
        self._http = httpx.Client(base_url=url.rstrip("/"), headers=headers, timeout=timeout)
        self.image_format = image_format
        r = self._http.get("/v1/metadata")
        r.raise_for_status()
        self.metadata: dict[str, Any] = {**r.json(), "remote": url}

    def infer(self, obs: Observation) -> ActionChunk:
        r = self._http.post("/v1/act", content=codec.encode(obs, image_format=self.image_format),
                            headers={"content-type": "application/msgpack"})
        if r.status_code == 422:  # the server named the bad field: keep it a bad-input error here too
            detail = r.json().get("detail", "")
            field, _, problem = str(detail).partition(": ")
            raise ObservationError(field or "observation", problem or str(detail))
        if r.status_code != 200:
            raise RuntimeError(f"policy server answered {r.status_code}: {r.text[:500]}")
        try:
            return codec.decode(r.content, ActionChunk)
        except DecodeError as e:
            raise RuntimeError(f"policy server sent a bad chunk: {e}") from None

    def reset(self) -> None:
        self._http.post("/v1/reset").raise_for_status()

    def close(self) -> None:
        self._http.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

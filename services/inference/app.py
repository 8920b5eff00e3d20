"""HTTP + websocket adapter (FastAPI) over a PolicyHost. Thin: decode, call the host, encode.

    GET  /healthz            liveness (no auth)
    GET  /metrics            Prometheus text (no auth)
    GET  /v1/metadata        the policy's metadata
    POST /v1/act             Observation (msgpack: Content-Type application/msgpack, or JSON) -> ActionChunk
                             (msgpack when the request was msgpack or Accept asks for it, JSON otherwise)
    POST /v1/checkpoint      {"path": "..."}: load a checkpoint and swap it in without a restart
    POST /v1/reset           policy.reset()
    WS   /  and  /ws         the openpi-client websocket protocol (see ``openpi_wire``)

With ``api_key`` set, every route but /healthz and /metrics needs ``Authorization: Api-Key <key>`` (or
``Bearer <key>``); a websocket without it is refused at the handshake (HTTP 403).
"""

from __future__ import annotations

import hmac
import logging
import time
from pathlib import Path
from typing import Any

from anyio import to_thread
from fastapi import FastAPI, HTTPException, Request, Response, WebSocket, WebSocketDisconnect
from pydantic import BaseModel, ValidationError

from shared import codec
from shared.errors import DecodeError
from shared.messages import ActionChunk, Observation
from services.inference.host import PolicyHost
from services.inference.openpi_wire import observation_from_dict, response_dict
from services.inference.policy import ObservationError

log = logging.getLogger("ew2d.inference.http")
MSGPACK_TYPES = ("application/msgpack", "application/x-msgpack", "application/vnd.msgpack")


def pack(obj: Any) -> bytes:
    return codec.packb(obj)


class CheckpointRequest(BaseModel):
    path: str


def _authorized(header: str | None, api_key: str | None) -> bool:
    if not api_key:
        return True
    if not header or " " not in header:
        return False
    scheme, _, token = header.partition(" ")
    return scheme.lower() in ("api-key", "bearer") and hmac.compare_digest(token.strip(), api_key)


def _decode_observation(body: bytes, content_type: str) -> Observation:
    if content_type in MSGPACK_TYPES:
        return codec.decode(body, Observation)
    try:
        return Observation.model_validate_json(body)
    except ValidationError as e:
        err = e.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or "body"
        raise DecodeError(field, err["msg"]) from None


def create_app(host: PolicyHost, *, api_key: str | None = None, checkpoint_root: Path | None = None) -> FastAPI:
    app = FastAPI(title="EgoWild2Dex inference", version="1")

    def auth(request: Request) -> None:
        if not _authorized(request.headers.get("authorization"), api_key):
            raise HTTPException(401, detail="authorization: missing or wrong API key (Authorization: Api-Key <key>)")

    @app.get("/healthz")
    def healthz() -> dict:
        md = host.metadata
        return {"status": "ok", "policy_id": md.get("policy_id"), "trained": md.get("trained")}

    @app.get("/metrics")
    def metrics() -> Response:
        return Response(host.metrics.render(), media_type="text/plain; version=0.0.4")

    @app.get("/v1/metadata")
    def metadata(request: Request) -> dict:
        auth(request)
        return host.metadata

    @app.post("/v1/act")
    async def act(request: Request) -> Response:
        t0 = time.perf_counter()
        auth(request)
        ctype = request.headers.get("content-type", "application/json").split(";")[0].strip().lower()
        if ctype not in MSGPACK_TYPES and ctype != "application/json":
            raise HTTPException(415, detail=f"content-type: {ctype!r} unsupported; use application/msgpack or "
                                            "application/json")
        as_msgpack = ctype in MSGPACK_TYPES or any(t in request.headers.get("accept", "") for t in MSGPACK_TYPES)
        body = await request.body()

        def work() -> tuple[bytes, ActionChunk, float]:
            obs = _decode_observation(body, ctype)
            chunk, infer_s = host.act(obs, "http")
            data = codec.encode(chunk) if as_msgpack else chunk.model_dump_json(by_alias=True).encode()
            return data, chunk, infer_s

        try:
            data, chunk, infer_s = await to_thread.run_sync(work)
        except ObservationError as e:
            raise HTTPException(422, detail=str(e)) from None
        except DecodeError as e:
            host.bad_input("http")
            raise HTTPException(422, detail=str(e)) from None
        except Exception as e:
            log.exception("inference failed")
            raise HTTPException(500, detail=f"inference failed: {type(e).__name__}: {e}") from None
        host.finished("http", time.perf_counter() - t0, chunk.obs_stamp_ns)
        return Response(data, media_type=MSGPACK_TYPES[0] if as_msgpack else "application/json",
                        headers={"x-infer-ms": f"{infer_s * 1e3:.3f}"})

    @app.post("/v1/checkpoint")
    async def swap_checkpoint(req: CheckpointRequest, request: Request) -> dict:
        auth(request)
        path = Path(req.path).expanduser().resolve()
        if checkpoint_root is not None and not path.is_relative_to(Path(checkpoint_root).resolve()):
            raise HTTPException(403, detail=f"path: outside the allowed checkpoint root {checkpoint_root}")
        try:
            return await to_thread.run_sync(host.load, str(path))
        except (ValueError, OSError) as e:  # CheckpointError is a ValueError
            raise HTTPException(400, detail=f"path: {e}") from None

    @app.post("/v1/reset")
    def reset(request: Request) -> dict:
        auth(request)
        host.reset()
        return {"status": "ok"}

    async def openpi_ws(ws: WebSocket) -> None:
        if not _authorized(ws.headers.get("authorization"), api_key):
            await ws.close(code=1008, reason="missing or wrong API key")
            return
        await ws.accept()
        await ws.send_bytes(pack(host.metadata))
        prev_total: float | None = None
        while True:
            try:
                msg = await ws.receive()
            except WebSocketDisconnect:
                return
            if msg["type"] == "websocket.disconnect":
                return
            t0 = time.perf_counter()
            data = msg.get("bytes")
            if data is None:
                await ws.send_text("bad observation: frames must be binary msgpack maps")
                continue

            def work(data=data, prev=prev_total) -> tuple[bytes, ActionChunk]:
                try:
                    obs = observation_from_dict(codec.unpack(data))
                except DecodeError:
                    host.bad_input("websocket")
                    raise
                chunk, infer_s = host.act(obs, "websocket")
                return pack(response_dict(chunk, infer_s, prev)), chunk

            try:
                out, chunk = await to_thread.run_sync(work)
            except DecodeError as e:
                await ws.send_text(f"bad observation: {e}")
                continue
            except Exception as e:
                log.exception("websocket inference failed")
                await ws.send_text(f"inference failed: {type(e).__name__}: {e}")
                continue
            await ws.send_bytes(out)
            prev_total = time.perf_counter() - t0
            host.finished("websocket", prev_total, chunk.obs_stamp_ns)

    app.add_api_websocket_route("/", openpi_ws)
    app.add_api_websocket_route("/ws", openpi_ws)
    return app

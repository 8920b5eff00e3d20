"""HTTP + websocket adapter (FastAPI) over a PolicyHost. Thin: decode, call the host, encode.

    GET  /healthz            liveness and the bus state (no auth)
    GET  /metrics            Prometheus text (no auth)
    GET  /v1/metadata        the policy's metadata
    POST /v1/act             an observation -> ActionChunk. Body: JSON (default) or msgpack (Content-Type
                             application/msgpack); either the plain openpi keys (``state``, ``images``, ``prompt``,
                             ...: see ``openpi_wire``) or a full ``Observation`` (it has a "header"). Answer: msgpack
                             when the request was msgpack or Accept asks for it, JSON otherwise; 422 naming the field
    POST /v1/checkpoint      {"path": "..."}: load a checkpoint under the checkpoint root and swap it in without a
                             restart (control plane)
    POST /v1/reset           policy.reset() (control plane)
    WS   /  and  /ws         the openpi-client websocket protocol (``openpi_wire.OpenpiSession``; ``ws_server``
                             serves the same on its own port, with less overhead per frame)

With ``api_key`` set, every route but /healthz and /metrics needs ``Authorization: Api-Key <key>`` (or
``Bearer <key>``); a websocket without it is refused at the handshake (HTTP 403). The control plane (checkpoint
swap, reset: what drives the robot) is off (403) without a key. A swap only loads files under the checkpoint root
(403 naming ``path`` otherwise, whether or not the file exists: no probing of the file system). Request bodies over
``max_body_bytes`` get 413 before they are read into memory.

A request is decoded, validated, answered and encoded in one piece of work, run on the event loop when the host's
policy is quick (``PolicyHost.quick``) and the payload small, on a worker thread otherwise.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Annotated, Any, Callable

from anyio import to_thread
from fastapi import APIRouter, Depends, FastAPI, HTTPException, Request, Response, WebSocket
from pydantic import BaseModel

from shared import codec
from shared.errors import DecodeError
from shared.messages import ActionChunk
from services.inference.host import INLINE_MAX_BYTES, PolicyHost
from services.inference.openpi_wire import OpenpiSession, decode_body
from services.kit import BodyLimit, api_key_dependency, control_plane_dependency, websocket_authorized

log = logging.getLogger("ew2d.inference.http")
MSGPACK_TYPES = ("application/msgpack", "application/x-msgpack", "application/vnd.msgpack")
INLINE_MAX_JSON_BYTES = 64 << 10  # JSON parses ~100x slower than msgpack
MAX_BODY_BYTES = 16 << 20  # three 480x640 raw images as msgpack are ~2.8 MB; as JSON lists ~12 MB


def _host(request: Request) -> PolicyHost:
    return request.app.state.host


def _ws_host(ws: WebSocket) -> PolicyHost:
    return ws.app.state.host


Host = Annotated[PolicyHost, Depends(_host)]


class CheckpointRequest(BaseModel):
    path: str


async def run_work(host: PolicyHost, work: Callable[[], Any], small: bool) -> Any:
    """``work()`` on the event loop for a quick policy and a small payload, else on a worker thread."""
    if small and host.quick:
        return work()
    return await to_thread.run_sync(work)


# ------------------------------------------------------------------------------------------------ no auth
health = APIRouter()


@health.get("/healthz")
def healthz(request: Request, host: Host) -> dict:
    md, bus_state = host.metadata, request.app.state.bus_state
    return {"status": "ok", "policy_id": md.get("policy_id"), "trained": md.get("trained"),
            "bus": bus_state() if bus_state is not None else "disabled"}


@health.get("/metrics")
def metrics(host: Host) -> Response:
    return Response(host.metrics.render(), media_type="text/plain; version=0.0.4")


# ------------------------------------------------------------------------------------------------ /v1 (auth)
v1 = APIRouter(prefix="/v1")


@v1.get("/metadata")
def metadata(host: Host) -> dict:
    return host.metadata


@v1.post("/act")
async def act(request: Request, host: Host) -> Response:
    t0 = time.perf_counter()
    ctype = request.headers.get("content-type", "application/json").split(";")[0].strip().lower()
    if ctype not in MSGPACK_TYPES and ctype != "application/json":
        raise HTTPException(415, detail=f"content-type: {ctype!r} unsupported; use application/msgpack or "
                                        "application/json")
    fmt = "msgpack" if ctype in MSGPACK_TYPES else "json"
    as_msgpack = fmt == "msgpack" or any(t in request.headers.get("accept", "") for t in MSGPACK_TYPES)
    body = await request.body()
    small = len(body) <= (INLINE_MAX_BYTES if fmt == "msgpack" else INLINE_MAX_JSON_BYTES)

    def work() -> tuple[bytes, ActionChunk, float]:
        try:
            obs = decode_body(body, fmt)
        except DecodeError:
            host.bad_input("http")
            raise
        chunk, infer_s = host.act(obs, "http")  # counts its own bad_input / error outcomes
        data = codec.encode(chunk) if as_msgpack else chunk.model_dump_json(by_alias=True).encode()
        return data, chunk, infer_s

    try:
        data, chunk, infer_s = await run_work(host, work, small)
    except DecodeError as e:
        raise HTTPException(422, detail=str(e)) from None
    except Exception as e:
        log.exception("inference failed")
        raise HTTPException(500, detail=f"inference failed: {type(e).__name__}: {e}") from None
    host.finished("http", time.perf_counter() - t0, chunk.obs_stamp_ns)
    return Response(data, media_type=MSGPACK_TYPES[0] if as_msgpack else "application/json",
                    headers={"x-infer-ms": f"{infer_s * 1e3:.3f}"})


control = APIRouter(prefix="/v1")


@control.post("/checkpoint")
async def swap_checkpoint(req: CheckpointRequest, request: Request, host: Host) -> dict:
    root = request.app.state.checkpoint_root
    if root is None:
        raise HTTPException(403, detail="path: runtime swaps are off: no checkpoint root (--checkpoint-root, or "
                                        "the folder of --checkpoint)")
    try:
        path = Path(req.path).expanduser().resolve()
    except (ValueError, RuntimeError, OSError) as e:  # a NUL byte; "~user" with no such user; a loop of links
        raise HTTPException(422, detail=f"path: not a usable file path ({e})") from None
    if not path.is_relative_to(Path(root).resolve()):
        raise HTTPException(403, detail=f"path: outside the allowed checkpoint root {root}")
    try:
        return await to_thread.run_sync(host.load, str(path))
    except (ValueError, OSError) as e:  # CheckpointError is a ValueError
        raise HTTPException(400, detail=f"path: {e}") from None
    except RuntimeError as e:  # a host built without a loader (a library server): "no checkpoint loader"
        raise HTTPException(409, detail=f"path: runtime swaps are off: {e}") from None


@control.post("/reset")
def reset(host: Host) -> dict:
    host.reset()
    return {"status": "ok"}


# ------------------------------------------------------------------------------------------------ websocket
openpi = APIRouter()


@openpi.websocket("/")
@openpi.websocket("/ws")
async def openpi_ws(ws: WebSocket, host: Annotated[PolicyHost, Depends(_ws_host)]) -> None:
    """The openpi protocol on the HTTP port (``ws_server`` serves it faster on its own port): the same session."""
    if not websocket_authorized(ws, ws.app.state.api_key):
        await ws.close(code=1008, reason="missing or wrong API key")
        return
    await ws.accept()
    session = OpenpiSession(host)
    await ws.send_bytes(session.hello())
    while True:
        msg = await ws.receive()
        if msg["type"] == "websocket.disconnect":
            return
        t0 = time.perf_counter()
        frame = msg.get("bytes")
        if frame is None:
            frame = msg.get("text") or ""
        if session.inline(len(frame)):
            reply, chunk, held = session.answer(frame)
        else:
            reply, chunk, held = await to_thread.run_sync(session.answer, frame)
        await (ws.send_bytes(reply) if chunk is not None else ws.send_text(reply))
        session.sent(chunk, t0)
        del msg, frame, held  # free the frame's buffers while the client reads the reply, not after its next frame


def create_app(host: PolicyHost, *, api_key: str | None = None, checkpoint_root: Path | None = None,
               bus_state: Callable[[], str] | None = None, max_body_bytes: int = MAX_BODY_BYTES) -> FastAPI:
    """The app over ``host``; ``bus_state()`` ("connected" | "connecting") is reported by /healthz (none:
    "disabled"). ``checkpoint_root`` None: no runtime swaps."""
    app = FastAPI(title="EgoWild2Dex inference", version="1",
                  openapi_url=None if api_key else "/openapi.json")  # with a key: no open schema or docs
    app.state.host, app.state.api_key = host, api_key
    app.state.checkpoint_root, app.state.bus_state = checkpoint_root, bus_state
    app.include_router(health)
    app.include_router(v1, dependencies=[Depends(api_key_dependency(api_key))])
    app.include_router(control, dependencies=[Depends(control_plane_dependency(api_key))])
    app.include_router(openpi)
    app.add_middleware(BodyLimit, limit=max_body_bytes)
    return app

"""HTTP adapter (FastAPI) over an ``AlignmentEngine``. Thin: read the form, call the engine, encode.

    POST /v1/homography        multipart: image, [robot_image], [task], [model] -> both 3x3 pixel homographies,
                               the normalized T, coverage, model id, latency
    POST /v1/homography/batch  multipart: images (1..max_batch), [robot_images: one shared or one per image],
                               [task], [model] -> {"results": [...]} in one batched forward pass
    POST /v1/align             multipart: image, [robot_image], [task], [model], [format png|jpeg], [fill none|reference]
                               (reference: the robot view where the warp leaves no pixel, eq. (4)) -> the aligned
                               image (paper eq. (5) = eq. (14), Appendix A: Warp(M_T * I_ego; T^-1)) at the input's resolution
    GET  /v1/models            the loaded models
    GET  /healthz, /metrics    liveness, Prometheus text (no auth)

Every error is a 4xx/5xx JSON ``{"detail": "field: problem"}``. With ``api_key`` set, /v1/* needs
``Authorization: Bearer <key>`` (or ``Api-Key <key>``); /healthz reports the bus (connected | connecting | disabled).
"""

from __future__ import annotations

import time
from typing import Callable

from fastapi import APIRouter, Depends, FastAPI, File, Form, Request, Response, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Gauge, Histogram, generate_latest

from services.alignment.engine import AlignmentEngine, RequestError
from services.kit import BodyLimit, api_key_dependency


def create_app(engine: AlignmentEngine, *, api_key: str | None = None, max_body_bytes: int = 32 << 20,
               jpeg_quality: int = 90, bus_state: Callable[[], str] | None = None) -> FastAPI:
    """The app; ``bus_state`` (e.g. ``BusConnection.state``) is reported by /healthz as ``"bus"``."""
    app = FastAPI(title="EgoWild2Dex alignment (GeoFormer)", version="1",
                  openapi_url=None if api_key else "/openapi.json")  # with a key: no open schema or docs
    v1 = APIRouter(prefix="/v1", dependencies=[Depends(api_key_dependency(api_key))])
    registry = CollectorRegistry()
    requests = Counter("ew2d_align_requests", "HTTP requests", ["route", "status"], registry=registry)
    infer = Histogram("ew2d_align_inference_seconds", "GeoFormer inference time", ["route"], registry=registry,
                      buckets=(.005, .01, .02, .035, .05, .075, .1, .2, .5, 1, 2, 5))
    Gauge("ew2d_align_models_loaded", "loaded models", registry=registry).set_function(lambda: len(engine.models))

    @app.middleware("http")
    async def count(request: Request, call_next):
        response = await call_next(request)
        route = request.scope.get("route")
        requests.labels(getattr(route, "path", "unmatched"), str(response.status_code)).inc()
        return response

    @app.exception_handler(RequestError)
    async def request_error(_: Request, e: RequestError):
        return JSONResponse({"detail": str(e)}, status_code=e.status)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, e: RequestValidationError):
        ctype = request.headers.get("content-type", "")
        if request.method == "POST" and not ctype.startswith("multipart/form-data"):
            return JSONResponse({"detail": f"content-type: expected multipart/form-data, got {ctype or 'none'!r}"},
                                status_code=415)
        err = e.errors()[0]
        loc = [str(x) for x in err.get("loc", []) if x not in ("body", "query")]
        return JSONResponse({"detail": f"{'.'.join(loc) or 'request'}: {err.get('msg', 'invalid')}"}, 422)

    def read(upload: UploadFile | None, name: str):
        if upload is None:
            return None
        return engine.decode(upload.file.read(), name, upload.content_type)

    @app.get("/healthz")
    def healthz() -> dict:
        return {"status": "ok", "models": sorted(engine.models), "device": str(engine.device),
                "bus": bus_state() if bus_state is not None else "disabled"}

    @app.get("/metrics")
    def metrics() -> Response:
        return Response(generate_latest(registry), media_type=CONTENT_TYPE_LATEST)

    @v1.get("/models")
    def models() -> dict:
        return {"models": [s.describe() for s in engine.models.values()],
                "default": next(iter(engine.models), None)}

    @v1.post("/homography")
    def homography(image: UploadFile = File(...), robot_image: UploadFile | None = File(None),
                   task: str | None = Form(None), model: str | None = Form(None)) -> dict:
        served = engine.get(model)
        ego = read(image, "image")
        robot, source = engine.robot_view(served, read(robot_image, "robot_image"), task)
        T, ms = engine.homographies(served, [ego], [robot])
        infer.labels("/v1/homography").observe(ms / 1e3)
        return engine.describe(served, T[0], ego, source, ms) | {"task": task}

    @v1.post("/homography/batch")
    def homography_batch(images: list[UploadFile] = File(...), robot_images: list[UploadFile] | None = File(None),
                         task: str | None = Form(None), model: str | None = Form(None)) -> dict:
        served = engine.get(model)
        if len(images) > engine.max_batch:
            raise RequestError(413, "images", f"{len(images)} images exceed the batch limit {engine.max_batch}")
        egos = [read(f, f"images[{i}]") for i, f in enumerate(images)]
        robots_in = [read(f, f"robot_images[{i}]") for i, f in enumerate(robot_images or [])]
        if len(robots_in) not in (0, 1, len(egos)):
            raise RequestError(422, "robot_images", f"send none, one shared, or {len(egos)}; got {len(robots_in)}")
        picked = [engine.robot_view(served, robots_in[i] if len(robots_in) == len(egos) else
                                    (robots_in[0] if robots_in else None), task) for i in range(len(egos))]
        t0 = time.perf_counter()
        T, ms = engine.homographies(served, egos, [r for r, _ in picked])
        infer.labels("/v1/homography/batch").observe(time.perf_counter() - t0)
        results = [engine.describe(served, T[i], egos[i], picked[i][1], ms / len(egos)) | {"task": task}
                   for i in range(len(egos))]
        return {"model_id": served.model_id, "batch_latency_ms": ms, "results": results}

    @v1.post("/align")
    def align(image: UploadFile = File(...), robot_image: UploadFile | None = File(None),
              task: str | None = Form(None), model: str | None = Form(None),
              format: str = Form("png"), fill: str = Form("none")) -> Response:  # noqa: A002
        fmt = format.lower()
        if fmt not in ("png", "jpeg", "jpg"):
            raise RequestError(422, "format", f"must be 'png' or 'jpeg', got {format!r}")
        if fill not in ("none", "reference"):
            raise RequestError(422, "fill", f"must be 'none' or 'reference', got {fill!r}")
        served = engine.get(model)
        ego = read(image, "image")
        robot, source = engine.robot_view(served, read(robot_image, "robot_image"), task)
        body, ms, coverage = engine.align(served, ego, robot, "png" if fmt == "png" else "jpeg", jpeg_quality,
                                          fill=fill)
        infer.labels("/v1/align").observe(ms / 1e3)
        return Response(body, media_type="image/png" if fmt == "png" else "image/jpeg",
                        headers={"X-Model-Id": served.model_id, "X-Latency-Ms": f"{ms:.3f}",
                                 "X-Coverage": f"{coverage:.4f}", "X-Robot-View": source})

    app.include_router(v1)
    app.add_middleware(BodyLimit, limit=max_body_bytes)
    return app

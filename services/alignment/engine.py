"""The alignment service's logic, transport-free (no fastapi): model registry, upload validation and decoding,
robot-view selection, GeoFormer inference, results in the input's pixel coordinates.

Errors are ``RequestError(status, field, problem)``; the HTTP adapter turns them into ``{"detail": "field: problem"}``.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch

from shared.images import image_header_shape
from training.device import select_device
from training.geoformer.align_sources import view_at
from training.digest import file_digest
from training.geoformer.aligner import DEFAULT_CHECKPOINT, Aligner
from training.geoformer.warp import pixel_matrices, support_mask

DEFAULT_MODEL = DEFAULT_CHECKPOINT.stem  # the model that ships: <repo>/models/geoformer-default.safetensors
REPO_MODELS = DEFAULT_CHECKPOINT.parent
IMAGE_TYPES = ("application/octet-stream", "")
CONVENTION = ("pixel coordinates of the input image (x right, y down, pixel centres at integers); OpenCV forward "
              "maps: cv2.warpPerspective(robot, robot_to_ego, (w, h)) renders the robot view in the ego frame, "
              "cv2.warpPerspective(ego, ego_to_robot, (w, h)) aligns the ego frame to the robot view")


class RequestError(Exception):
    def __init__(self, status: int, field_name: str, problem: str):
        super().__init__(f"{field_name}: {problem}")
        self.status, self.field, self.problem = status, field_name, problem


# what /v1/models lifts out of a checkpoint's free-form meta (first key present wins); the full meta is there too
DESCRIBED_META = {"config_name": ("config_name", "config"), "training_data": ("training_data", "data"),
                  "iterations": ("iterations", "step"), "heldout_psnr": ("heldout_psnr", "held_out_psnr"),
                  "command": ("command",)}


@dataclass
class Served:
    model_id: str
    path: str
    aligner: Aligner
    size_bytes: int = 0
    sha256: str = ""
    lock: threading.Lock = field(default_factory=threading.Lock)

    def describe(self) -> dict:
        cfg, meta = self.aligner.cfg, self.aligner.meta
        lifted = {k: next((meta[n] for n in names if n in meta), None) for k, names in DESCRIBED_META.items()}
        return {"id": self.model_id, "path": self.path, "size_bytes": self.size_bytes, "sha256": self.sha256,
                **lifted, "input_size": [cfg.height, cfg.width], "num_steps": cfg.num_steps,
                "exp_terms": cfg.exp_terms, "device": str(self.aligner.device),
                "fused": self.aligner.engine is not None, "reference_tasks": sorted(self.aligner.references),
                "meta": meta}


class AlignmentEngine:
    def __init__(self, device: str = "auto", fused: bool = True, model_dir: Path = REPO_MODELS,
                 max_image_side: int = 4096, max_batch: int = 16):
        self.device, self.fused, self.model_dir = select_device(device), fused, Path(model_dir)
        self.max_image_side, self.max_batch = max_image_side, max_batch
        self.models: dict[str, Served] = {}

    # ------------------------------------------------------------------------------------------ models
    def resolve(self, spec: str) -> Path:
        path = Path(spec)
        if path.suffix != ".safetensors":
            path = self.model_dir / f"{spec}.safetensors"
        if not path.is_file():
            raise FileNotFoundError(f"checkpoint {spec!r}: no file {path}")
        return path

    def load(self, spec: str) -> str:
        path = self.resolve(spec)
        model_id = path.stem
        size, digest = file_digest(path)
        aligner = Aligner.from_checkpoint(path, self.device, self.fused)
        self.models[model_id] = Served(model_id, str(path.resolve()), aligner, size, digest)
        return model_id

    def get(self, model_id: str | None) -> Served:
        if not self.models:
            raise RequestError(503, "model", "no model loaded (the default models/geoformer-default.safetensors is "
                               "absent: start the service with --checkpoint)")
        if model_id in (None, ""):
            return next(iter(self.models.values()))
        if model_id not in self.models:
            raise RequestError(404, "model", f"unknown model {model_id!r}; available: {sorted(self.models)}")
        return self.models[model_id]

    # ------------------------------------------------------------------------------------------ inputs
    def decode(self, data: bytes, field_name: str, content_type: str | None) -> np.ndarray:
        ctype = (content_type or "").split(";")[0].strip().lower()
        if not (ctype.startswith("image/") or ctype in IMAGE_TYPES):
            raise RequestError(415, field_name, f"content type {ctype!r} is not an image (send image/png, image/jpeg)")
        if not data:
            raise RequestError(422, field_name, "empty upload")
        fmt = "png" if data[:8] == b"\x89PNG\r\n\x1a\n" else "jpeg" if data[:2] == b"\xff\xd8" else None
        shape = image_header_shape(data, fmt) if fmt else None
        if shape is not None:
            self._check_size(shape[0], shape[1], field_name)
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise RequestError(422, field_name, f"not a decodable image ({len(data)} bytes)")
        self._check_size(bgr.shape[0], bgr.shape[1], field_name)
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    def _check_size(self, h: int, w: int, field_name: str) -> None:
        if h < 1 or w < 1:
            raise RequestError(422, field_name, f"image has a zero dimension ({w}x{h})")
        if max(h, w) > self.max_image_side:
            raise RequestError(413, field_name, f"image {w}x{h} exceeds the {self.max_image_side}-pixel side limit")
        if min(h, w) < 8:
            raise RequestError(422, field_name, f"image {w}x{h} is too small (sides >= 8 pixels)")

    def robot_view(self, served: Served, robot: np.ndarray | None, task: str | None):
        if robot is not None:
            return robot, "upload"
        refs = served.aligner.references
        if task:
            if task not in refs:
                raise RequestError(422, "task", f"model {served.model_id!r} has no reference view for task {task!r}"
                                   f" (has: {sorted(refs)}); send robot_image")
            return refs[task], f"reference:{task}"
        if len(refs) == 1:
            (name, img), = refs.items()
            return img, f"reference:{name}"
        raise RequestError(422, "robot_image", f"required: send robot_image or a task (model {served.model_id!r} "
                           f"has reference views for {sorted(refs)})")

    # ------------------------------------------------------------------------------------------ inference
    def homographies(self, served: Served, egos: list[np.ndarray], robots: list) -> tuple[torch.Tensor, float]:
        if len(egos) > self.max_batch:
            raise RequestError(413, "images", f"{len(egos)} images exceed the batch limit {self.max_batch}")
        with served.lock:
            t0 = time.perf_counter()
            T = served.aligner.homographies(egos, robots)
            if T.is_cuda:
                torch.cuda.synchronize()
            return T, (time.perf_counter() - t0) * 1e3

    def describe(self, served: Served, T: torch.Tensor, ego: np.ndarray, source: str, latency_ms: float) -> dict:
        h, w = ego.shape[:2]
        mats = pixel_matrices(T[None].double(), h, w)
        cfg = served.aligner.cfg
        coverage = float(support_mask(T[None].float(), (cfg.height, cfg.width)).mean())
        return {"model_id": served.model_id, "width": w, "height": h, "robot_view": source,
                "robot_to_ego": mats["robot_to_ego"][0].tolist(), "ego_to_robot": mats["ego_to_robot"][0].tolist(),
                "normalized_T": T.double().tolist(), "coverage": coverage, "latency_ms": latency_ms,
                "convention": CONVENTION}

    def align(self, served: Served, ego: np.ndarray, robot, fmt: str, jpeg_quality: int = 90, fill: str = "none"):
        T, latency_ms = self.homographies(served, [ego], [robot])
        with served.lock:
            t0 = time.perf_counter()
            aligned = Aligner.apply(ego, T[:1])
            if fill == "reference":  # eq. (4)'s composite: the robot view where eq. (5) leaves no pixel
                aligned = Aligner.fill_many(aligned[None], T[:1].cpu(), view_at(robot, ego.shape[:2]))[0]
            latency_ms += (time.perf_counter() - t0) * 1e3
        bgr = cv2.cvtColor(aligned, cv2.COLOR_RGB2BGR)
        ok, buf = cv2.imencode(".png" if fmt == "png" else ".jpg", bgr,
                               [] if fmt == "png" else [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        if not ok:
            raise RequestError(500, "image", "encoding the aligned image failed")
        cfg = served.aligner.cfg
        coverage = float(support_mask(T[:1].float(), (cfg.height, cfg.width)).mean())
        return buf.tobytes(), latency_ms, coverage

"""Where dataset alignment gets its robot-to-ego warps T from: a local GeoFormer (``LocalWarps``) or a running
alignment service over HTTP (``RemoteWarps``, ``POST /v1/homography/batch``). Both take the encoded ego frames of
one episode batch plus their decoded pixels and return the normalized T (B, 3, 3) float32; the inverse alignment
of paper eq. (5) (= eq. (14), Appendix A) is then applied locally either way, so only the homographies travel.

The robot view each ego frame is paired with: ``robot`` (one image for every frame) when given, else the model's
reference view for the episode's task, else its only reference view. The remote service applies the same rule
(its ``robot_view``), so both sources give the same T for the same model.

``RemoteWarps`` uses the standard library's HTTP client (no extra dependency); a 4xx/5xx answer raises
``RemoteError`` with the service's ``detail`` text.
"""

from __future__ import annotations

import json
import urllib.error
import urllib.request
import uuid
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from training.geoformer.aligner import Aligner


@dataclass
class Frame:
    data: bytes          # the frame file as stored (JPEG or PNG)
    content_type: str    # image/jpeg | image/png
    rgb: np.ndarray      # decoded RGB uint8 (H, W, 3)


def view_at(view, hw: tuple[int, int]) -> np.ndarray:
    """A robot view ((3, h, w) uint8 tensor or (h, w, 3) RGB uint8 array) as an RGB uint8 array of size ``hw``."""
    rgb = view.permute(1, 2, 0).cpu().numpy() if torch.is_tensor(view) else np.asarray(view)
    if rgb.shape[:2] != tuple(hw):
        rgb = cv2.resize(np.ascontiguousarray(rgb), (hw[1], hw[0]), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(rgb, np.uint8)


class RemoteError(RuntimeError):
    """The alignment service refused a request (its status and detail)."""


class LocalWarps:
    def __init__(self, aligner: Aligner, model_id: str, sha256: str, robot: np.ndarray | None = None):
        self.aligner, self.model_id, self.sha256, self.robot = aligner, model_id, sha256, robot

    def robot_view(self, task: str):
        refs = self.aligner.references
        if self.robot is not None:
            return self.robot
        if task in refs:
            return refs[task]
        if len(refs) == 1:
            return next(iter(refs.values()))
        raise ValueError(f"task: model {self.model_id!r} has no reference view for task {task!r} (has: "
                         f"{sorted(refs)}); pass --robot-image")

    def fill_view(self, task: str, hw: tuple[int, int]) -> np.ndarray:
        """The robot view of ``task`` as RGB uint8 at ``hw``: what ``--fill reference`` puts where eq. (5) leaves
        no pixel."""
        return view_at(self.robot_view(task), hw)

    def warps(self, frames: list[Frame], task: str) -> torch.Tensor:
        robot = self.robot_view(task)
        return self.aligner.homographies([f.rgb for f in frames], [robot] * len(frames)).float().cpu()

    def describe(self) -> dict:
        return {"model": self.model_id, "sha256": self.sha256}


def multipart(fields: list[tuple[str, str | tuple[str, bytes, str]]]) -> tuple[bytes, str]:
    """multipart/form-data body and its content type; a field is (name, text) or (name, (filename, data, type))."""
    boundary = uuid.uuid4().hex
    parts = []
    for name, value in fields:
        if isinstance(value, str):
            head, data = f'Content-Disposition: form-data; name="{name}"\r\n\r\n', value.encode()
        else:
            filename, data, ctype = value
            head = (f'Content-Disposition: form-data; name="{name}"; filename="{filename}"\r\n'
                    f"Content-Type: {ctype}\r\n\r\n")
        parts.append(f"--{boundary}\r\n".encode() + head.encode() + data + b"\r\n")
    return b"".join(parts) + f"--{boundary}--\r\n".encode(), f"multipart/form-data; boundary={boundary}"


class RemoteWarps:
    def __init__(self, url: str, model: str | None = None, api_key: str | None = None,
                 robot: bytes | None = None, timeout: float = 120.0):
        self.url, self.api_key, self.robot, self.timeout = url.rstrip("/"), api_key, robot, timeout
        listing = self._call("GET", "/v1/models")
        models = {m["id"]: m for m in listing["models"]}
        if not models:
            raise RemoteError(f"url: the service at {self.url} serves no model")
        if model is not None and model not in models:
            raise RemoteError(f"model: {self.url} has no model {model!r} (has: {sorted(models)})")
        self.model = models[model or listing["default"]]

    def _call(self, method: str, route: str, body: bytes | None = None, ctype: str | None = None) -> dict:
        req = urllib.request.Request(self.url + route, data=body, method=method)
        if ctype:
            req.add_header("Content-Type", ctype)
        if self.api_key:
            req.add_header("Authorization", f"Bearer {self.api_key}")
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as resp:
                return json.loads(resp.read())
        except urllib.error.HTTPError as e:
            try:
                detail = json.loads(e.read()).get("detail", "")
            except ValueError:
                detail = ""
            raise RemoteError(f"{self.url}{route} answered {e.code}: {detail or e.reason}") from None
        except urllib.error.URLError as e:
            raise RemoteError(f"url: cannot reach {self.url} ({e.reason})") from None

    def warps(self, frames: list[Frame], task: str) -> torch.Tensor:
        fields: list = [("images", (f"{i}", f.data, f.content_type)) for i, f in enumerate(frames)]
        fields.append(("model", self.model["id"]))
        if self.robot is not None:
            fields.append(("robot_images", ("robot", self.robot, "application/octet-stream")))
        elif task in self.model.get("reference_tasks", ()):
            fields.append(("task", task))  # else the service's only reference view, or its 422 naming the field
        body = self._call("POST", "/v1/homography/batch", *multipart(fields))
        return torch.tensor([r["normalized_T"] for r in body["results"]], dtype=torch.float64).float()

    def describe(self) -> dict:
        return {"model": self.model["id"], "sha256": self.model.get("sha256", ""), "url": self.url}

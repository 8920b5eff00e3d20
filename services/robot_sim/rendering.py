"""Headless multi-camera rendering on a worker thread that owns the GL context (EGL, OSMesa fallback).

Any thread may call ``SceneRenderer.render(snapshot, ...)``: requests are queued to the one thread that created
the GL context (EGL/OSMesa contexts are bound to a thread). The snapshot is a copy of the state needed to draw
(qpos, mocap poses), taken under the simulator's lock, so the physics thread is never blocked by rendering.
"""

from __future__ import annotations

import importlib
import logging
import os
import queue
import threading
from dataclasses import dataclass

import mujoco
import numpy as np

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Snapshot:
    qpos: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    time: float

    @classmethod
    def of(cls, data: mujoco.MjData) -> "Snapshot":
        return cls(data.qpos.copy(), data.mocap_pos.copy(), data.mocap_quat.copy(), float(data.time))


def limit_raster_threads(n: int, env: dict | None = None) -> str | None:
    """Cap Mesa's software rasteriser (llvmpipe / softpipe) at ``n`` threads by setting ``LP_NUM_THREADS``
    unless the environment already sets it (the user's choice wins); ``n`` = 0 leaves Mesa's default (one thread
    per core). Takes effect for GL contexts created after the call. Returns the value now in force, if any."""
    env = os.environ if env is None else env
    if n > 0 and "LP_NUM_THREADS" not in env:
        env["LP_NUM_THREADS"] = str(int(n))
    return env.get("LP_NUM_THREADS")


def _gl_context_class(backend: str):
    """The GLContext class of ``backend``, falling back to the other headless backend."""
    errors = []
    for name in (backend, "osmesa" if backend == "egl" else "egl"):
        if os.environ.get("PYOPENGL_PLATFORM", name) != name:
            errors.append(f"{name}: PYOPENGL_PLATFORM={os.environ['PYOPENGL_PLATFORM']}")
            continue
        try:
            return name, importlib.import_module(f"mujoco.{name}").GLContext
        except Exception as e:  # noqa: BLE001 (missing libEGL/libOSMesa raise various errors)
            errors.append(f"{name}: {e}")
    raise RuntimeError(f"no headless GL backend could start ({'; '.join(errors)})")


class SceneRenderer:
    """Renders named cameras (and posed virtual cameras) of one model at (H, W)."""

    def __init__(self, model: mujoco.MjModel, hw: tuple[int, int], backend: str = "egl"):
        self.model, self.hw = model, (int(hw[0]), int(hw[1]))
        self._requests: queue.Queue = queue.Queue()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.backend = backend
        self._thread = threading.Thread(target=self._run, args=(backend,), name="sim-render", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            raise RuntimeError(f"renderer failed to start: {self._error}") from self._error

    # ---- worker thread
    def _run(self, backend: str) -> None:
        try:
            self.backend, ctx_cls = _gl_context_class(backend)
            h, w = self.hw
            self._gl = ctx_cls(max(w, 1), max(h, 1))
            self._gl.make_current()
            self._con = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
            self._scene = mujoco.MjvScene(self.model, maxgeom=2000)
            self._opt = mujoco.MjvOption()
            self._data = mujoco.MjData(self.model)
            self._rect = mujoco.MjrRect(0, 0, w, h)
        except BaseException as e:  # noqa: BLE001 (reported to the constructor)
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        while True:
            job = self._requests.get()
            if job is None:
                break
            args, reply = job
            try:
                reply.put((True, self._render(*args)))
            except BaseException as e:  # noqa: BLE001 (re-raised in the caller's thread)
                reply.put((False, e))
        self._con.free()
        self._gl.free()

    def _render(self, snap: Snapshot, cameras, posed) -> dict[str, np.ndarray]:
        m, d = self.model, self._data
        d.qpos[:] = snap.qpos
        d.mocap_pos[:] = snap.mocap_pos
        d.mocap_quat[:] = snap.mocap_quat
        d.time = snap.time
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        out = {}
        for name in cameras:
            out[name] = self._draw(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name), None)
        for name, spec in posed.items():
            cam, pos, mat = spec[:3]
            hidden = spec[3] if len(spec) > 3 else ()
            out[name] = self._draw(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, cam), (pos, mat), hidden)
        return out

    def _draw(self, cam_id: int, pose, hidden_groups=()) -> np.ndarray:
        if cam_id < 0:
            raise KeyError("unknown camera")
        d = self._data
        if pose is not None:  # a camera moved to a given pose (e.g. the ego head camera)
            d.cam_xpos[cam_id] = pose[0]
            d.cam_xmat[cam_id] = np.asarray(pose[1], float).reshape(9)
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        cam.fixedcamid = cam_id
        opt = self._opt
        if hidden_groups:
            opt = mujoco.MjvOption()
            for g in hidden_groups:
                opt.geomgroup[g] = 0
        mujoco.mjv_updateScene(self.model, d, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        h, w = self.hw
        rgb = np.empty((h, w, 3), np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._con)
        return np.ascontiguousarray(rgb[::-1])

    # ---- any thread
    def render(self, snap: Snapshot, cameras=(), posed: dict | None = None) -> dict[str, np.ndarray]:
        """Render ``cameras`` (model camera names) and ``posed`` {out_name: (camera, pos, 3x3 mat[, hidden groups])}."""
        if not self._thread.is_alive():
            raise RuntimeError("renderer is closed")
        reply: queue.Queue = queue.Queue(maxsize=1)
        self._requests.put(((snap, tuple(cameras), dict(posed or {})), reply))
        ok, value = reply.get()
        if not ok:
            raise value
        return value

    def close(self) -> None:
        if self._thread.is_alive():
            self._requests.put(None)
            self._thread.join(timeout=5.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

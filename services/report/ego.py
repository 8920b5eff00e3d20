"""An ego frame next to its GeoFormer alignment, for the run report.

The running loop has no ego camera (robot_sim publishes the robot's cameras only), so the ego frame is rendered
here, in the launcher's process: a MujocoRobot of the same task and seed as the last episode, seen at one
instant from robot_sim's head camera (``services.robot_sim.ego_camera``: a person's moving head, robot arms
hidden) and from the robot's top camera. The ego frame then goes through the alignment service's HTTP API
(``POST /v1/align`` with the top view as ``robot_image``): paper eq. (5) = eq. (14), Appendix A.
"""

from __future__ import annotations

import cv2
import numpy as np

from services.report.http import HttpError, post_multipart
from services.robot_sim.config import SimConfig
from services.robot_sim.ego_camera import EgoCamera, render_pair
from services.robot_sim.mujoco_robot import MujocoRobot


def render_ego_pair(task: str, seed: int, t: float = 2.0, hw: tuple[int, int] = (240, 320)) -> dict[str, np.ndarray]:
    """{"ego", "top"}: one simulator state of ``task`` reset with ``seed``, from the head (at head time ``t``)
    and from the robot's top camera."""
    cfg = SimConfig(task=task, seed=seed, image_hw=hw, cameras=("top",))
    with MujocoRobot(cfg) as robot:
        robot.reset(task=task, seed=seed)
        return render_pair(robot, EgoCamera(seed=seed), t, hide_robot=True)


def _png(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("image: PNG encoding failed")
    return buf.tobytes()


def align_via_service(url: str, ego: np.ndarray, robot: np.ndarray, task: str) -> dict:
    """POST /v1/align: {"aligned": rgb, "model_id", "coverage", "latency_ms", "robot_view"}; HttpError / OSError
    when the service refuses or cannot be reached."""
    body, headers = post_multipart(url + "/v1/align", {"image": ("ego.png", _png(ego), "image/png"),
                                                       "robot_image": ("robot.png", _png(robot), "image/png")},
                                   {"task": task, "format": "png"})
    bgr = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f"{url}/v1/align: the answer is not an image ({len(body)} bytes)")
    h = {k.lower(): v for k, v in headers.items()}
    return {"aligned": cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), "model_id": h.get("x-model-id", ""),
            "coverage": float(h.get("x-coverage", "nan")), "latency_ms": float(h.get("x-latency-ms", "nan")),
            "robot_view": h.get("x-robot-view", "")}


def ego_alignment(task: str, seed: int, align_url: str | None, t: float = 2.0) -> dict:
    """The report's ego section: the rendered pair, the alignment when the service answers, and a ``note``
    saying what is shown (and why an alignment is missing)."""
    out: dict = {"task": task, "seed": seed, "head_time_s": t}
    try:
        out |= render_ego_pair(task, seed, t)
    except Exception as e:  # noqa: BLE001 - a renderer that cannot start (no GL) is reported, not fatal
        out["note"] = f"no ego frame: rendering failed ({type(e).__name__}: {e})"
        return out
    src = (f"Ego frame rendered in the launcher's process (robot_sim's head camera, "
           f"services/robot_sim/ego_camera.py, {task} seed {seed}, head time {t:.1f} s, arms hidden): the "
           "running loop has no ego camera.")
    if not align_url:
        out["note"] = src + " The alignment service is not running in this loop: no alignment shown."
        return out
    try:
        out |= align_via_service(align_url, out["ego"], out["top"], task)
    except (HttpError, OSError, ValueError) as e:
        out["note"] = src + f" The alignment service did not align it: {e}"
        return out
    out["note"] = src + (f" Aligned by the alignment service ({align_url}/v1/align, model {out['model_id']}, "
                         f"coverage {out['coverage']:.2f}, {out['latency_ms']:.0f} ms).")
    return out

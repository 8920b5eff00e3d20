"""GeoFormer data, one module: the unpaired task pools training samples from, and the sources of frames.

- ``TaskPool`` / ``load_pools`` / ``get_batch``: per task, ego frames and robot frames (uint8 (n, 3, H, W)); a batch
  pairs every ego frame with a random robot frame of its own task (Appendix A, "Alignment process").
- synthetic pairs and pools: textured planar worlds seen by a wide, moving ego camera and a fixed, narrower robot
  camera, with the true normalized robot-to-ego warp T* known (``synthetic_pairs``, ``synthetic_pools``);
- sim pairs and pools: one MuJoCo state rendered from the moving ego camera and the robot's top camera
  (``sim_pairs``, ``sim_pools``), with the table-plane homography the Project+Inpaint baseline uses.

The only GeoFormer module that imports MuJoCo (through ``services.robot_sim``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from kornia.geometry.conversions import normalize_homography
from safetensors import safe_open
from safetensors.torch import save_file

from services.robot_sim.config import SimConfig
from services.robot_sim.ego_camera import EgoCamera, render_pair
from services.robot_sim.model.frames import look_at_matrix
from services.robot_sim.model.layout import EGO_FOVY_DEG, HEAD_HOME, TOP_CAMERA
from services.robot_sim.mujoco_robot import MujocoRobot
from training.geoformer.config import GeoFormerConfig
from training.geoformer.sl3 import sl3_exp
from training.geoformer.warp import pixel_matrices, support_mask, warp

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


# ----------------------------------------------------------------------------------------------------- pools
@dataclass
class TaskPool:
    ego: torch.Tensor    # (n, 3, H, W) uint8
    robot: torch.Tensor  # (m, 3, H, W) uint8


def to_chw_uint8(rgb: np.ndarray, height: int, width: int) -> torch.Tensor:
    """RGB uint8 (h, w, 3) -> (3, height, width) uint8, resized with area interpolation when needed."""
    if rgb.shape[:2] != (height, width):
        rgb = cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA)
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).contiguous()


def load_pools(root: str | Path, cfg: GeoFormerConfig) -> dict[str, TaskPool]:
    pools = {}
    for task_dir in sorted(p for p in Path(root).iterdir() if p.is_dir()):
        views = {}
        for view in ("ego", "robot"):
            files = sorted(f for f in (task_dir / view).glob("*") if f.suffix.lower() in IMAGE_SUFFIXES)
            imgs = [cv2.imread(str(f), cv2.IMREAD_COLOR) for f in files]
            imgs = [to_chw_uint8(cv2.cvtColor(i, cv2.COLOR_BGR2RGB), cfg.height, cfg.width) for i in imgs
                    if i is not None]
            views[view] = torch.stack(imgs) if imgs else None
        if views["ego"] is not None and views["robot"] is not None:
            pools[task_dir.name] = TaskPool(views["ego"], views["robot"])
    if not pools:
        raise ValueError(f"{root}: no task folder with both ego/ and robot/ images")
    return pools


def get_batch(pools: dict[str, TaskPool], batch_size: int, gen: torch.Generator,
              device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """B ego images drawn uniformly over all tasks' ego frames, each with a random robot image of its own task."""
    tasks = list(pools)
    sizes = torch.tensor([len(pools[t].ego) for t in tasks])
    flat = torch.randint(int(sizes.sum()), (batch_size,), generator=gen)
    bounds = sizes.cumsum(0)
    ego, rob = [], []
    for i in flat.tolist():
        t = int(torch.searchsorted(bounds, i, right=True))
        pool = pools[tasks[t]]
        ego.append(pool.ego[i - int(bounds[t] - sizes[t])])
        rob.append(pool.robot[int(torch.randint(len(pool.robot), (1,), generator=gen))])
    to = lambda xs: torch.stack(xs).to(device, torch.float32) / 255.0  # noqa: E731
    return to(ego), to(rob)


# ------------------------------------------------------------------------------------------- synthetic
def p_zoom(scale: float, tx: float = 0.0, ty: float = 0.0, px: float = 0.0, py: float = 0.0) -> torch.Tensor:
    """p with exp(P_p) ~ a zoom by ``scale`` (< 1: a narrower view) plus shift and perspective, normalized coords."""
    a = math.log(scale) / 3.0
    return torch.tensor([tx, 0.0, a, px, ty, 0.0, -2.0 * a, py], dtype=torch.float64)


def synthetic_world(h: int, w: int, rng: np.random.Generator, base: np.ndarray | None = None) -> np.ndarray:
    """A textured tabletop-like plane: smooth gradient, checker texture, random boxes and discs (float32 0..255)."""
    if base is None:
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        img = np.stack([60 + 120 * xx / w, 50 + 100 * yy / h, 90 + 60 * (xx + yy) / (w + h)], -1)
        cell = max(h // 20, 2)
        img += 25.0 * (((xx // cell + yy // cell) % 2)[..., None] - 0.5)
        for _ in range(10):
            x, y = rng.integers(0, w - w // 8), rng.integers(0, h - h // 8)
            img[y:y + rng.integers(h // 12, h // 4), x:x + rng.integers(w // 12, w // 4)] = rng.uniform(0, 255, 3)
    else:
        img = base.copy()
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        for _ in range(4):  # per-frame objects that move between frames
            cx, cy, r = rng.uniform(0.25, 0.75) * w, rng.uniform(0.25, 0.75) * h, rng.uniform(8, h / 10)
            img[(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] = rng.uniform(0, 255, 3)
    return img


def render_view(world: np.ndarray, A: torch.Tensor, h: int, w: int) -> np.ndarray:
    """The view that samples the world at A x (normalized): uint8 (h, w, 3)."""
    t = torch.from_numpy(world).permute(2, 0, 1)[None].float()
    out = warp(t, A[None].float(), (h, w))[0].permute(1, 2, 0).numpy()
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


ROBOT_VIEW = p_zoom(0.5)  # the fixed robot camera sees the central half of the world plane


def task_ego_view(task: int) -> torch.Tensor:
    """The nominal (calibrated) ego camera of a synthetic task: wider than the robot's, shifted, slanted."""
    rng = np.random.default_rng(1000 + task)
    return p_zoom(rng.uniform(0.62, 0.72), *rng.uniform(-0.08, 0.08, 2), *rng.uniform(-0.04, 0.04, 2))


def synthetic_pairs(n: int, height: int, width: int, task: int = 0, seed: int = 0, jitter: float = 0.03):
    """``n`` paired frames of one task: ego (moving head: nominal pose + jitter), robot, the true normalized
    robot-to-ego warp T* = A_rob^-1 A_ego, and the calibration homography (nominal pose) in pixels."""
    rng = np.random.default_rng(seed)
    base = synthetic_world(2 * height, 2 * width, np.random.default_rng(task))
    A_r = sl3_exp(ROBOT_VIEW)
    nominal = task_ego_view(task)
    H_calib = pixel_matrices((torch.linalg.inv(A_r) @ sl3_exp(nominal))[None], height, width)["ego_to_robot"][0]
    pairs = []
    for _ in range(n):
        world = synthetic_world(2 * height, 2 * width, rng, base)
        A_e = sl3_exp(nominal + torch.from_numpy(rng.normal(0, jitter, 8)))
        pairs.append({"task": f"task{task}", "ego": render_view(world, A_e, height, width),
                      "robot": render_view(world, A_r, height, width),
                      "T_true": torch.linalg.inv(A_r) @ A_e, "H_calib": H_calib.numpy()})
    return pairs


def synthetic_pools(cfg: GeoFormerConfig, tasks: int = 2, frames: int = 24, seed: int = 0):
    """Unpaired training pools: per task, ego frames and robot frames of different scene states."""
    pools = {}
    for t in range(tasks):
        ps = synthetic_pairs(2 * frames, cfg.height, cfg.width, task=t, seed=seed * 100 + t)
        ego = torch.stack([to_chw_uint8(p["ego"], cfg.height, cfg.width) for p in ps[:frames]])
        rob = torch.stack([to_chw_uint8(p["robot"], cfg.height, cfg.width) for p in ps[frames:]])
        pools[f"task{t}"] = TaskPool(ego, rob)
    return pools


# ------------------------------------------------------------------------------------------- sim
def _camera_rays(R: np.ndarray, fovy_deg: float, h: int, w: int, uv: np.ndarray) -> np.ndarray:
    """World directions of pixels ``uv`` (n, 2) for a MuJoCo camera (looks along -z, +y up) of vertical fovy."""
    f = 0.5 * h / math.tan(math.radians(fovy_deg) / 2)
    d = np.stack([(uv[:, 0] + 0.5 - w / 2) / f, -(uv[:, 1] + 0.5 - h / 2) / f, -np.ones(len(uv))], 1)
    return d @ R.T


def nominal_coverage(H_ego_to_robot: np.ndarray, h: int, w: int) -> float:
    """The coverage c (mean of the valid-support mask M_T, paper eq. (15)'s L_cov) that a calibration predicts:
    ``support_mask`` of the normalized warp of the ego -> robot pixel homography on an h x w canvas, i.e. how much
    of the ego canvas the robot's view covers. With the table-plane homography of the rig's nominal head pose it is
    a prior for the coverage band's lower bound that needs no paired frame (the sim rig: 0.540; the paper's band
    [0.4, 0.8])."""
    H = torch.as_tensor(np.asarray(H_ego_to_robot, np.float64))[None]
    T = normalize_homography(H, (h, w), (h, w))  # the inverse of ``pixel_matrices``' ego_to_robot
    return float(support_mask(T, (h, w)).mean())


def table_homography(ego_pose, robot_pose, ego_fovy: float, robot_fovy: float, h: int, w: int) -> np.ndarray:
    """Calibrated projection for Project+Inpaint in sim: the pixel homography ego -> robot camera induced by the
    table plane z = 0 (flat-scene depth from calibration instead of a monocular depth network)."""
    (c_e, R_e), (c_r, R_r) = ego_pose, robot_pose
    uv = np.stack(np.meshgrid(np.linspace(0, w - 1, 9), np.linspace(0, h - 1, 9)), -1).reshape(-1, 2)
    rays = _camera_rays(R_e, ego_fovy, h, w, uv)
    ok = rays[:, 2] < -1e-6
    pts = c_e + rays[ok] * (-c_e[2] / rays[ok, 2])[:, None]
    cam = (pts - c_r) @ R_r                                           # world -> robot camera axes
    f = 0.5 * h / math.tan(math.radians(robot_fovy) / 2)
    proj = np.stack([w / 2 + f * cam[:, 0] / -cam[:, 2] - 0.5, h / 2 - f * cam[:, 1] / -cam[:, 2] - 0.5], 1)
    H, _ = cv2.findHomography(uv[ok].astype(np.float32), proj.astype(np.float32), 0)
    return H


def sim_pairs(n: int, height: int = 240, width: int = 320, tasks=("open_box", "pick_place"), seed: int = 0,
              hide_robot: bool = False) -> list[dict]:
    """``n`` pairs rendered by MuJoCo: one simulator state seen by the moving ego camera and the robot's top
    camera (``services.robot_sim.ego_camera.render_pair``); scenes re-randomised by seed, head time varied.
    ``H_calib``: table-plane projection from the nominal head pose; ``H_pose``: from the true per-frame pose."""
    pose = lambda c: (np.asarray(c["eye"], float), look_at_matrix(c["eye"], c["target"]))  # noqa: E731
    pairs, rng = [], np.random.default_rng(seed)
    per_task = -(-n // len(tasks))
    for task in tasks:
        cfg = SimConfig(task=task, seed=seed, image_hw=(height, width), cameras=("top",))
        H_calib = table_homography(pose(HEAD_HOME), pose(TOP_CAMERA), EGO_FOVY_DEG, cfg.camera_fovy_deg,
                                   height, width)
        with MujocoRobot(cfg) as robot:
            for i in range(per_task):
                robot.reset(seed=seed * 1000 + i)
                head, t = EgoCamera(seed=seed * 1000 + i), float(rng.uniform(0, 30))
                views = render_pair(robot, head, t, hide_robot=hide_robot)
                H_pose = table_homography(head.pose(t), pose(TOP_CAMERA), EGO_FOVY_DEG, cfg.camera_fovy_deg,
                                          height, width)
                pairs.append({"task": task, "ego": views["ego"], "robot": views["top"], "T_true": None,
                              "H_calib": H_calib, "H_pose": H_pose})
    return pairs[:n]


def sim_pools(cfg: GeoFormerConfig, frames: int = 32, tasks=("open_box", "pick_place"), seed: int = 0,
              hide_robot: bool = False):
    """Unpaired training pools from the sim: ego frames and top-camera frames of other states of the same task
    (``hide_robot``: ego frames without the robot, like a person's view of the objects)."""
    pools = {}
    for task in tasks:
        ego = sim_pairs(frames, cfg.height, cfg.width, (task,), seed=seed, hide_robot=hide_robot)
        rob = sim_pairs(frames, cfg.height, cfg.width, (task,), seed=seed + 1)
        pools[task] = TaskPool(torch.stack([to_chw_uint8(p["ego"], cfg.height, cfg.width) for p in ego]),
                               torch.stack([to_chw_uint8(p["robot"], cfg.height, cfg.width) for p in rob]))
    return pools


# ------------------------------------------------------------------------------------------- files
def save_pools(path: str | Path, pools: dict[str, TaskPool], meta: dict | None = None) -> None:
    """Task pools as one safetensors file (``<task>.ego`` / ``<task>.robot`` uint8), e.g. rendered sim pools."""
    tensors = {f"{t}.{view}": getattr(p, view).contiguous() for t, p in pools.items() for view in ("ego", "robot")}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(path), metadata={"meta": json.dumps(meta or {})})


def read_pools(path: str | Path) -> dict[str, TaskPool]:
    with safe_open(str(path), framework="pt") as f:
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    tasks = sorted({k.rsplit(".", 1)[0] for k in tensors})
    return {t: TaskPool(tensors[f"{t}.ego"], tensors[f"{t}.robot"]) for t in tasks}


def save_pairs(path: str | Path, pairs: list[dict]) -> None:
    """Evaluation pairs (ego, robot, H_calib, H_pose) as one safetensors file; tasks in its metadata."""
    tensors = {}
    for i, p in enumerate(pairs):
        tensors[f"{i}.ego"], tensors[f"{i}.robot"] = torch.from_numpy(p["ego"]), torch.from_numpy(p["robot"])
        for key in ("H_calib", "H_pose"):
            if p.get(key) is not None:
                tensors[f"{i}.{key}"] = torch.tensor(np.asarray(p[key], np.float64))  # a copy: H_calib is shared
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(path),
              metadata={"tasks": json.dumps([p["task"] for p in pairs])})


def read_pairs(path: str | Path) -> list[dict]:
    with safe_open(str(path), framework="pt") as f:
        tasks = json.loads(f.metadata()["tasks"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    pairs = []
    for i, task in enumerate(tasks):
        pair = {"task": task, "T_true": None, "ego": tensors[f"{i}.ego"].numpy(), "robot": tensors[f"{i}.robot"].numpy()}
        for key in ("H_calib", "H_pose"):
            pair[key] = tensors[f"{i}.{key}"].numpy() if f"{i}.{key}" in tensors else None
        pairs.append(pair)
    return pairs

"""Evaluation against ground truth: PSNR / SSIM (kornia) and, when its weights are on disk, LPIPS (AlexNet) of
each method's aligned ego frame against the robot view of the same scene (paper Sec. IV, "Image similarity").

Pairs come from (a) synthetic planar worlds seen by a wide, moving ego camera and a fixed, narrower robot camera
with known homographies (``synthetic_pairs``), or (b) the MuJoCo sim (``sim_pairs``) rendering
the same scene from the moving ego camera and the robot's top camera. Methods on the same pairs: raw ego,
GeoFormer, ORB+RANSAC, Project+Inpaint, and (synthetic only) the ground-truth warp as an upper bound.

    python -m training.geoformer.evaluate --checkpoint CKPT [--pairs synthetic|sim] [--n 16]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np
import torch
from kornia.metrics import psnr, ssim

from training.geoformer.baselines import OrbRansac, project_inpaint
from training.geoformer.config import GeoFormerConfig
from training.geoformer.model import Aligner
from training.geoformer.sl3 import sl3_exp
from training.geoformer.warp import pixel_matrices, warp


# ------------------------------------------------------------------------------------------- metrics
def to_tensor(rgb: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255.0


def load_lpips(device: str = "cpu"):
    """(LPIPS-AlexNet module, None) when the package and its AlexNet backbone weights exist locally, else
    (None, reason). Nothing is downloaded: torchvision looks for the weights in the torch hub cache."""
    try:
        import lpips  # noqa: PLC0415
    except ImportError as e:
        return None, f"lpips not installed ({e.name or e}); install lpips + torchvision to enable"
    hub = Path(torch.hub.get_dir()) / "checkpoints"
    if not list(hub.glob("alexnet-owt-*.pth")):
        return None, f"AlexNet backbone weights not found in {hub} (they cannot be downloaded here)"
    return lpips.LPIPS(net="alex", verbose=False).to(device).eval(), None


def image_metrics(pred: np.ndarray, ref: np.ndarray, lpips_net=None) -> dict[str, float]:
    a, b = to_tensor(pred), to_tensor(ref)
    out = {"psnr": float(psnr(a, b, 1.0)), "ssim": float(ssim(a, b, 11).mean())}
    if lpips_net is not None:
        with torch.no_grad():
            out["lpips"] = float(lpips_net(a * 2 - 1, b * 2 - 1).mean())
    return out


# ------------------------------------------------------------------------------------------- synthetic pairs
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
    from training.geoformer.train import TaskPool, to_chw_uint8  # noqa: PLC0415

    pools = {}
    for t in range(tasks):
        ps = synthetic_pairs(2 * frames, cfg.height, cfg.width, task=t, seed=seed * 100 + t)
        ego = torch.stack([to_chw_uint8(p["ego"], cfg.height, cfg.width) for p in ps[:frames]])
        rob = torch.stack([to_chw_uint8(p["robot"], cfg.height, cfg.width) for p in ps[frames:]])
        pools[f"task{t}"] = TaskPool(ego, rob)
    return pools


# ------------------------------------------------------------------------------------------- sim pairs
def _camera_rays(R: np.ndarray, fovy_deg: float, h: int, w: int, uv: np.ndarray) -> np.ndarray:
    """World directions of pixels ``uv`` (n, 2) for a MuJoCo camera (looks along -z, +y up) of vertical fovy."""
    f = 0.5 * h / math.tan(math.radians(fovy_deg) / 2)
    d = np.stack([(uv[:, 0] + 0.5 - w / 2) / f, -(uv[:, 1] + 0.5 - h / 2) / f, -np.ones(len(uv))], 1)
    return d @ R.T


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
    import os  # noqa: PLC0415

    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from services.robot_sim.config import SimConfig  # noqa: PLC0415
    from services.robot_sim.ego_camera import EgoCamera, render_pair  # noqa: PLC0415
    from services.robot_sim.model.frames import look_at_matrix  # noqa: PLC0415
    from services.robot_sim.model.layout import EGO_FOVY_DEG, HEAD_HOME, TOP_CAMERA  # noqa: PLC0415
    from services.robot_sim.mujoco_robot import MujocoRobot  # noqa: PLC0415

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
    from training.geoformer.train import TaskPool, to_chw_uint8  # noqa: PLC0415

    pools = {}
    for task in tasks:
        ego = sim_pairs(frames, cfg.height, cfg.width, (task,), seed=seed, hide_robot=hide_robot)
        rob = sim_pairs(frames, cfg.height, cfg.width, (task,), seed=seed + 1)
        pools[task] = TaskPool(torch.stack([to_chw_uint8(p["ego"], cfg.height, cfg.width) for p in ego]),
                               torch.stack([to_chw_uint8(p["robot"], cfg.height, cfg.width) for p in rob]))
    return pools


# ------------------------------------------------------------------------------------------- evaluation
def evaluate_pairs(pairs: list[dict], aligner: Aligner | None = None, lpips_net=None) -> dict[str, dict]:
    """Mean metrics per method over ``pairs`` (each: ego, robot, optional T_true / H_calib)."""
    orb = OrbRansac()
    rows: dict[str, list[dict]] = {}
    orb_ok = 0
    for pair in pairs:
        ego, rob = pair["ego"], pair["robot"]
        h, w = rob.shape[:2]
        outs = {"raw": ego}
        if aligner is not None:
            outs["geoformer"] = aligner.align(ego, rob)[0]
        if pair.get("T_true") is not None:
            outs["ground_truth_warp"] = Aligner.apply(ego, pair["T_true"].float()[None])
        outs["orb_ransac"], ok = orb.align(ego, rob)
        orb_ok += ok
        if pair.get("H_calib") is not None:  # calibrated once (nominal head pose): head motion unknown
            outs["project_inpaint"] = project_inpaint(ego, pair["H_calib"], (h, w))
        if pair.get("H_pose") is not None:   # per-frame head pose known: the classical pipeline's upper bound
            outs["project_inpaint_true_pose"] = project_inpaint(ego, pair["H_pose"], (h, w))
        for name, img in outs.items():
            rows.setdefault(name, []).append(image_metrics(img, rob, lpips_net))
    table = {name: {k: float(np.mean([r[k] for r in rs])) for k in rs[0]} for name, rs in rows.items()}
    table["orb_ransac"]["success_rate"] = orb_ok / max(len(pairs), 1)
    return table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", help="GeoFormer model or training checkpoint (omit: baselines only)")
    ap.add_argument("--pairs", choices=("synthetic", "sim"), default="synthetic")
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--seed", type=int, default=7, help="scene/head seed (training pools use seeds 0, 1, ...)")
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = ap.parse_args(argv)
    aligner = Aligner.from_checkpoint(args.checkpoint, args.device) if args.checkpoint else None
    if args.pairs == "sim":
        pairs = sim_pairs(args.n, args.height, args.width, seed=args.seed)
    else:
        pairs = synthetic_pairs(args.n, args.height, args.width, seed=args.seed)
    net, why = load_lpips(args.device)
    result = {"pairs": args.pairs, "n": len(pairs), "lpips": why or "alexnet",
              "methods": evaluate_pairs(pairs, aligner, net)}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

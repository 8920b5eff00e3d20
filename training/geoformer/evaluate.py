"""Evaluation against ground truth: PSNR / SSIM (kornia) and, when its weights are on disk, LPIPS (AlexNet) of
each method's aligned ego frame against the robot view of the same scene (paper Sec. IV, "Image similarity").

Pairs come from ``data``: (a) synthetic planar worlds seen by a wide, moving ego camera and a fixed, narrower robot
camera with known homographies (``synthetic_pairs``), (b) the MuJoCo sim (``sim_pairs``) rendering the same scene
from the moving ego camera and the robot's top camera, or (c) the human-avatar task episodes (``ht_pairs``: HT, the
real use) replayed and rendered from the ego camera and, avatar hands included, from the robot's top camera.
Methods on the same pairs: raw ego, GeoFormer conditioned on the paired robot frame (``geoformer``) and, when the
checkpoint stores a reference view of the pair's task, on that view (``geoformer_reference``: what dataset alignment
does, no paired frame), ORB+RANSAC, Project+Inpaint, and (synthetic only) the ground-truth warp as an upper bound.

With a reference view of the task there are also: ``reference_view`` (that robot frame alone, no ego information:
what the static scene scores, a floor every alignment should beat on the pair's own content),
``geoformer_reference_fill`` / ``geoformer_reference_cond_fill`` (eq. (5)'s empty pixels filled from the reference
view, the fill of eq. (4)'s composite), and for every method ``psnr_dynamic`` / ``ssim_dynamic``: the metrics on
the pixels where the ground truth differs from the reference view (``dynamic_mask``: moved objects, arms, hands).

    python -m training.geoformer.evaluate --checkpoint CKPT [--pairs synthetic|sim|ht] [--n 16] [--episodes 2]
    python -m training.geoformer.evaluate --checkpoint CKPT --pairs-file PAIRS.safetensors
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np
import torch
from kornia.geometry.conversions import normalize_homography
from kornia.metrics import psnr, ssim

from training.device import select_device
from training.geoformer.align_sources import view_at
from training.geoformer.aligner import Aligner
from training.geoformer.baselines import OrbRansac, inpaint_holes, project_inpaint
from training.geoformer.data import read_pairs, sim_pairs, synthetic_pairs
from training.geoformer.ht_pairs import HT_TASKS, ht_pairs

try:  # optional: LPIPS needs the lpips package and its AlexNet weights on disk
    import lpips
except ImportError as e:
    lpips, LPIPS_MISSING = None, f"lpips not installed ({e.name or e}); install lpips + torchvision to enable"
else:
    LPIPS_MISSING = None


# ------------------------------------------------------------------------------------------- metrics
def to_tensor(rgb: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1)[None].float() / 255.0


def load_lpips(device: str | torch.device = "cpu"):
    """(LPIPS-AlexNet module, None) when the package and its AlexNet backbone weights exist locally, else
    (None, reason). Nothing is downloaded: torchvision looks for the weights in the torch hub cache."""
    if lpips is None:
        return None, LPIPS_MISSING
    hub = Path(torch.hub.get_dir()) / "checkpoints"
    if not list(hub.glob("alexnet-owt-*.pth")):
        return None, f"AlexNet backbone weights not found in {hub} (they cannot be downloaded here)"
    return lpips.LPIPS(net="alex", verbose=False).to(device).eval(), None


def image_metrics(pred: np.ndarray, ref: np.ndarray, lpips_net=None,
                  dynamic: np.ndarray | None = None) -> dict[str, float]:
    """PSNR / SSIM (/ LPIPS) of ``pred`` against ``ref``; with a ``dynamic`` mask (H, W) bool also both on those
    pixels only (``psnr_dynamic``, ``ssim_dynamic``: the mean of the SSIM map there)."""
    a, b = to_tensor(pred), to_tensor(ref)
    smap = ssim(a, b, 11)
    out = {"psnr": float(psnr(a, b, 1.0)), "ssim": float(smap.mean())}
    if dynamic is not None:
        m = torch.from_numpy(dynamic)
        mse = float(((a - b)[0, :, m] ** 2).mean()) if m.any() else float("nan")
        out["psnr_dynamic"] = 10 * math.log10(1.0 / max(mse, 1e-12)) if m.any() else float("nan")
        out["ssim_dynamic"] = float(smap[0, :, m].mean()) if m.any() else float("nan")
    if lpips_net is not None:
        with torch.no_grad():
            out["lpips"] = float(lpips_net(a * 2 - 1, b * 2 - 1).mean())
    return out


def pose_warp(H_ego_to_robot: np.ndarray, size: tuple[int, int]) -> torch.Tensor:
    """The normalized robot-to-ego warp T (1, 3, 3) of a pixel homography ego -> robot (OpenCV forward)."""
    H = torch.as_tensor(np.asarray(H_ego_to_robot, np.float64), dtype=torch.float32)[None]
    return normalize_homography(H, size, size)


def fill_unsupported(aligned: np.ndarray, ego: np.ndarray, T: torch.Tensor, radius: int = 5) -> np.ndarray:
    """The aligned frame with the pixels paper eq. (5) leaves empty (no ego support) filled by ``cv2.inpaint``,
    as the Project+Inpaint baseline fills its holes."""
    support = Aligner.apply(np.full_like(ego, 255), T.cpu())[..., 0] > 127
    return inpaint_holes(aligned, support, radius)


def reference_image(aligner: Aligner | None, task: str | None, size: tuple[int, int]) -> np.ndarray | None:
    """The checkpoint's reference robot view of ``task`` (a training robot frame, not the pair's) at ``size``."""
    if aligner is None or task not in aligner.references:
        return None
    return view_at(aligner.references[task], size)


def fill_from_reference(aligned: np.ndarray, ego: np.ndarray, T: torch.Tensor, reference: np.ndarray) -> np.ndarray:
    """Paper eq. (5)'s output with what it leaves empty filled from the task's robot reference view, as eq. (4)
    composites: aligned + (1 - S) * reference, S the warped support of eq. (5) (aligned is premultiplied by S)."""
    return Aligner.fill_many(aligned[None], T[:1].cpu(), reference)[0]


def dynamic_mask(robot: np.ndarray, reference: np.ndarray, threshold: int = 30, grow: int = 5) -> np.ndarray:
    """Pixels where the ground-truth robot view differs from the task's reference view (> ``threshold`` grey
    levels in a channel, grown by ``grow`` px): the pair's own content (moved objects, arms, hands), not the
    static scene every robot frame of the task shows."""
    diff = np.abs(robot.astype(np.int16) - reference.astype(np.int16)).max(-1) > threshold
    return cv2.dilate(diff.astype(np.uint8), np.ones((grow, grow), np.uint8)) > 0


# ------------------------------------------------------------------------------------------- evaluation
def evaluate_pairs(pairs: list[dict], aligner: Aligner | None = None, lpips_net=None) -> dict[str, dict]:
    """Mean metrics per method over ``pairs`` (each: ego, robot, optional T_true / H_calib). When the checkpoint
    has a reference view of the pair's task, also the rows that use it and the dynamic-region metrics."""
    orb = OrbRansac()
    rows: dict[str, list[dict]] = {}
    orb_ok = 0
    for pair in pairs:
        ego, rob = pair["ego"], pair["robot"]
        h, w = rob.shape[:2]
        outs = {"raw": ego}
        ref = reference_image(aligner, pair.get("task"), (h, w))
        if aligner is not None:
            outs["geoformer"], T = aligner.align(ego, rob)
            outs["geoformer_inpaint"] = fill_unsupported(outs["geoformer"], ego, T)
        if ref is not None:  # the task's reference view: no paired frame needed
            outs["reference_view"] = ref  # the robot frame of another state, no ego information at all
            outs["geoformer_reference_fill"] = fill_from_reference(outs["geoformer"], ego, T, ref)
            outs["geoformer_reference"], T_ref = aligner.align(ego, aligner.references[pair["task"]])
            outs["geoformer_reference_cond_fill"] = fill_from_reference(outs["geoformer_reference"], ego, T_ref, ref)
        if pair.get("T_true") is not None:
            outs["ground_truth_warp"] = Aligner.apply(ego, pair["T_true"].float()[None])
        outs["orb_ransac"], ok = orb.align(ego, rob)
        orb_ok += ok
        if pair.get("H_calib") is not None:  # calibrated once (nominal head pose): head motion unknown
            outs["project_inpaint"] = project_inpaint(ego, pair["H_calib"], (h, w))
        if pair.get("H_pose") is not None:   # per-frame head pose known: the classical pipeline's upper bound
            outs["project_inpaint_true_pose"] = project_inpaint(ego, pair["H_pose"], (h, w))
            outs["true_pose_warp"] = Aligner.apply(ego, pose_warp(pair["H_pose"], (h, w)))  # eq. (5)'s ceiling
        dyn = dynamic_mask(rob, ref) if ref is not None else None
        for name, img in outs.items():
            rows.setdefault(name, []).append(image_metrics(img, rob, lpips_net, dyn))
        if dyn is not None:
            rows.setdefault("dynamic_fraction", []).append({"of_pixels": float(dyn.mean())})
    table = {name: {k: float(np.nanmean([r[k] for r in rs])) for k in rs[0]} for name, rs in rows.items()}
    table["orb_ransac"]["success_rate"] = orb_ok / max(len(pairs), 1)
    return table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", help="GeoFormer model or training checkpoint (omit: baselines only)")
    ap.add_argument("--pairs", choices=("synthetic", "sim", "ht"), default="synthetic")
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--seed", type=int, default=7, help="scene/head seed (training pools use seeds 0, 1, ...)")
    ap.add_argument("--episodes", type=int, default=2, help="ht: HT episodes per task (job indices 0..)")
    ap.add_argument("--tasks", nargs="+", default=list(HT_TASKS), help="ht: the tasks (default: %(default)s)")
    ap.add_argument("--pairs-file", help="pairs saved by data.save_pairs (instead of rendering --pairs)")
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    args = ap.parse_args(argv)
    device = select_device(args.device)
    aligner = Aligner.from_checkpoint(args.checkpoint, device) if args.checkpoint else None
    if args.pairs_file:
        pairs = read_pairs(args.pairs_file)
    elif args.pairs == "sim":
        pairs = sim_pairs(args.n, args.height, args.width, seed=args.seed)
    elif args.pairs == "ht":
        pairs = ht_pairs(args.n, args.height, args.width, tuple(args.tasks), episodes=args.episodes)
    else:
        pairs = synthetic_pairs(args.n, args.height, args.width, seed=args.seed)
    net, why = load_lpips(device)
    result = {"pairs": args.pairs_file or args.pairs, "n": len(pairs), "lpips": why or "alexnet",
              "methods": evaluate_pairs(pairs, aligner, net)}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

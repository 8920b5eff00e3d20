"""Classical alignment baselines, evaluated on the same pairs as GeoFormer (paper Sec. IV, Table "visual alignment").

- ``orb_ransac``: ORB features in the ego and robot images, brute-force Hamming matches with Lowe's ratio test, a
  RANSAC homography (OpenCV), then the ego frame warped into the robot view. Unlike GeoFormer it needs the paired
  robot frame at run time.
- ``project_inpaint``: the classical Project+Inpaint pipeline: a calibrated projection of the ego frame into the
  robot view (a pixel homography, or per-pixel reprojection with a depth map and both cameras' calibration),
  then ``cv2.inpaint`` (Telea) fills what the projection leaves empty. The paper's version uses MoGe depth and
  LaMa; those networks are not available here.
All images are RGB uint8 (H, W, 3); homographies are pixel, OpenCV forward convention (ego -> robot).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class OrbRansac:
    n_features: int = 2000
    ratio: float = 0.75
    reproj_threshold: float = 3.0
    min_matches: int = 8

    def homography(self, ego: np.ndarray, robot: np.ndarray) -> np.ndarray | None:
        """Pixel homography ego -> robot, or None when too few consistent matches are found."""
        orb = cv2.ORB_create(self.n_features)
        ka, da = orb.detectAndCompute(cv2.cvtColor(ego, cv2.COLOR_RGB2GRAY), None)
        kb, db = orb.detectAndCompute(cv2.cvtColor(robot, cv2.COLOR_RGB2GRAY), None)
        if da is None or db is None or len(ka) < self.min_matches or len(kb) < self.min_matches:
            return None
        pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(da, db, k=2)
        good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < self.ratio * m[1].distance]
        if len(good) < self.min_matches:
            return None
        src = np.float32([ka[m.queryIdx].pt for m in good])
        dst = np.float32([kb[m.trainIdx].pt for m in good])
        H, inliers = cv2.findHomography(src, dst, cv2.RANSAC, self.reproj_threshold)
        if H is None or inliers is None or int(inliers.sum()) < self.min_matches:
            return None
        return H

    def align(self, ego: np.ndarray, robot: np.ndarray) -> tuple[np.ndarray, bool]:
        """(ego warped into the robot view, success). On failure the raw ego frame is returned."""
        H = self.homography(ego, robot)
        if H is None:
            return ego.copy(), False
        h, w = robot.shape[:2]
        return cv2.warpPerspective(ego, H, (w, h), flags=cv2.INTER_LINEAR, borderValue=0), True


def inpaint_holes(img: np.ndarray, valid: np.ndarray, radius: int = 5) -> np.ndarray:
    """Fill pixels where ``valid`` is False with ``cv2.inpaint`` (Telea)."""
    holes = (~valid).astype(np.uint8) * 255
    return cv2.inpaint(img, holes, radius, cv2.INPAINT_TELEA) if holes.any() else img.copy()


def project_inpaint(ego: np.ndarray, H_ego_to_robot: np.ndarray, size: tuple[int, int] | None = None,
                    radius: int = 5) -> np.ndarray:
    """Project (calibrated pixel homography ego -> robot) + Inpaint the unprojected region."""
    h, w = size or ego.shape[:2]
    warped = cv2.warpPerspective(ego, H_ego_to_robot, (w, h), flags=cv2.INTER_LINEAR, borderValue=0)
    ones = np.full(ego.shape[:2], 255, np.uint8)
    valid = cv2.warpPerspective(ones, H_ego_to_robot, (w, h), flags=cv2.INTER_NEAREST, borderValue=0) > 0
    return inpaint_holes(warped, valid, radius)


def project_depth_inpaint(ego: np.ndarray, depth: np.ndarray, K_ego: np.ndarray, K_robot: np.ndarray,
                          robot_T_ego: np.ndarray, size: tuple[int, int], radius: int = 5) -> np.ndarray:
    """Project with depth: back-project every ego pixel (pinhole, z forward), move it into the robot camera by the
    4x4 ``robot_T_ego``, splat it with a z-buffer, then inpaint the holes. Cameras: x right, y down, z forward."""
    h, w = size
    hv, wv = depth.shape
    v, u = np.mgrid[0:hv, 0:wv].astype(np.float64)
    rays = np.linalg.inv(K_ego) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    pts = rays * depth.ravel()
    pts_r = robot_T_ego[:3, :3] @ pts + robot_T_ego[:3, 3:4]
    z = pts_r[2]
    ok = (z > 1e-6) & np.isfinite(z) & (depth.ravel() > 0)
    proj = K_robot @ pts_r[:, ok]
    ur, vr = np.round(proj[0] / proj[2]).astype(int), np.round(proj[1] / proj[2]).astype(int)
    inside = (ur >= 0) & (ur < w) & (vr >= 0) & (vr < h)
    src = ego.reshape(-1, 3)[ok][inside]
    zr, ur, vr = z[ok][inside], ur[inside], vr[inside]
    order = np.argsort(-zr)  # far first, near last: the nearest point wins each pixel
    out = np.zeros((h, w, 3), np.uint8)
    valid = np.zeros((h, w), bool)
    out[vr[order], ur[order]] = src[order]
    valid[vr[order], ur[order]] = True
    return inpaint_holes(out, valid, radius)

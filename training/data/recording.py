"""A raw human recording before curation (paper Appendix "Dataset Curation"): the contract between the sim-data
generator (which makes them, defects included), the curation filters (which judge them) and the converter (which
retargets the curated segments into A_t through the teleop library and writes episodes).

Two streams on their own clocks, as a headset gives them:
  - the pose stream (tracker): ``pose_t`` [s], per side the controller / wrist pose (position [m], unit quaternion
    w, x, y, z), the tracked flag and the finger signals b^finger;
  - the video stream (ego or robot-view camera): ``video_t`` [s], per frame whether both hands are visible, the
    head (camera) position [m] and orientation (for locomotion removal and the head-rotation statistic), a
    sharpness score (blur), and the frames themselves per camera (uint8 H x W x 3), optional.

On disk (``save`` / ``load``; no pickle): ``<dir>/recording.json`` (metadata), ``<dir>/streams.npz`` (numeric arrays,
loaded with ``allow_pickle=False``), ``<dir>/frames/<camera>/<index:06d>.jpg``. ``load`` validates shapes and
values and raises ``RecordingError`` (a ValueError) naming the field.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from shared.action_layout import SIDES
from shared.episodes import SOURCES

FORMAT = "ew2d-human-recording"
VERSION = 1


class RecordingError(ValueError):
    pass


def _arr(name: str, value, shape: tuple, dtype=np.float64) -> np.ndarray:
    """``shape`` uses -1 for a free length; raises RecordingError naming ``name``."""
    a = np.asarray(value, dtype=dtype)
    if a.ndim != len(shape) or any(s != -1 and s != d for s, d in zip(shape, a.shape)):
        raise RecordingError(f"{name}: expected shape {shape} (-1 = any), got {a.shape}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise RecordingError(f"{name}: contains NaN or inf")
    return a


@dataclass
class HumanRecording:
    source: str  # "HB" | "HT" | "G" (shared.episodes.SOURCES, not "R")
    task: str
    instruction: str
    pose_t: np.ndarray  # (N,) s, increasing
    wrist_pos: dict[str, np.ndarray]  # side -> (N, 3) m
    wrist_quat: dict[str, np.ndarray]  # side -> (N, 4) w, x, y, z
    tracked: dict[str, np.ndarray]  # side -> (N,) bool
    fingers: dict[str, np.ndarray]  # side -> (N, F) finger signals
    video_t: np.ndarray  # (M,) s, increasing
    hands_visible: np.ndarray  # (M,) bool
    head_pos: np.ndarray  # (M, 3) m
    head_quat: np.ndarray  # (M, 4) w, x, y, z
    sharpness: np.ndarray  # (M,) higher = sharper (variance of the Laplacian)
    frames: dict[str, np.ndarray] = field(default_factory=dict)  # camera -> (M, H, W, 3) uint8
    meta: dict = field(default_factory=dict)  # seed, operator style, injected defects (ground truth for tests)

    def __post_init__(self):
        if self.source not in SOURCES or self.source == "R":
            raise RecordingError(f"source: expected one of {[s for s in SOURCES if s != 'R']}, got {self.source!r}")
        self.pose_t = _arr("pose_t", self.pose_t, (-1,))
        n = len(self.pose_t)
        if n and np.any(np.diff(self.pose_t) <= 0):
            raise RecordingError("pose_t: must increase strictly")
        for name in ("wrist_pos", "wrist_quat", "tracked", "fingers"):
            d = getattr(self, name)
            if set(d) != set(SIDES):
                raise RecordingError(f"{name}: expected sides {SIDES}, got {sorted(d)}")
        for s in SIDES:
            self.wrist_pos[s] = _arr(f"wrist_pos.{s}", self.wrist_pos[s], (n, 3))
            self.wrist_quat[s] = _arr(f"wrist_quat.{s}", self.wrist_quat[s], (n, 4))
            self.tracked[s] = _arr(f"tracked.{s}", self.tracked[s], (n,), bool)
            self.fingers[s] = _arr(f"fingers.{s}", self.fingers[s], (n, -1))
        self.video_t = _arr("video_t", self.video_t, (-1,))
        m = len(self.video_t)
        if m and np.any(np.diff(self.video_t) <= 0):
            raise RecordingError("video_t: must increase strictly")
        self.hands_visible = _arr("hands_visible", self.hands_visible, (m,), bool)
        self.head_pos = _arr("head_pos", self.head_pos, (m, 3))
        self.head_quat = _arr("head_quat", self.head_quat, (m, 4))
        self.sharpness = _arr("sharpness", self.sharpness, (m,))
        for cam, f in self.frames.items():
            self.frames[cam] = _arr(f"frames.{cam}", f, (m, -1, -1, 3), np.uint8)

    @property
    def duration_s(self) -> float:
        return float(self.video_t[-1] - self.video_t[0]) if len(self.video_t) > 1 else 0.0

    def save(self, root: str | Path) -> Path:
        """Write into ``root`` (created); a ``.partial`` folder renamed at the end, so a crash leaves no half."""
        root = Path(root)
        tmp = root.with_name(root.name + ".partial")
        (tmp / "frames").mkdir(parents=True, exist_ok=True)
        arrays = {"pose_t": self.pose_t, "video_t": self.video_t, "hands_visible": self.hands_visible,
                  "head_pos": self.head_pos, "head_quat": self.head_quat, "sharpness": self.sharpness}
        for s in SIDES:
            arrays |= {f"wrist_pos.{s}": self.wrist_pos[s], f"wrist_quat.{s}": self.wrist_quat[s],
                       f"tracked.{s}": self.tracked[s], f"fingers.{s}": self.fingers[s]}
        np.savez(tmp / "streams.npz", **arrays)
        for cam, frames in self.frames.items():
            d = tmp / "frames" / cam
            d.mkdir(parents=True, exist_ok=True)
            for i, img in enumerate(frames):
                cv2.imwrite(str(d / f"{i:06d}.jpg"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        (tmp / "recording.json").write_text(json.dumps(
            {"format": FORMAT, "version": VERSION, "source": self.source, "task": self.task,
             "instruction": self.instruction, "cameras": sorted(self.frames), "meta": self.meta}, indent=1))
        os.replace(tmp, root)
        return root

    @classmethod
    def load(cls, root: str | Path, frames: bool = True) -> "HumanRecording":
        root = Path(root)
        try:
            doc = json.loads((root / "recording.json").read_text())
            z = np.load(root / "streams.npz", allow_pickle=False)
        except (OSError, ValueError) as e:
            raise RecordingError(f"{root}: cannot read: {e}") from None
        if doc.get("format") != FORMAT or doc.get("version") != VERSION:
            raise RecordingError(f"{root}: format: expected {FORMAT} version {VERSION}")
        try:
            per_side = {k: {s: z[f"{k}.{s}"] for s in SIDES} for k in ("wrist_pos", "wrist_quat", "tracked", "fingers")}
            imgs = {}
            if frames:
                for cam in doc.get("cameras", []):
                    files = sorted((root / "frames" / cam).glob("*.jpg"))
                    imgs[cam] = np.stack([cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB) for f in files])
            return cls(source=doc["source"], task=doc.get("task", ""), instruction=doc.get("instruction", ""),
                       pose_t=z["pose_t"], video_t=z["video_t"], hands_visible=z["hands_visible"],
                       head_pos=z["head_pos"], head_quat=z["head_quat"], sharpness=z["sharpness"],
                       frames=imgs, meta=doc.get("meta", {}), **per_side)
        except KeyError as e:
            raise RecordingError(f"{root}: missing field {e}") from None


@dataclass(frozen=True)
class CuratedSegment:
    """One curated piece of a recording on the 30 Hz timeline (what curation hands the converter): timeline
    stamps ``t`` [s] and, per stamp, the nearest pose sample and video frame (indices into the recording's streams).
    Every stamp is valid (the filters split at invalid ones)."""

    t: np.ndarray  # (K,) s
    pose_idx: np.ndarray  # (K,) int
    video_idx: np.ndarray  # (K,) int

    def __post_init__(self):
        k = len(np.asarray(self.t))
        for name in ("pose_idx", "video_idx"):
            if np.asarray(getattr(self, name)).shape != (k,):
                raise RecordingError(f"{name}: expected shape ({k},) like t")

    @property
    def duration_s(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) > 1 else 0.0

"""The thresholds of the curation filters (paper Appendix "Dataset Curation and Diversity", paragraph "Auxiliary
metadata and quality filtering" and the alignment paragraph after it), one named field each.

Fields marked *paper* carry the paper's value; fields marked *ours* are choices the paper leaves open (it names the
check but gives no number, or needs a detail it does not spell out), documented beside each field.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass


class CurationError(ValueError):
    """A bad curation setting; the message names the field."""


@dataclass(frozen=True)
class CurationConfig:
    # -- recording-level filter (paper: "A recording-level filter ...") --------------------------------------
    min_clip_s: float = 5.0  # paper: non-overlapping clips of at least 5 s ...
    min_visible_ratio: float = 0.9  # paper: ... with the hands visible in at least 90 % of (video) frames
    locomotion_min_s: float = 1.0  # paper: locomotion intervals lasting at least 1.0 s ...
    locomotion_min_m: float = 1.0  # paper: ... with at least 1.0 m of horizontal displacement (head motion)
    locomotion_margin_s: float = 1.0  # paper: removed with their 1.0-s margins
    # ours: a video-frame step belongs to a locomotion interval when the head's horizontal speed exceeds this
    # (the paper reads locomotion from body metadata; we have head motion, its fallback, and need a start / end)
    locomotion_speed_mps: float = 0.3
    locomotion_merge_gap_s: float = 0.25  # ours: moving stretches this close are one interval (a step's pause)
    vertical_axis: int = 2  # ours: the world's up axis (MuJoCo: z), dropped for "horizontal" displacement
    # ours: "quality-control intervals with image blur" has no number in the paper. A frame is blurred when its
    # sharpness is below blur_ratio x the recording's blur_reference_quantile sharpness, or below min_sharpness
    # (absolute; 0 = off, since the Laplacian-variance scale depends on the camera and the scene). Measured on the
    # sim's 96x128 renders (HT, HB, G): clean frames stay above 0.41 x q0.9; a GaussianBlur of sigma 1 px drops a
    # frame to 0.04 x its own sharpness, sigma 2 px to 0.007
    blur_ratio: float = 0.2
    blur_reference_quantile: float = 0.9
    min_sharpness: float = 0.0
    min_valid_ratio: float = 0.5  # paper: recordings with a valid ratio below 0.5 are discarded
    # -- alignment (paper: "nearest-neighbor aligned on a shared 30-Hz timeline") ----------------------------
    timeline_hz: float = 30.0  # paper
    max_pose_error_s: float = 0.020  # paper: a frame is invalid if its pose timestamp error exceeds 20 ms
    max_video_error_s: float = 0.025  # paper: ... or its video timestamp error exceeds 25 ms
    min_episode_s: float = 2.0  # paper: continuous valid parts of at least 2 s become episodes

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise CurationError(f"CurationConfig.{f.name}: expected a finite number, got {v!r}")
        positive = ("min_clip_s", "locomotion_min_m", "locomotion_speed_mps", "timeline_hz",
                    "max_pose_error_s", "max_video_error_s")
        non_negative = ("locomotion_min_s", "locomotion_margin_s", "locomotion_merge_gap_s", "min_sharpness",
                        "min_episode_s")
        unit = ("min_visible_ratio", "blur_ratio", "blur_reference_quantile", "min_valid_ratio")
        for name in positive:
            if getattr(self, name) <= 0:
                raise CurationError(f"CurationConfig.{name}: expected > 0, got {getattr(self, name)!r}")
        for name in non_negative:
            if getattr(self, name) < 0:
                raise CurationError(f"CurationConfig.{name}: expected >= 0, got {getattr(self, name)!r}")
        for name in unit:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise CurationError(f"CurationConfig.{name}: expected within [0, 1], got {getattr(self, name)!r}")
        if self.vertical_axis not in (0, 1, 2) or not isinstance(self.vertical_axis, int):
            raise CurationError(f"CurationConfig.vertical_axis: expected 0, 1 or 2, got {self.vertical_axis!r}")

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "CurationConfig":
        raw = json.loads(text)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(raw) - names)
        if unknown:
            raise CurationError(f"CurationConfig.{unknown[0]}: unknown field (valid: {sorted(names)})")
        return cls(**raw)

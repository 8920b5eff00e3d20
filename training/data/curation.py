"""Curation of one raw human recording into episodes on the 30 Hz timeline (paper Appendix "Dataset Curation and
Diversity"), in the paper's order:

1. recording-level filter: keep the clips of >= 5 s with the hands visible in >= 90 % of frames; remove locomotion
   intervals (>= 1.0 s, >= 1.0 m of horizontal head displacement) with their 1.0 s margins; remove quality-control
   intervals (blurred frames, untracked hands). The valid ratio is the remaining duration / the full duration; a
   recording below 0.5 is discarded whole;
2. (the paper's clip-level VLM segmentation has no counterpart here: a sim recording is one task demonstration, so
   the parts the recording-level filter kept stand for the VLM's segments);
3. nearest-neighbour alignment of the pose and video streams on the timeline; a stamp is invalid when its nearest
   pose / video sample is more than 20 / 25 ms away; the kept parts are split at invalid stamps and the continuous
   parts of >= 2 s become ``CuratedSegment`` s.

Every filter works on timeline stamps (a stamp takes the flags of its nearest video frame / pose sample; the
locomotion intervals and their margins are in seconds), so the report counts frames of one timeline; a stamp
removed by several filters counts for the first in this order.

Where the paper is not specific (see ``CurationConfig`` for the numbers we chose): the paper asks for *either* hand
visible, the recording's ``hands_visible`` says whether both are, and that flag is what is tested; clips are found
greedily (``curation_filters.visible_clips``) before locomotion and quality control cut into them, and the 5 s is
not checked again afterwards (the paper's last length rule is the 2 s of an episode); a pose sample is valid when
both hands are tracked.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from training.data import curation_filters as F
from training.data.curation_config import CurationConfig, CurationError
from training.data.curation_report import FILTERS, CurationReport
from training.data.recording import CuratedSegment, HumanRecording

__all__ = ["CurationConfig", "CurationError", "CurationReport", "CurationResult", "curate", "rules_for"]


@dataclass(frozen=True)
class CurationResult:
    segments: list[CuratedSegment]
    report: CurationReport
    valid_ratio: float
    removed_by: np.ndarray  # (K,) per timeline stamp: the filter that removed it, "" where kept
    t: np.ndarray  # (K,) the timeline


def rules_for(config: CurationConfig) -> dict[str, str]:
    c = config
    values = dict(min_clip_s=c.min_clip_s, visible_pct=100 * c.min_visible_ratio, locomotion_min_s=c.locomotion_min_s,
                  locomotion_min_m=c.locomotion_min_m, locomotion_margin_s=c.locomotion_margin_s,
                  blur_ratio=c.blur_ratio, blur_q=c.blur_reference_quantile, min_sharpness=c.min_sharpness,
                  min_valid_ratio=c.min_valid_ratio, pose_ms=1000 * c.max_pose_error_s,
                  video_ms=1000 * c.max_video_error_s, min_episode_s=c.min_episode_s)
    return {name: rule.format(**values) for name, rule in FILTERS.items()}


def recording_flags(rec: HumanRecording, t: np.ndarray, pose_idx: np.ndarray, video_idx: np.ndarray,
                    config: CurationConfig) -> dict[str, np.ndarray]:
    """Per timeline stamp, the flag of each recording-level filter (True = to remove), in the paper's order."""
    c = config
    in_clip = F.visible_clips(rec.video_t, rec.hands_visible, c.min_clip_s, c.min_visible_ratio)
    walks = F.locomotion_intervals(rec.video_t, rec.head_pos, c.locomotion_min_s, c.locomotion_min_m,
                                   c.locomotion_speed_mps, c.locomotion_merge_gap_s, c.vertical_axis)
    blur = F.blurred(rec.sharpness, c.blur_ratio, c.blur_reference_quantile, c.min_sharpness)
    lost = F.untracked(rec.tracked)
    return {"hands_visible": ~in_clip[video_idx], "locomotion": F.within(t, walks, c.locomotion_margin_s),
            "blur": blur[video_idx], "untracked": lost[pose_idx] if len(lost) else np.ones(len(t), bool)}


def _ruined(rec: HumanRecording, t: np.ndarray) -> dict[str, np.ndarray]:
    """Per injected defect kind, the timeline stamps its ground truth says it ruined."""
    out: dict[str, np.ndarray] = {}
    for d in rec.meta.get("defects", []):
        mask = F.within(t, [tuple(s) for s in d.get("ruined", [])])
        out[d["kind"]] = out.get(d["kind"], np.zeros(len(t), bool)) | mask
    return out


def curate(recording: HumanRecording, config: CurationConfig | None = None) -> CurationResult:
    """Curate one recording: its episodes (``CuratedSegment`` s on the timeline) and a report of what each filter
    removed (see the module docstring for the order)."""
    c = config if config is not None else CurationConfig()
    if not isinstance(c, CurationConfig):
        raise CurationError(f"config: expected a CurationConfig, got {type(c).__name__}")
    rec = recording
    t = F.timeline(rec.video_t, c.timeline_hz)
    pose_idx, pose_err = F.nearest(rec.pose_t, t)
    video_idx, video_err = F.nearest(rec.video_t, t)
    removed_by = np.full(len(t), "", dtype="<U16")

    def apply(name: str, flag: np.ndarray) -> None:
        removed_by[(removed_by == "") & flag] = name

    for name, flag in recording_flags(rec, t, pose_idx, video_idx, c).items():
        apply(name, flag)
    valid_ratio = float(np.mean(removed_by == "")) if len(t) else 0.0
    rejected = valid_ratio < c.min_valid_ratio
    if rejected:
        apply("valid_ratio", np.ones(len(t), bool))
    apply("pose_timestamp", pose_err > c.max_pose_error_s + F.EPS)
    apply("video_timestamp", video_err > c.max_video_error_s + F.EPS)
    segments = []
    for a, b in F.runs(removed_by == ""):
        if t[b - 1] - t[a] < c.min_episode_s - F.EPS:
            removed_by[a:b] = "min_episode"
        else:
            segments.append(CuratedSegment(t=t[a:b].copy(), pose_idx=pose_idx[a:b].copy(),
                                           video_idx=video_idx[a:b].copy()))
    kept = removed_by == ""
    ruined = _ruined(rec, t)
    any_ruined = np.logical_or.reduce(list(ruined.values())) if ruined else np.zeros(len(t), bool)
    report = CurationReport(
        hz=c.timeline_hz, rules=rules_for(c), recordings=1, rejected=int(rejected), timeline_frames=len(t),
        removed={name: int(np.sum(removed_by == name)) for name in FILTERS}, kept_frames=int(kept.sum()),
        segments=len(segments), injected={k: int(m.sum()) for k, m in ruined.items()},
        injected_removed={k: int((m & ~kept).sum()) for k, m in ruined.items()},
        clean_removed=int((~kept & ~any_ruined).sum()) if ruined else 0)
    return CurationResult(segments=segments, report=report, valid_ratio=valid_ratio, removed_by=removed_by, t=t)

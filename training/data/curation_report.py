"""What curation removed, per filter, in 30 Hz timeline frames (and seconds = frames / hz); reports of many
recordings add up (``a + b``, ``CurationReport.total(reports)``) and render as a Markdown table.

Every timeline frame is counted once: by the first filter, in the paper's order, that removed it, or as kept, so
``sum(removed) + kept == timeline_frames``. Where recordings carry injected defects (``meta["defects"]``, see
``training.data.defects``), the report also counts, per defect kind, the timeline frames the defects ruined and how
many of them were removed, and how many clean frames were removed besides (short pieces, margins, the gate).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

# The filters in the order curation applies them (the paper's order), with the rule each applies.
FILTERS = {
    "hands_visible": "outside clips >= {min_clip_s:g} s with hands visible >= {visible_pct:g} %",
    "locomotion": "locomotion >= {locomotion_min_s:g} s and >= {locomotion_min_m:g} m, +-{locomotion_margin_s:g} s",
    "blur": "sharpness < {blur_ratio:g} x q{blur_q:g} (or < {min_sharpness:g})",
    "untracked": "a hand not tracked (malformed skeleton)",
    "valid_ratio": "recording's valid ratio < {min_valid_ratio:g}",
    "pose_timestamp": "pose timestamp error > {pose_ms:g} ms",
    "video_timestamp": "video timestamp error > {video_ms:g} ms",
    "min_episode": "valid part < {min_episode_s:g} s",
}


def _add(a: dict, b: dict) -> dict:
    return {k: a.get(k, 0) + b.get(k, 0) for k in list(a) + [k for k in b if k not in a]}


@dataclass(frozen=True)
class CurationReport:
    hz: float
    rules: dict[str, str]  # filter -> its rule with the thresholds used
    recordings: int = 0
    rejected: int = 0  # recordings discarded by the valid-ratio gate
    timeline_frames: int = 0
    removed: dict[str, int] = field(default_factory=dict)  # filter -> frames (FILTERS order)
    kept_frames: int = 0
    segments: int = 0
    injected: dict[str, int] = field(default_factory=dict)  # defect kind -> frames it ruined
    injected_removed: dict[str, int] = field(default_factory=dict)  # defect kind -> of those, frames removed
    clean_removed: int = 0  # removed frames no defect ruined (only counted when defects are recorded)

    def __add__(self, other: "CurationReport") -> "CurationReport":
        if abs(self.hz - other.hz) > 1e-9 or self.rules != other.rules:
            raise ValueError("CurationReport: cannot add reports made with different curation configs")
        return CurationReport(
            hz=self.hz, rules=self.rules, recordings=self.recordings + other.recordings,
            rejected=self.rejected + other.rejected, timeline_frames=self.timeline_frames + other.timeline_frames,
            removed=_add(self.removed, other.removed), kept_frames=self.kept_frames + other.kept_frames,
            segments=self.segments + other.segments, injected=_add(self.injected, other.injected),
            injected_removed=_add(self.injected_removed, other.injected_removed),
            clean_removed=self.clean_removed + other.clean_removed)

    @classmethod
    def total(cls, reports) -> "CurationReport":
        reports = list(reports)
        if not reports:
            raise ValueError("reports: expected at least one CurationReport")
        out = reports[0]
        for r in reports[1:]:
            out = out + r
        return out

    def to_dict(self) -> dict:
        """Plain JSON values (episode metadata)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, raw: dict) -> "CurationReport":
        return cls(**raw)

    def seconds(self, frames: int) -> float:
        return frames / self.hz

    def removed_s(self, name: str) -> float:
        return self.seconds(self.removed.get(name, 0))

    def to_markdown(self) -> str:
        total = max(self.timeline_frames, 1)
        lines = [f"Curation of {self.recordings} recordings ({self.seconds(self.timeline_frames):.1f} s on the "
                 f"{self.hz:g} Hz timeline): {self.rejected} rejected by the valid ratio, {self.segments} episodes "
                 f"kept ({self.seconds(self.kept_frames):.1f} s).", "",
                 "| filter | rule | frames removed | seconds removed | share |", "|---|---|---:|---:|---:|"]
        for name in FILTERS:
            n = self.removed.get(name, 0)
            rule = self.rules.get(name, "")
            lines.append(f"| {name} | {rule} | {n} | {self.seconds(n):.2f} | {100 * n / total:.1f} % |")
        lines.append(f"| kept | {self.segments} episodes | {self.kept_frames} | {self.seconds(self.kept_frames):.2f} "
                     f"| {100 * self.kept_frames / total:.1f} % |")
        lines.append(f"| total | | {self.timeline_frames} | {self.seconds(self.timeline_frames):.2f} | 100.0 % |")
        if self.injected:
            lines += ["", "| injected defect | ruined seconds | removed | kept |", "|---|---:|---:|---:|"]
            for kind in sorted(self.injected):
                n, r = self.injected[kind], self.injected_removed.get(kind, 0)
                lines.append(f"| {kind} | {self.seconds(n):.2f} | {self.seconds(r):.2f} | {self.seconds(n - r):.2f} |")
            lines.append(f"| (no defect) | | {self.seconds(self.clean_removed):.2f} | |")
        return "\n".join(lines)

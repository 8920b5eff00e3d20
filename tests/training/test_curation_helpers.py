"""A clean raw recording built by hand (no generator): a seated operator moving both wrists, pose at 90 Hz, video
at 30 Hz, head still, hands in view, every frame equally sharp. Shared by the curation and defect tests."""

from __future__ import annotations

import dataclasses

import numpy as np

from shared.action_layout import SIDES
from training.data.curation import curate
from training.data.curation_filters import within
from training.data.recording import HumanRecording


def clean_recording(duration_s: float = 40.0, pose_hz: float = 90.0, video_hz: float = 30.0,
                    frames_hw: tuple[int, int] | None = None, seed: int = 0) -> HumanRecording:
    rng = np.random.default_rng(seed)
    pt = np.arange(int(round(duration_s * pose_hz)) + 1) / pose_hz
    vt = np.arange(int(round(duration_s * video_hz)) + 1) / video_hz
    n, m = len(pt), len(vt)
    wrist = {s: np.stack([0.4 + 0.05 * np.sin(pt + k), 0.2 * (1 if s == "left" else -1) + 0.03 * np.cos(2 * pt),
                          1.0 + 0.02 * np.sin(3 * pt)], axis=1) for k, s in enumerate(SIDES)}
    frames = {}
    if frames_hw is not None:
        board = (np.indices(frames_hw).sum(axis=0) // 4 % 2 * 200 + 25).astype(np.uint8)
        frames["ego"] = np.repeat(np.repeat(board[None, :, :, None], m, 0), 3, 3)
        frames["ego"] = np.clip(frames["ego"] + rng.integers(0, 10, frames["ego"].shape), 0, 255).astype(np.uint8)
    return HumanRecording(
        source="HT", task="pick_place", instruction="pick up the cube", pose_t=pt, wrist_pos=wrist,
        wrist_quat={s: np.tile([1.0, 0, 0, 0], (n, 1)) for s in SIDES}, tracked={s: np.ones(n, bool) for s in SIDES},
        fingers={s: np.full((n, 6), 0.3) for s in SIDES}, video_t=vt, hands_visible=np.ones(m, bool),
        head_pos=np.tile([0.0, 0.0, 1.6], (m, 1)), head_quat=np.tile([1.0, 0, 0, 0], (m, 1)),
        sharpness=np.full(m, 100.0), frames=frames, meta={"seed": seed})


def replace(rec: HumanRecording, **changes) -> HumanRecording:
    return dataclasses.replace(rec, **changes)


def ruined_mask(rec: HumanRecording, t: np.ndarray) -> np.ndarray:
    spans = [tuple(s) for d in rec.meta.get("defects", []) for s in d["ruined"]]
    return within(t, spans)


def check_exact(rec: HumanRecording, expected_filter: str | tuple[str, ...], config=None):
    """Curate ``rec``; assert that exactly the stamps its defects ruined were removed, all by ``expected_filter``
    (or by the filters of a tuple)."""
    res = curate(rec, config)
    ruined = ruined_mask(rec, res.t)
    removed = res.removed_by != ""
    assert ruined.any(), "the crafted defect ruins nothing"
    np.testing.assert_array_equal(removed, ruined)
    expected = {expected_filter} if isinstance(expected_filter, str) else set(expected_filter)
    assert set(res.removed_by[removed]) == expected
    return res

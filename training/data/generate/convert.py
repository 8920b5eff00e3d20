"""A human recording -> episodes of the shared action space, through the teleop retargeting library (one code path):

  calibration   the controller pivot rho by ``calibrate_pivot`` on the recording's wrist sweep (paper eq. (21),
                Appendix A); R_a, the tracking frame -> robot world, from the headset's calibration (meta);
  retargeting   ``Retargeter`` on every pose sample: pivot correction, EMA / Slerp filter (eq. (22)), RelPose from
                the calibration pose t0 (eq. (7)) anchored at the robot's rest pose, dual-arm IK (preferring the
                rest posture near singular configurations, ``DEMO_POSTURE``) and H_hand (eq. (8));
  episodes      one per curated segment (``curate`` of training.data.curation; while that module is absent, the
                whole recording on the 30 Hz timeline), each 30 Hz stamp taking the action of its pose sample and
                the frames of its video frame; ``q_t`` = A_{t-1} (a human demo has no robot joints; at t = 0, A_0).

Raw signals stay with the episode: ``signals.parquet`` beside ``steps.parquet`` (one row per step: timeline stamp,
pose and video stamps, per side wrist position, quaternion w x y z, tracked flag, finger signals), written into
the episode's partial folder before the writer's atomic commit.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from services.teleop.calibration import calibrate_pivot
from services.teleop.expert_replay import OperatorGeometry
from services.teleop.filters import FilterParams
from services.teleop.hand import HandCalibration
from services.teleop.poses import SideInput, quat_to_matrix
from services.teleop.ik import DEMO_POSTURE
from services.teleop.retarget import RetargetConfig, Retargeter
from shared import action_layout as al
from shared.episodes import EpisodeStore
from shared.episodes.format import fsync_path
from training.data.curation_filters import nearest, timeline
from training.data.recording import CuratedSegment, HumanRecording

try:  # the curation filters (training/data/curation.py, another engineer's module, may not exist yet)
    from training.data.curation import curate
except ImportError:  # pragma: no cover - depends on the tree's state
    curate = None

SIGNALS_FILE = "signals.parquet"
HZ = al.CONTROL_HZ


def retargeter_for(recording: HumanRecording, hz: float = HZ, posture: dict | None = None) -> Retargeter:
    """The library's retargeter, calibrated for this recording (pivot from the sweep, R_a, hand layout), stepping
    at ``hz`` (the curation timeline). Its IK prefers the anchor's (the robot's rest) posture near singular
    configurations (``posture``: IKConfig fields, ``DEMO_POSTURE`` by default; ``{"posture_weight": 0.0}`` is exact
    IK): without it a person's small wrist deviations and the tracker's noise near the rest posture swing joints
    1, 4, 5, 6 by up to a radian (docs/action_alignment_study.md)."""
    posture = DEMO_POSTURE if posture is None else posture
    meta = recording.meta
    pivots = {}
    for side in al.SIDES:
        sweep = meta["calibration_sweep"][side]
        rots = [quat_to_matrix(q) for q in sweep["quat"]]
        pivots[side] = calibrate_pivot(np.asarray(sweep["pos"]), np.array(rots)).rho
    frame = OperatorGeometry(tracking_yaw=float(meta["geometry"]["tracking_yaw"])).robot_frame
    hand = HandCalibration.glove() if meta["tracker"]["hand"] == "glove" else HandCalibration.controller()
    config = RetargetConfig(frame=frame, hands={s: hand for s in al.SIDES}).with_dt(1.0 / hz)
    config = dataclasses.replace(config, filter=filter_at(1.0 / hz), ik=dataclasses.replace(config.ik, **posture))
    return Retargeter(config, pivots=pivots)


def filter_at(dt: float, base: FilterParams = FilterParams()) -> FilterParams:
    """The teleop filter (paper eq. (22), tuned at ``base.dt``) at another sample interval with the same time
    constants: alpha' = 1 - (1 - alpha)^(dt / base.dt) (an EMA of 0.35 at 90 Hz is 0.73 at 30 Hz), the hand
    command's EMA included."""
    k = dt / base.dt
    return dataclasses.replace(base, alpha_x=1 - (1 - base.alpha_x) ** k, alpha_q=1 - (1 - base.alpha_q) ** k,
                               alpha_hand=1 - (1 - base.alpha_hand) ** k, dt=dt)


def retarget_timeline(recording: HumanRecording, hz: float = HZ, retargeter: Retargeter | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(timeline stamps (K,), A_t (K, 24)): the retargeter stepped once per stamp of the recording's ``hz``
    timeline on the nearest pose sample; REST until both hands are first tracked (the calibration pose t0)."""
    r = retargeter or retargeter_for(recording, hz)
    t = timeline(recording.video_t, hz)
    idx = nearest(recording.pose_t, t)[0]
    out, started = np.empty((len(t), al.ACTION_DIM)), False
    for k, i in enumerate(idx):
        inputs = {s: SideInput.from_quat(recording.wrist_pos[s][i], recording.wrist_quat[s][i],
                                         recording.fingers[s][i], bool(recording.tracked[s][i])) for s in al.SIDES}
        if not started and all(inp.tracked for inp in inputs.values()):
            out[k], started = r.start(al.REST, inputs).action, True
        else:
            out[k] = r.step(inputs).action if started else al.REST
    return t, out


def whole_segment(recording: HumanRecording, hz: float = HZ) -> CuratedSegment:
    """No curation: the recording's span on the ``hz`` timeline, nearest pose sample and video frame per stamp."""
    t = timeline(recording.video_t, hz)
    return CuratedSegment(t, nearest(recording.pose_t, t)[0], nearest(recording.video_t, t)[0])


def segments_of(recording: HumanRecording, config=None) -> tuple[list[CuratedSegment], dict | None]:
    """Curated segments and the curation report (as a dict), or the whole recording when curation is absent."""
    if curate is None:
        return [whole_segment(recording)], None
    result = curate(recording, config)
    return list(result.segments), dataclasses.asdict(result.report)


def _signals_table(recording: HumanRecording, seg: CuratedSegment) -> pa.Table:
    p, v = np.asarray(seg.pose_idx), np.asarray(seg.video_idx)
    cols = {"step": pa.array(np.arange(len(p)), pa.int32()), "t": pa.array(np.asarray(seg.t, float)),
            "pose_t": pa.array(recording.pose_t[p]), "video_t": pa.array(recording.video_t[v]),
            "head_pos": pa.array(recording.head_pos[v].tolist(), pa.list_(pa.float64(), 3)),
            "head_quat": pa.array(recording.head_quat[v].tolist(), pa.list_(pa.float64(), 4))}
    for s in al.SIDES:
        cols[f"{s}_wrist_pos"] = pa.array(recording.wrist_pos[s][p].tolist(), pa.list_(pa.float64(), 3))
        cols[f"{s}_wrist_quat"] = pa.array(recording.wrist_quat[s][p].tolist(), pa.list_(pa.float64(), 4))
        cols[f"{s}_tracked"] = pa.array(recording.tracked[s][p])
        cols[f"{s}_fingers"] = pa.array(recording.fingers[s][p].tolist(), pa.list_(pa.float64()))
    return pa.table(cols)


def load_signals(episode_path: str | Path) -> pa.Table:
    return pq.read_table(Path(episode_path) / SIGNALS_FILE)


def write_episodes(store: EpisodeStore, recording: HumanRecording, segments: list[CuratedSegment],
                   timeline_actions: tuple[np.ndarray, np.ndarray], skip=frozenset(), **meta) -> list[Path]:
    """One committed episode per segment (indices in ``skip`` are left out: already in the store);
    ``timeline_actions`` from ``retarget_timeline`` (segment stamps lie on that timeline)."""
    tl, actions = timeline_actions
    rec_meta = {k: v for k, v in recording.meta.items() if k != "calibration_sweep"}
    out = []
    for i, seg in enumerate(segments):
        if i in skip:
            continue
        ks = nearest(tl, np.asarray(seg.t))[0]
        with store.begin_episode(source=recording.source, instruction=recording.instruction, task=recording.task,
                                 segment=i, segments_total=len(segments), q_source="previous_action",
                                 signals=SIGNALS_FILE, recording=rec_meta, **meta) as w:
            prev = None
            for t, k, vi in zip(seg.t, ks, seg.video_idx):
                a = actions[k]
                w.add_step(q=a if prev is None else prev, action=a, stamp_ns=int(round(float(t) * 1e9)),
                           images={c: f[int(vi)] for c, f in recording.frames.items()})
                prev = a
            pq.write_table(_signals_table(recording, seg), w.path / SIGNALS_FILE)
            fsync_path(w.path / SIGNALS_FILE)
        out.append(w.committed_path)
    return out

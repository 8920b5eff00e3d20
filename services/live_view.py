"""Live view: the loop's traffic recorded to a Rerun recording (``python -m services.launcher --rerun FILE.rrd``).

Open it with the Rerun viewer (``rerun FILE.rrd``, from the same ``rerun-sdk`` package). Entities, per robot:

    {robot}/camera/{name}      EncodedImage: the JPEG bytes as they came over the bus (no re-encoding), at most
                               ``camera_hz`` per camera (raw frames: Image)
    {robot}/q                  Scalars: the 24 joint positions of every observation
    {robot}/last_command       Scalars: the 24-dim command the robot sent on that tick
    {robot}/chunk/actions      Tensor (H x 24): every action chunk
    {robot}/chunk/inference_ms Scalars: chunk stamp - its observation's stamp
    {robot}/mode               TextLog: the robot's mode at every change (from its status)
    {robot}/takeover           TextLog: every takeover event (request / engaged / released / rejected)

Timelines: ``tick`` (the robot's control tick: observation ``header.seq``, chunk ``obs_seq``, status ``tick``) and
``stamp`` (the message's header stamp). rerun-sdk is optional: ``LiveView`` raises ``LiveViewUnavailable`` naming
the install line when it is missing.
"""

from __future__ import annotations

import collections
import threading
from pathlib import Path

import numpy as np

from shared.bus import Subscriber
from shared.keys import Keys
from shared.messages import ActionChunk, Observation, RobotStatus, TakeoverEvent

try:
    import rerun as rr
    from rerun.chunk import RrdReader
except ImportError as e:  # optional: only --rerun needs it
    rr, RrdReader, _RERUN_MISSING = None, None, str(e)

RERUN_PIN = "rerun-sdk==0.46.1"


class LiveViewUnavailable(RuntimeError):
    pass


def check_available() -> None:
    """LiveViewUnavailable (with the install line) when rerun-sdk is not installed."""
    if rr is None:
        raise LiveViewUnavailable(f"--rerun needs the rerun-sdk package ({_RERUN_MISSING}); install it with "
                                  f"'.venv/bin/pip install {RERUN_PIN}'")


class LiveView:
    """Subscribes to every robot's obs, chunks, status and takeover events on ``session`` and logs them to
    ``path`` (an .rrd file, written as it goes); ``close()`` flushes and finishes the file."""

    def __init__(self, session, keys: Keys, path: str | Path, camera_hz: float = 10.0, robot_id: str = "*"):
        check_available()
        if camera_hz <= 0:
            raise ValueError(f"camera_hz: must be > 0, got {camera_hz}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rec = rr.RecordingStream("egowild2dex_loop")
        self._rec.save(str(self.path))
        self._period_ns = int(1e9 / camera_hz)
        self._last_frame: dict[tuple[str, str], int] = {}
        self._modes: dict[str, str] = {}
        self._lock = threading.Lock()
        self.logged: collections.Counter = collections.Counter()  # (robot, kind) -> messages logged
        self._subs = [Subscriber(session, keys.robot_obs(robot_id), Observation, self._obs),
                      Subscriber(session, keys.robot_chunk(robot_id), ActionChunk, self._chunk),
                      Subscriber(session, keys.robot_status(robot_id), RobotStatus, self._status),
                      Subscriber(session, keys.robot_takeover(robot_id), TakeoverEvent, self._takeover)]

    def _at(self, tick: int, stamp_ns: int) -> None:
        self._rec.set_time("tick", sequence=int(tick))
        self._rec.set_time("stamp", timestamp=np.datetime64(int(stamp_ns), "ns"))

    def _obs(self, obs: Observation, key: str) -> None:
        r, stamp = obs.robot_id, obs.header.stamp_ns
        with self._lock:
            self._at(obs.header.seq, stamp)
            self._rec.log(f"{r}/q", rr.Scalars(np.asarray(obs.q, np.float64)))
            self._rec.log(f"{r}/last_command", rr.Scalars(np.asarray(obs.last_command, np.float64)))
            for name in obs.images:
                if stamp - self._last_frame.get((r, name), -self._period_ns) < self._period_ns:
                    continue
                self._last_frame[(r, name)] = stamp
                enc = obs.images.encoded(name)
                image = (rr.EncodedImage(contents=enc.data, media_type=f"image/{enc.format}") if enc is not None
                         else rr.Image(np.asarray(obs.images[name])))
                self._rec.log(f"{r}/camera/{name}", image)
            self.logged[r, "obs"] += 1

    def _chunk(self, chunk: ActionChunk, key: str) -> None:
        with self._lock:
            self._at(chunk.obs_seq, chunk.header.stamp_ns)
            self._rec.log(f"{chunk.robot_id}/chunk/actions", rr.Tensor(np.asarray(chunk.actions),
                                                                       dim_names=("step", "joint")))
            self._rec.log(f"{chunk.robot_id}/chunk/inference_ms",
                          rr.Scalars((chunk.header.stamp_ns - chunk.obs_stamp_ns) / 1e6))
            self.logged[chunk.robot_id, "chunk"] += 1

    def _status(self, status: RobotStatus, key: str) -> None:
        with self._lock:
            if self._modes.get(status.robot_id) == status.mode:
                return
            self._modes[status.robot_id] = status.mode
            self._at(status.tick, status.header.stamp_ns)
            self._rec.log(f"{status.robot_id}/mode", rr.TextLog(f"mode {status.mode}", level="INFO"))
            self.logged[status.robot_id, "mode"] += 1

    def _takeover(self, ev: TakeoverEvent, key: str) -> None:
        text = f"{ev.kind} operator={ev.operator_id or '-'} from={ev.header.source}" + (
            f": {ev.reason}" if ev.reason else "")
        with self._lock:
            self._rec.set_time("stamp", timestamp=np.datetime64(int(ev.header.stamp_ns), "ns"))
            level = "WARN" if ev.kind == "rejected" else "INFO"
            self._rec.log(f"{ev.robot_id}/takeover", rr.TextLog(text, level=level))
            self.logged[ev.robot_id, "takeover"] += 1

    def close(self, timeout: float = 10.0) -> None:
        for s in self._subs:
            s.close()
        with self._lock:
            self._rec.flush(timeout_sec=timeout)
            self._rec.disconnect()


def entity_rows(path: str | Path) -> dict[str, int]:
    """Rows per entity path in an .rrd file (``rerun.chunk.RrdReader``), e.g. {"/robot0/q": 312, ...}."""
    check_available()
    rows: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows

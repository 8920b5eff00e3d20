"""DAgger recorder (issue 9 item 7): a takeover recorded as an intervention-tagged episode (transport-free).

While a takeover is engaged the service calls ``add(obs, command, packet)`` once per control tick; each call is
one step of a ``shared.episodes`` episode (source "R"): the observation's images (the JPEG bytes as they arrived,
no second lossy encode), q and dq, the executed command as the step's action, the intervention flag. The raw
operator signals of every step go to ``signals.parquet`` beside ``steps.parquet`` in the same episode folder,
one row per step (``SIGNAL_COLUMNS``); ``load_signals(episode)`` reads them back.

Crash safety is the store's: the episode lives in its ``.partial-*`` folder until ``end()`` has written and
fsynced ``signals.parquet`` and the writer commits everything with one atomic rename. A recorder killed at any
moment leaves every earlier episode intact and the unfinished one aside as a partial folder; ``abort()`` deletes
it. Bad input raises ``RecordError`` naming the field before anything of that step is written.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from services.teleop.packet import OperatorPacket, SidePacket
from shared import action_layout as al
from shared.episodes import Episode, EpisodeFormatError, EpisodeStore, EpisodeWriter
from shared.episodes.format import CAMERA_NAME, fsync_path
from shared.images import ImageSet
from shared.kit.types import ID_RE
from shared.messages import Observation

SOURCE = "R"  # robot episodes (paper Alg. 1); the intervention tag tells DAgger data from autonomous rollouts
RESERVED_META = frozenset((  # the writer's and the recorder's own metadata keys
    "source instruction task image_format started_ns finished_ns num_steps cameras has_dq seed robot_id operator_id "
    "intervention intervention_steps success reason recorder signals fps").split())


class RecordError(ValueError):
    """Bad input to the recorder; ``field`` names it (``command``, ``obs.robot_id``, ``packet.operator_id``...)."""

    def __init__(self, field: str, problem: str):
        self.field = field
        super().__init__(f"{field}: {problem}")


def _check(field: str, ok: bool, problem: str) -> None:
    if not ok:
        raise RecordError(field, problem)


def _command(command: Any) -> np.ndarray:
    try:
        a = np.asarray(command, dtype=np.float32)
    except (TypeError, ValueError):
        raise RecordError("command", f"expected {al.ACTION_DIM} numbers, got {type(command).__name__}") from None
    if a.shape != (al.ACTION_DIM,):
        raise RecordError("command", f"must have shape ({al.ACTION_DIM},), got {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise RecordError("command", f"contains NaN or Inf at {[al.NAMES[i] for i in bad[:4]]}")
    return a


class DaggerRecorder:
    """Records takeovers into the episode store at ``store_root``; one episode open at a time, one thread.

    ``cameras``: the cameras to keep (None: every camera of the first observation). As a context manager (the
    recorder itself, or ``with recorder.begin(...)``), leaving the block commits an open episode (success
    unknown) and an exception leaves it aside as a partial folder, like ``EpisodeWriter``.
    """

    def __init__(self, store_root: str | Path, *, fps: float = al.CONTROL_HZ, cameras: tuple[str, ...] | None = None):
        cameras = None if cameras is None else tuple(cameras)
        for c in cameras or ():
            _check("cameras", isinstance(c, str) and bool(CAMERA_NAME.match(c)), f"bad camera name {c!r}")
        self.store = EpisodeStore(store_root, fps=fps)
        if float(self.store.info.get("fps", fps)) != float(fps):
            raise RecordError("fps", f"{fps} differs from the dataset's {self.store.info['fps']} at {store_root}")
        self.fps = float(fps)
        self.cameras = cameras
        self._writer: EpisodeWriter | None = None
        self._rows: list[dict] = []
        self._interventions = 0
        self._robot_id = self._operator_id = ""

    @property
    def recording(self) -> bool:
        return self._writer is not None

    def __len__(self) -> int:
        """Steps recorded in the open episode (0 when none is open)."""
        return len(self._rows)

    def begin(self, robot_id: str, operator_id: str, instruction: str, task: str, seed: int | None = None,
              extra_meta: dict | None = None) -> DaggerRecorder:
        """Open an episode for a takeover that has just engaged. Returns the recorder (usable with ``with``)."""
        if self._writer is not None:
            raise RuntimeError("an episode is already being recorded: end() or abort() it first")
        for name, v in (("robot_id", robot_id), ("operator_id", operator_id)):
            _check(name, isinstance(v, str) and bool(ID_RE.match(v)), f"must match [A-Za-z0-9_.-]{{1,64}}, got {v!r}")
        for name, v in (("instruction", instruction), ("task", task)):
            _check(name, isinstance(v, str), f"expected a string, got {type(v).__name__}")
        _check("seed", seed is None or (isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)),
               f"expected an integer or None, got {seed!r}")
        extra = dict(extra_meta or {})
        for k in extra:
            if not isinstance(k, str) or k in RESERVED_META:
                raise RecordError(f"extra_meta.{k}", "reserved or not a string key; reserved: "
                                  + ", ".join(sorted(RESERVED_META)))
        try:
            json.dumps(extra)
        except (TypeError, ValueError) as e:
            raise RecordError("extra_meta", f"must be JSON-serialisable ({e})") from None
        self._writer = self.store.begin_episode(
            source=SOURCE, instruction=instruction, task=task, seed=None if seed is None else int(seed),
            robot_id=robot_id, operator_id=operator_id, intervention=True, recorder="dagger", fps=self.fps,
            signals=SIGNALS_FILE, **extra)
        self._rows, self._interventions, self._robot_id, self._operator_id = [], 0, robot_id, operator_id
        return self

    def add(self, obs: Observation, command: np.ndarray, packet: OperatorPacket | None,
            intervention: bool = True) -> int:
        """One control tick: ``obs`` as the robot saw it, ``command`` (24,) the command executed, ``packet`` the
        operator sample it came from (None: none this tick, e.g. held). Returns the step index."""
        w = self._require_open()
        _check("obs", isinstance(obs, Observation), f"expected an Observation, got {type(obs).__name__}")
        _check("obs.robot_id", obs.robot_id == self._robot_id,
               f"{obs.robot_id!r} is not the recorded robot {self._robot_id!r}")
        action = _command(command)
        _check("packet", packet is None or isinstance(packet, OperatorPacket),
               f"expected an OperatorPacket or None, got {type(packet).__name__}")
        _check("packet.operator_id", packet is None or packet.operator_id == self._operator_id,
               f"{getattr(packet, 'operator_id', '')!r} is not the recorded operator {self._operator_id!r}")
        _check("intervention", isinstance(intervention, (bool, np.bool_)),
               f"expected true or false, got {intervention!r}")
        images = self._images(obs)
        row = signal_row(len(self._rows), obs, packet)
        step = w.add_step(q=obs.q, dq=obs.dq, action=action, images=images, intervention=bool(intervention),
                          instruction=obs.instruction or None, stamp_ns=obs.header.stamp_ns)
        self._rows.append(row)
        self._interventions += bool(intervention)
        return step

    def _images(self, obs: Observation) -> ImageSet:
        """The kept cameras, each in the form it arrived (EncodedImage: written as is)."""
        src = obs.images
        names = tuple(src) if self.cameras is None else self.cameras
        missing = [c for c in names if c not in src]
        if missing:
            raise RecordError(f"obs.images.{missing[0]}", f"missing; the recorder keeps {names}, obs has {tuple(src)}")
        return ImageSet({c: (src.encoded(c) or src[c]) if isinstance(src, ImageSet) else src[c] for c in names})

    def end(self, success: bool | None, reason: str = "") -> int | None:
        """Commit the open episode (None and nothing written when it has no step); returns its index."""
        w = self._require_open()
        _check("success", success is None or isinstance(success, (bool, np.bool_)),
               f"expected true, false or None, got {success!r}")
        _check("reason", isinstance(reason, str), f"expected a string, got {type(reason).__name__}")
        if not self._rows:
            self.abort()
            return None
        rows, self._writer, self._rows = self._rows, None, []
        w.set_meta(success=None if success is None else bool(success), reason=reason,
                   intervention_steps=self._interventions)
        path = w.path / SIGNALS_FILE
        pq.write_table(signals_table(rows), path)  # inside the partial folder: committed by the same rename
        fsync_path(path)
        return int(w.commit().name.split("_")[-1])

    def abort(self) -> bool:
        """Discard the open episode (its partial folder is deleted). False when none was open."""
        w, self._writer, self._rows = self._writer, None, []
        if w is None:
            return False
        shutil.rmtree(w.path, ignore_errors=True)
        return True

    def _require_open(self) -> EpisodeWriter:
        if self._writer is None:
            raise RuntimeError("no episode is being recorded: call begin() when the takeover engages")
        return self._writer

    def __enter__(self) -> DaggerRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._writer is not None:
            if exc_type is None:
                self.end(None, "recorder closed")
            else:  # keep it aside as a partial folder, like EpisodeWriter
                self._writer, self._rows = None, []
        return False


# signals.parquet: one row per step, the raw operator sample of that step (nulls where the step had none)
SIGNALS_FILE = "signals.parquet"
_F64 = pa.float64()
_SIDE_FIELDS = (("pos", pa.list_(_F64, 3)), ("quat_wxyz", pa.list_(_F64, 4)), ("tracked", pa.bool_()),
                ("fingers", pa.list_(_F64)))
SIGNALS_SCHEMA = pa.schema([
    ("step", pa.int32()), ("obs_seq", pa.int64()), ("obs_step", pa.int64()), ("has_packet", pa.bool_()),
    ("seq", pa.int64()), ("device_ns", pa.int64()), ("arrival_ns", pa.int64()), ("transport", pa.string()),
    ("stream", pa.string()), *[(f"{s}_{k}", t) for s in al.SIDES for k, t in _SIDE_FIELDS],
    ("buttons", pa.map_(pa.string(), _F64)),
])
SIGNAL_COLUMNS = tuple(SIGNALS_SCHEMA.names)


def signal_row(step: int, obs: Observation, packet: OperatorPacket | None) -> dict:
    row = {"step": step, "obs_seq": obs.header.seq, "obs_step": obs.step, "has_packet": packet is not None}
    if packet is not None:
        row.update(seq=packet.seq, device_ns=packet.device_ns, arrival_ns=packet.arrival_ns,
                   transport=packet.transport, stream=packet.stream, buttons=list(packet.buttons.items()))
        for s in al.SIDES:
            p = packet.side(s)
            row.update({f"{s}_pos": p.position.tolist(), f"{s}_quat_wxyz": p.quat_wxyz.tolist(),
                        f"{s}_tracked": p.tracked, f"{s}_fingers": p.fingers.tolist()})
    return row


def signals_table(rows: list[dict]) -> pa.Table:
    return pa.Table.from_pylist(rows, schema=SIGNALS_SCHEMA)


def _ints(table: pa.Table, name: str) -> np.ndarray:
    return pc.fill_null(table.column(name), -1).to_numpy().astype(np.int64)


def _vectors(table: pa.Table, name: str, n: int) -> np.ndarray:
    return np.array([[np.nan] * n if v is None else v for v in table.column(name).to_pylist()],
                    np.float64).reshape(-1, n)


@dataclass(frozen=True, eq=False)
class OperatorSignals:
    """The raw operator signals of a recorded episode, one entry per step. Where a step had no packet
    (``has_packet`` False): -1 in ``seq`` / ``device_ns`` / ``arrival_ns``, NaN poses, ``tracked`` False, None in
    the lists. ``table`` is the parquet table itself."""

    table: pa.Table
    operator_id: str
    step: np.ndarray
    obs_seq: np.ndarray
    has_packet: np.ndarray
    seq: np.ndarray
    device_ns: np.ndarray
    arrival_ns: np.ndarray
    pos: dict[str, np.ndarray]  # side -> (T, 3) [m]
    quat_wxyz: dict[str, np.ndarray]  # side -> (T, 4)
    tracked: dict[str, np.ndarray]  # side -> (T,) bool
    fingers: dict[str, list[np.ndarray | None]]
    buttons: list[dict[str, float] | None]

    def __len__(self) -> int:
        return len(self.step)

    def packet(self, t: int) -> OperatorPacket | None:
        """Step ``t``'s sample rebuilt as an ``OperatorPacket`` (None where the step had none)."""
        if not self.has_packet[t]:
            return None
        row = self.table.slice(t, 1).to_pylist()[0]
        sides = {s: SidePacket(self.pos[s][t], self.quat_wxyz[s][t], bool(self.tracked[s][t]), self.fingers[s][t],
                               side=s) for s in al.SIDES}
        return OperatorPacket(self.operator_id, int(self.seq[t]), int(self.device_ns[t]), int(self.arrival_ns[t]),
                              sides["left"], sides["right"], self.buttons[t], row["transport"], row["stream"])


def load_signals(episode: Episode) -> OperatorSignals:
    """The operator signals recorded beside ``episode``'s steps (``signals.parquet``)."""
    path = Path(episode.path) / SIGNALS_FILE
    if not path.is_file():
        raise EpisodeFormatError(f"{episode.path}: no {SIGNALS_FILE} (not an episode of the DAgger recorder)")
    try:
        table = pq.read_table(path)
    except (ValueError, OSError) as e:
        raise EpisodeFormatError(f"{path}: unreadable ({e})") from None
    missing = [c for c in SIGNAL_COLUMNS if c not in table.column_names]
    if missing or table.num_rows != len(episode):
        raise EpisodeFormatError(f"{path}: {table.num_rows} rows for {len(episode)} steps, missing columns {missing}")
    has = table.column("has_packet").to_numpy(zero_copy_only=False).astype(bool)
    fingers = {s: [None if v is None else np.asarray(v, np.float64) for v in table.column(f"{s}_fingers").to_pylist()]
               for s in al.SIDES}
    return OperatorSignals(
        table=table, operator_id=str(episode.meta.get("operator_id", "")), step=_ints(table, "step"),
        obs_seq=_ints(table, "obs_seq"), has_packet=has, seq=_ints(table, "seq"),
        device_ns=_ints(table, "device_ns"), arrival_ns=_ints(table, "arrival_ns"),
        pos={s: _vectors(table, f"{s}_pos", 3) for s in al.SIDES},
        quat_wxyz={s: _vectors(table, f"{s}_quat_wxyz", 4) for s in al.SIDES},
        tracked={s: pc.fill_null(table.column(f"{s}_tracked"), False).to_numpy(zero_copy_only=False).astype(bool)
                 for s in al.SIDES},
        fingers=fingers,
        buttons=[None if b is None else dict(b) for b in table.column("buttons").to_pylist()],
    )


__all__ = ["SIGNAL_COLUMNS", "SIGNALS_FILE", "DaggerRecorder", "OperatorSignals", "RecordError", "load_signals"]

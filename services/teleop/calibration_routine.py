"""The operator's controller-pivot calibration routine, run once per operator (paper eq. (21), Appendix A), and
the file it is kept in.

The operator keeps each wrist still and turns the hand about at least two axes for ``duration_s``; every new
tracked sample of a side is one pose (x^c_k, Q^c_k); at the end ``calibrate_pivot`` solves for the pivot rho* and
the wrist centre per side. A side is refused (the routine fails, naming it) with fewer than ``min_poses`` poses,
rotations without the spread that makes rho observable, or an RMS residual above ``max_residual`` (the wrist
moved). On success the pivots go into the retargeter (``TakeoverSession`` re-anchors its preview) and, when the
service has a calibration file, into it (atomic replace) so that the next start loads them.

    routine = PivotRoutine(("left", "right"), duration_s=5.0, started=now)
    routine.feed(packet)                  # every accepted packet while it runs
    if routine.due(now): result = routine.finish()    # {side: PivotCalibration}; ValueError naming what failed
    save_calibration(path, operator_id, result); load_calibration(path) -> {side: rho}
"""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from services.teleop.calibration import PivotCalibration, calibrate_pivot
from services.teleop.packet import OperatorPacket
from shared.action_layout import SIDES

FORMAT = "ew2d-teleop-calibration"
VERSION = 1
DEFAULT_DURATION_S = 5.0
MIN_POSES = 30  # ~1 s of 30 Hz samples per side
MAX_RESIDUAL = 0.01  # m: RMS scatter of the wrist centre; above this the wrist moved during the routine


def check_sides(sides: Iterable[str]) -> tuple[str, ...]:
    sides = tuple(dict.fromkeys(sides))
    bad = [s for s in sides if s not in SIDES]
    if not sides or bad:
        raise ValueError(f"sides: expected a non-empty subset of {SIDES}, got {list(sides)}")
    return sides


class PivotRoutine:
    def __init__(self, sides: Iterable[str], duration_s: float, started: float, min_poses: int = MIN_POSES,
                 max_residual: float = MAX_RESIDUAL):
        if not 0.5 <= duration_s <= 60.0:
            raise ValueError(f"duration_s: must be within [0.5, 60] s, got {duration_s}")
        self.sides, self.duration_s, self.started = check_sides(sides), float(duration_s), started
        self.min_poses, self.max_residual = min_poses, max_residual
        self.positions: dict[str, list[np.ndarray]] = {s: [] for s in self.sides}
        self.rotations: dict[str, list[np.ndarray]] = {s: [] for s in self.sides}
        self._last: OperatorPacket | None = None

    def feed(self, packet: OperatorPacket | None) -> None:
        """One accepted packet (a packet fed twice, e.g. on a bridged tick, counts once)."""
        if packet is None or packet is self._last:
            return
        self._last = packet
        for side in self.sides:
            p = packet.side(side)
            if p.tracked:
                self.positions[side].append(np.array(p.position, float))
                self.rotations[side].append(p.rotation)

    def due(self, now: float) -> bool:
        return now - self.started >= self.duration_s

    def counts(self) -> dict[str, int]:
        return {s: len(v) for s, v in self.positions.items()}

    def finish(self) -> dict[str, PivotCalibration]:
        """The pivot of every side, or a ValueError naming the side and why."""
        out = {}
        for side in self.sides:
            n = len(self.positions[side])
            if n < self.min_poses:
                raise ValueError(f"{side}: {n} tracked poses in {self.duration_s:g} s, need {self.min_poses}")
            try:
                cal = calibrate_pivot(np.array(self.positions[side]), np.array(self.rotations[side]))
            except ValueError as e:
                raise ValueError(f"{side}: {e}") from None
            if cal.residual > self.max_residual:
                raise ValueError(f"{side}: the wrist moved (residual {cal.residual * 1000:.1f} mm above "
                                 f"{self.max_residual * 1000:.1f} mm): keep it still and turn the hand")
            out[side] = cal
        return out


def calibration_json(operator_id: str, result: Mapping[str, PivotCalibration], poses: Mapping[str, int]) -> dict:
    return {"format": FORMAT, "version": VERSION, "operator_id": operator_id, "created_unix": time.time(),
            "sides": {s: {"rho": [float(v) for v in c.rho], "wrist_centre": [float(v) for v in c.wrist_centre],
                          "residual_m": float(c.residual), "poses": int(poses.get(s, 0))}
                      for s, c in result.items()}}


def save_calibration(path: str | Path, doc: dict) -> None:
    """Merge ``doc``'s sides into the file at ``path`` (a side calibrated earlier and not now is kept); atomic. An
    unreadable old file is kept as ``<name>.bad`` and replaced."""
    path = Path(path)
    old = {"sides": {}}
    if path.exists():
        try:
            old = load_calibration_doc(path)
        except ValueError:
            os.replace(path, path.with_name(path.name + ".bad"))
    merged = {**doc, "sides": {**old.get("sides", {}), **doc["sides"]}}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(merged, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load_calibration_doc(path: str | Path) -> dict:
    """The calibration file, validated: a ValueError names the path and the field."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"calibration {path}: cannot read: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("version") != VERSION:
        raise ValueError(f"calibration {path}: format: expected {FORMAT} version {VERSION}")
    sides = doc.get("sides")
    if not isinstance(sides, dict) or not set(sides) <= set(SIDES):
        raise ValueError(f"calibration {path}: sides: expected a mapping with keys in {SIDES}")
    for side, entry in sides.items():
        rho = np.asarray(entry.get("rho") if isinstance(entry, dict) else None, dtype=object)
        if rho.shape != (3,) or not all(isinstance(v, (int, float)) and np.isfinite(v) for v in rho):
            raise ValueError(f"calibration {path}: sides.{side}.rho: expected 3 finite numbers")
    return doc


def load_calibration(path: str | Path) -> dict[str, np.ndarray]:
    """{side: rho} from the calibration file."""
    return {s: np.asarray(e["rho"], float) for s, e in load_calibration_doc(path)["sides"].items()}


class CalibrationControl:
    """The routine's life in the service: ``start`` from any thread (HTTP, a button), ``tick`` from the control
    loop once per tick; ``status()`` for HTTP. A routine asked for while the robot is held fails (release first);
    a second one while one runs is refused."""

    def __init__(self, operator_id: str, clock, path: str | Path | None = None):
        self.operator_id, self.clock, self.path = operator_id, clock, None if path is None else Path(path)
        self._wish: PivotRoutine | None = None
        self._routine: PivotRoutine | None = None
        self._status: dict = {"state": "none", "file": None if path is None else str(path)}
        self._lock = threading.Lock()

    @property
    def running(self) -> bool:
        with self._lock:
            return self._routine is not None or self._wish is not None

    def start(self, duration_s: float = DEFAULT_DURATION_S, sides: Iterable[str] = SIDES) -> None:
        """Queue a routine (ValueError naming a bad argument; RuntimeError when one is already running)."""
        routine = PivotRoutine(sides, duration_s, started=self.clock())
        with self._lock:
            if self._routine is not None or self._wish is not None:
                raise RuntimeError("calibration: a routine is already running")
            self._wish = routine

    def tick(self, packet: OperatorPacket | None, now: float, held: bool) -> dict[str, PivotCalibration] | None:
        """Feed this tick's packet; the calibration when a routine has just succeeded, else None."""
        with self._lock:
            wish, self._wish = self._wish, None
        if wish is not None:
            if held:
                self._set({"state": "failed", "error": "the robot is held by this operator: release it first"})
            else:
                wish.started = now
                self._routine = wish
                self._set({"state": "running", "sides": list(wish.sides), "duration_s": wish.duration_s})
        r = self._routine
        if r is None:
            return None
        r.feed(packet)
        if not r.due(now):
            self._set({**self._status, "poses": r.counts()})
            return None
        self._routine = None
        try:
            result = r.finish()
            doc = calibration_json(self.operator_id, result, r.counts())
            if self.path is not None:
                save_calibration(self.path, doc)
        except (ValueError, OSError) as e:
            self._set({"state": "failed", "error": str(e), "poses": r.counts()})
            return None
        self._set({"state": "done", **{k: doc[k] for k in ("created_unix", "sides")}})
        return result

    def _set(self, status: dict) -> None:
        with self._lock:
            self._status = {**status, "file": None if self.path is None else str(self.path)}

    def status(self) -> dict:
        with self._lock:
            return dict(self._status)

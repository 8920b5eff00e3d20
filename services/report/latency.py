"""obs -> chunk -> command latency from message stamps (transport-free: fed the decoded messages).

Every process stamps with the same wall clock (``time.time_ns``), so the stages are differences of stamps:

    inference   chunk.header.stamp_ns - chunk.obs_stamp_ns   the observation's publication to the chunk's
    delivery    status.header.stamp_ns - chunk.header.stamp_ns  the chunk's publication to the robot status of
                                                                 the tick that applied it
    total       status.header.stamp_ns - chunk.obs_stamp_ns

A control tick takes the chunks that arrived since the last one from the robot's inbox: it applies the newest and
counts it in ``counters["chunks_received"]``; older ones are dropped as superseded. So each status whose count
went up by n names the tick that took the newest n chunks that had arrived (seen here by then, in arrival order:
one router, one order); older ones waiting are counted ``superseded`` and left out of the command stages. A chunk
the robot counted before it reached this process gets that status when it arrives, unless it was published after
that status: then the robot's chunk never reached this process (``missed``: the bus drops samples to a
congested subscriber). The robot publishes its status
every ``status_every`` ticks (the launcher asks for every tick when it records), which bounds the resolution of
``delivery``. Each chunk is matched to the observation it answers
(``obs_stamp_ns`` == the stamp of the observation with ``header.seq == obs_seq``) when that one was seen.
"""

from __future__ import annotations

import collections
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from shared.messages import ActionChunk, Observation, RobotStatus

OBS_HISTORY = 512  # observation stamps kept per robot for matching


@dataclass
class _Robot:
    obs: collections.OrderedDict = field(default_factory=collections.OrderedDict)  # seq -> stamp_ns
    pending: list = field(default_factory=list)  # records of chunks not yet taken, in arrival order
    owed: int = 0  # chunks the robot took before they reached us
    received: int = 0  # the robot's chunks_received in its latest status
    last_status_ns: int = 0
    last_tick: int = 0


class LatencyTracker:
    """``on_obs`` / ``on_chunk`` / ``on_status`` from the bus callbacks (thread-safe); ``records`` and ``stats()``."""

    def __init__(self, max_records: int = 20_000):
        self.max_records = max_records
        self.records: list[dict] = []  # one per chunk: stamps and stages in ms (delivery/total None until taken)
        self.obs_seen = 0
        self.unmatched_obs = 0  # chunks answering an observation not seen here
        self.superseded = 0  # chunks dropped by the robot for a newer one on the same tick
        self.missed = 0  # chunks the robot took that never reached this process (dropped on a congested link)
        self.robot_restarts = 0  # a robot's counters went back (robot_sim restarted)
        self._robots: dict[str, _Robot] = collections.defaultdict(_Robot)
        self._lock = threading.Lock()

    def on_obs(self, obs: Observation) -> None:
        with self._lock:
            r = self._robots[obs.robot_id]
            r.obs[obs.header.seq] = obs.header.stamp_ns
            while len(r.obs) > OBS_HISTORY:
                r.obs.popitem(last=False)
            self.obs_seen += 1

    def on_chunk(self, chunk: ActionChunk, arrived_ns: int | None = None) -> None:
        """``arrived_ns``: when it reached this process (default now)."""
        with self._lock:
            r = self._robots[chunk.robot_id]
            matched = r.obs.get(chunk.obs_seq) == chunk.obs_stamp_ns
            self.unmatched_obs += not matched
            rec = {"robot": chunk.robot_id, "obs_seq": chunk.obs_seq, "obs_ns": chunk.obs_stamp_ns,
                   "chunk_ns": chunk.header.stamp_ns, "arrived_ns": time.time_ns() if arrived_ns is None
                   else arrived_ns, "matched_obs": matched, "inference_ms": (chunk.header.stamp_ns -
                                                                             chunk.obs_stamp_ns) / 1e6,
                   "applied_ns": None, "applied_tick": None, "delivery_ms": None, "total_ms": None}
            if len(self.records) < self.max_records:
                self.records.append(rec)
            if r.owed and r.last_status_ns < rec["chunk_ns"]:
                self.missed += r.owed  # the chunks the robot took were not this one: they never reached us
                r.owed = 0
            if r.owed:
                r.owed -= 1
                self._applied(rec, r.last_status_ns, r.last_tick)
            else:
                r.pending.append(rec)

    def on_status(self, status: RobotStatus) -> None:
        with self._lock:
            r = self._robots[status.robot_id]
            count, stamp = int(status.counters.get("chunks_received", 0)), status.header.stamp_ns
            if count < r.received:  # a new robot process: its count starts again
                self.robot_restarts += 1
                r.pending, r.owed, r.received = [], 0, 0
            taken = count - r.received
            r.received, r.last_status_ns, r.last_tick = count, stamp, status.tick
            if taken <= 0:
                return
            arrived = [p for p in r.pending if p["arrived_ns"] <= stamp] or list(r.pending)
            applied = arrived[-taken:]
            dropped = arrived[:-taken] if len(arrived) > taken else []
            for rec in applied:
                self._applied(rec, stamp, status.tick)
            self.superseded += len(dropped)
            gone = {id(p) for p in applied + dropped}
            r.pending = [p for p in r.pending if id(p) not in gone]
            r.owed += taken - len(applied)

    @staticmethod
    def _applied(rec: dict, stamp_ns: int, tick: int) -> None:
        rec["applied_ns"], rec["applied_tick"] = stamp_ns, tick
        rec["delivery_ms"] = (stamp_ns - rec["chunk_ns"]) / 1e6
        rec["total_ms"] = (stamp_ns - rec["obs_ns"]) / 1e6

    def stage(self, name: str) -> np.ndarray:
        """The values of one stage (``inference_ms``, ``delivery_ms``, ``total_ms``) over the applied records."""
        with self._lock:
            return np.asarray([r[name] for r in self.records if r[name] is not None], float)

    def stats(self) -> dict:
        """Per stage: n, p50, p95, max (ms); and how many chunks were seen, applied, matched to an observation."""
        out: dict = {}
        for name in ("inference_ms", "delivery_ms", "total_ms"):
            v = self.stage(name)
            out[name] = ({"n": int(v.size), "p50": float(np.percentile(v, 50)), "p95": float(np.percentile(v, 95)),
                          "max": float(v.max())} if v.size else {"n": 0})
        with self._lock:
            out |= {"chunks": len(self.records), "applied": sum(r["applied_ns"] is not None for r in self.records),
                    "superseded": self.superseded, "missed": self.missed,
                    "matched_obs": sum(r["matched_obs"] for r in self.records), "obs_seen": self.obs_seen,
                    "robot_restarts": self.robot_restarts}
        return out

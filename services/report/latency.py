"""obs -> chunk -> command latency from message stamps (transport-free: fed the decoded messages).

Every process stamps with the same wall clock (``time.time_ns``), so the stages are differences of stamps:

    inference   chunk.header.stamp_ns - chunk.obs_stamp_ns   the observation's publication to the chunk's
    delivery    status.header.stamp_ns - chunk.header.stamp_ns  the chunk's publication to the first robot status
                                                                 that counts it taken (applied on that tick)
    total       status.header.stamp_ns - chunk.obs_stamp_ns

A control tick takes the chunks that arrived since the last one from the robot's inbox: it applies the newest and
counts it in ``counters["chunks_received"]``; older ones are dropped as superseded (``inputs_superseded``, which
also counts superseded teleop commands). Chunks reach the robot and this tracker in the same order (one router),
so the n-th chunk seen here is the robot's n-th: the first status whose ``chunks_received + inputs_superseded``
reaches n gives the tick that took it -- its command time (for a superseded chunk: the tick that dropped it). The
robot publishes its status every ``status_every`` ticks (the launcher asks for every tick when it records), which
bounds the resolution of ``delivery``. Each chunk is matched to the observation it answers
(``obs_stamp_ns`` == the stamp of the observation with ``header.seq == obs_seq``) when that one was seen.
"""

from __future__ import annotations

import collections
import threading
from dataclasses import dataclass, field

import numpy as np

from shared.messages import ActionChunk, Observation, RobotStatus

OBS_HISTORY = 512  # observation stamps kept per robot for matching


@dataclass
class _Robot:
    obs: collections.OrderedDict = field(default_factory=collections.OrderedDict)  # seq -> stamp_ns
    pending: collections.deque = field(default_factory=collections.deque)  # (ordinal, record)
    arrived: int = 0  # chunks seen here since the robot's count started
    received: int = 0  # the robot's chunks_received in its latest status
    last_status_ns: int = 0
    last_tick: int = 0


class LatencyTracker:
    """``on_obs`` / ``on_chunk`` / ``on_status`` from the bus callbacks (thread-safe); ``records`` and ``stats()``."""

    def __init__(self, max_records: int = 20_000):
        self.max_records = max_records
        self.records: list[dict] = []  # one per chunk: stamps and stages in ms (delivery/total None until applied)
        self.obs_seen = 0
        self.unmatched_obs = 0  # chunks answering an observation not seen here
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

    def on_chunk(self, chunk: ActionChunk) -> None:
        with self._lock:
            r = self._robots[chunk.robot_id]
            matched = r.obs.get(chunk.obs_seq) == chunk.obs_stamp_ns
            self.unmatched_obs += not matched
            rec = {"robot": chunk.robot_id, "obs_seq": chunk.obs_seq, "obs_ns": chunk.obs_stamp_ns,
                   "chunk_ns": chunk.header.stamp_ns, "matched_obs": matched,
                   "inference_ms": (chunk.header.stamp_ns - chunk.obs_stamp_ns) / 1e6,
                   "applied_ns": None, "applied_tick": None, "delivery_ms": None, "total_ms": None}
            if len(self.records) < self.max_records:
                self.records.append(rec)
            r.arrived += 1
            if r.arrived <= r.received:  # the robot counted it before it reached us
                self._applied(rec, r.last_status_ns, r.last_tick)
            else:
                r.pending.append((r.arrived, rec))

    def on_status(self, status: RobotStatus) -> None:
        with self._lock:
            r = self._robots[status.robot_id]
            count = int(status.counters.get("chunks_received", 0)) + int(status.counters.get("inputs_superseded", 0))
            if count < r.received:  # a new robot process: its count starts again
                self.robot_restarts += 1
                r.pending.clear()
                r.arrived = count
            r.received, r.last_status_ns, r.last_tick = count, status.header.stamp_ns, status.tick
            while r.pending and r.pending[0][0] <= count:
                self._applied(r.pending.popleft()[1], status.header.stamp_ns, status.tick)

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
                    "matched_obs": sum(r["matched_obs"] for r in self.records), "obs_seen": self.obs_seen,
                    "robot_restarts": self.robot_restarts}
        return out

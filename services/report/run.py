"""``ReportRun``: gathers the run report's parts while the launcher runs, and writes the report at the end.

    report = ReportRun(folder, session, keys, command, task)   # before the services start (sees every chunk)
    report.finale(robot, results, teleop=..., align_url=..., stop=stop)   # after the episodes, services still up
    report.write(data about the services and how the run ended)           # after the services stopped
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Callable

from services.report.ego import ego_alignment
from services.report.recorder import LoopRecorder
from services.report.takeover import scripted_takeover
from services.report.writer import RunData, write_report
from shared.keys import Keys

log = logging.getLogger("ew2d.launcher")


class ErrorLines(logging.Handler):
    """Keeps the last WARNING / ERROR records of the launcher's loggers for the report."""

    def __init__(self, keep: int = 50):
        super().__init__(logging.WARNING)
        self.lines: list[str] = []
        self.keep = keep

    def emit(self, record: logging.LogRecord) -> None:
        self.lines = [*self.lines[-(self.keep - 1):], f"{record.levelname} {record.getMessage()}"[:300]]


class ReportRun:
    def __init__(self, folder: str | Path, session, keys: Keys, command: list[str], task: str):
        self.folder, self.command, self.task = Path(folder), command, task
        self.recorder = LoopRecorder(session, keys)
        self.t0 = time.monotonic()
        self.takeover: dict | None = None
        self.takeover_skipped = "Not performed: the run stopped before its episodes were done."
        self.ego: dict | None = None
        self.ego_skipped = "Not made: the run stopped before its episodes were done."
        self.errors = ErrorLines()
        logging.getLogger("ew2d").addHandler(self.errors)

    def finale(self, robot: str, results: list[dict], *, teleop: Callable[[], str] | None, teleop_why: str,
               align_url: str | None, stop: threading.Event, hold_s: float = 3.0, attempts: int = 2) -> None:
        """The scripted takeover (``teleop()`` gives a freshly started synthetic operator's URL; None: not
        performed, ``teleop_why`` says why), tried again with a fresh operator after a rejection, up to
        ``attempts`` times; then the ego frame with its alignment (the last episode's task and seed)."""
        if teleop is not None:
            tries: list[dict] = []
            while len(tries) < attempts and not stop.is_set():
                url = teleop()
                t = (scripted_takeover(url, hold_s=hold_s, stop=stop) if url else
                     {"outcome": "not performed", "reason": "teleop did not come back (no READY line)",
                      "timeline": [], "url": ""})
                tries.append(t)
                log.info("report: takeover attempt %d: %s%s", len(tries), t["outcome"],
                         f" ({t['reason']})" if t["reason"] else "")
                if t["outcome"] != "rejected":
                    break
            if tries:
                self.takeover = tries[-1] | {"attempts": len(tries), "earlier": tries[:-1]}
        else:
            self.takeover_skipped = f"Not performed: {teleop_why}."
        seed = results[-1]["seed"] if results else 0
        t0 = time.perf_counter()
        self.ego = ego_alignment(self.task, seed, align_url)
        log.info("report: ego frame in %.1f s: %s", time.perf_counter() - t0, self.ego["note"])

    def write(self, *, stopped_by: str, episodes_requested: int, episodes: list[dict], services: dict,
              exit_codes: dict) -> Path:
        rec = self.recorder
        rec.close()
        logging.getLogger("ew2d").removeHandler(self.errors)
        counters = {}
        for status in rec.last_status.values():
            counters |= status.counters
        run = RunData(command=self.command, task=self.task, duration_s=time.monotonic() - self.t0,
                      stopped_by=stopped_by, episodes_requested=episodes_requested, episodes=list(episodes),
                      latency=rec.latency.stats(),
                      stages={n: rec.latency.stage(n) for n in ("inference_ms", "delivery_ms", "total_ms")},
                      frames=rec.frames.strip(8), ego=self.ego, ego_skipped=self.ego_skipped,
                      takeover=self.takeover, takeover_skipped=self.takeover_skipped,
                      takeover_events=list(rec.takeover_events), modes=list(rec.modes), services=services,
                      exit_codes=exit_codes, launcher_errors=list(self.errors.lines), robot_counters=counters,
                      bus_rejected=rec.rejected_samples())
        t0 = time.perf_counter()
        path = write_report(self.folder, run)
        log.info("report written to %s in %.2f s", path, time.perf_counter() - t0)
        return path

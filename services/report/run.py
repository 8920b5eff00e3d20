"""``ReportRun``: gathers the run report's parts while the launcher runs, and writes the report at the end.

    report = ReportRun(folder, session, keys, command, task)   # before the services start (sees every chunk)
    report.finale(robot, results, teleop=..., align_url=..., stop=stop)   # after the episodes, services still up
                                                                          # (finale_for(...) is the launcher's)
    report.write(data about the services and how the run ended)           # after the services stopped
"""

from __future__ import annotations

import logging
import os
import threading
import time
from pathlib import Path
from typing import Callable

from services.report.ego import ego_alignment
from services.report.recorder import LoopRecorder
from services.report.takeover import scripted_takeover
from services.report.writer import RunData, write_report
from services.supervisor import Supervisor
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


def ready_url(sup: Supervisor, name: str, stop: threading.Event, timeout: float = 60.0) -> str | None:
    """The URL of a supervised service once it printed READY (waiting up to ``timeout``); None when not run."""
    child = sup.children.get(name)
    deadline = time.monotonic() + timeout
    while child is not None and not child.url and time.monotonic() < deadline and not stop.is_set():
        stop.wait(0.05)
    if child is None:
        return None
    return child.url or None


def fresh_operator(sup: Supervisor, stop: threading.Event, timeout: float = 60.0) -> str:
    """teleop restarted with ``--auto-request``, so that its synthetic operator replays its episode anew from the
    robot's current command (the replay runs once from teleop's start) and, having no buttons, lines up with the
    robot, hands included, before it engages (paper Appendix A, pre-alignment); its URL once it is READY."""
    log.info("report: restarting teleop with --auto-request for the scripted takeover (a fresh synthetic operator)")
    sup.restart("teleop", ("--auto-request",))
    return ready_url(sup, "teleop", stop, timeout) or ""


def finale_for(report: ReportRun, sup: Supervisor, teleop_args: list[str], stop: threading.Event,
               hold_s: float) -> Callable[[str, list[dict]], None]:
    """The ``after`` of the episodes: the report's scripted takeover (synthetic operator only) and ego frame."""
    def run(robot: str, results: list[dict]) -> None:
        synthetic = "synthetic" in teleop_args or os.environ.get("EW2D_TELEOP_SOURCE") == "synthetic"
        why = ("teleop is not running" if "teleop" not in sup.children else
               "no expert store for teleop's synthetic operator (--expert-store / EW2D_TELEOP_EXPERT_STORE); "
               "teleop listens for OperatorInput on the bus" if not synthetic else "")
        report.finale(robot, results, teleop=None if why else (lambda: fresh_operator(sup, stop)), teleop_why=why,
                      align_url=ready_url(sup, "alignment", stop), stop=stop, hold_s=hold_s)
    return run

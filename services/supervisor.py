"""Supervision of the launcher's services: each one an OS process, restarted with exponential backoff when it dies.

A service that exits while the loop runs is logged with its exit code and started again after a delay that
starts at ``Backoff.initial_s`` (0.5 s) and doubles up to ``Backoff.max_s`` (10 s); once a run has stayed up
``Backoff.reset_after_s`` (30 s) the delay starts over. ``max_crashes`` crashes in a row (none of them staying up
that long) give up on the service: ``gave_up`` names it and the launcher stops with exit 1. During ``stop()``
nothing is restarted. Every child's stdout and stderr pass through to the launcher's own, line by line; a stdout
line ``READY ...`` is logged as the service being ready (its URL kept in ``url``), and its WARNING / ERROR lines
are counted (the run report lists the last ones).
"""

from __future__ import annotations

import collections
import logging
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

log = logging.getLogger("ew2d.launcher")


@dataclass(frozen=True)
class Backoff:
    initial_s: float = 0.5
    factor: float = 2.0
    max_s: float = 10.0
    reset_after_s: float = 30.0  # a run this long forgets the earlier crashes

    def delay(self, crashes_in_a_row: int) -> float:
        """The wait before the restart that follows the ``crashes_in_a_row``-th crash in a row (1, 2, ...)."""
        if crashes_in_a_row < 1:
            raise ValueError(f"crashes_in_a_row: must be >= 1, got {crashes_in_a_row}")
        return min(self.max_s, self.initial_s * self.factor ** (crashes_in_a_row - 1))


@dataclass
class Child:
    """One supervised service: its command, its current process, and what happened to it."""

    name: str
    argv: list[str]
    env: dict[str, str]
    proc: subprocess.Popen | None = None
    started_at: float = 0.0
    restarts: int = 0  # after crashes
    planned_restarts: int = 0  # restart() calls
    in_a_row: int = 0  # crashes since the last run that stayed up reset_after_s
    restart_at: float | None = None  # when a crashed service is due to start again
    url: str = ""  # from its READY line
    exits: list[dict] = field(default_factory=list)  # {"t": wall time, "code": exit code, "uptime_s"}
    log_lines: collections.deque = field(default_factory=lambda: collections.deque(maxlen=20))
    warnings: int = 0
    errors: int = 0


class Supervisor:
    """``start(name, argv, env)`` each service, ``poll()`` regularly (restarts the dead), ``stop()`` at the end."""

    def __init__(self, backoff: Backoff = Backoff(), max_crashes: int = 8, clock=time.monotonic):
        if max_crashes < 1:
            raise ValueError(f"max_crashes: must be >= 1, got {max_crashes}")
        self.backoff, self.max_crashes, self.clock = backoff, max_crashes, clock
        self.children: dict[str, Child] = {}
        self.gave_up: list[str] = []
        self.stopping = False
        self._lock = threading.Lock()  # the counters the output pumps write
        self._procs = threading.Lock()  # poll() and restart() one at a time

    def start(self, name: str, argv: list[str], env: dict[str, str]) -> Child:
        child = self.children[name] = Child(name, list(argv), dict(env))
        self._spawn(child)
        return child

    def _spawn(self, child: Child) -> None:
        child.proc = subprocess.Popen(child.argv, env=child.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, bufsize=1)
        child.started_at, child.restart_at = self.clock(), None
        for stream, out, is_stdout in ((child.proc.stdout, sys.stdout, True), (child.proc.stderr, sys.stderr, False)):
            threading.Thread(target=self._pump, args=(child, child.proc, stream, out, is_stdout), daemon=True,
                             name=f"{child.name}-{'out' if is_stdout else 'err'}").start()
        n = child.restarts + child.planned_restarts
        again = f" (restart {n})" if n else ""
        log.info("started %s (pid %d)%s", child.name, child.proc.pid, again)

    def _pump(self, child: Child, proc: subprocess.Popen, stream, out, is_stdout: bool) -> None:
        for line in stream:
            out.write(line)
            out.flush()
            if is_stdout and line.startswith("READY") and proc is child.proc:
                child.url = line.split()[1] if len(line.split()) > 1 else ""
                log.info("%s is ready%s", child.name, f" at {child.url}" if child.url else "")
            elif not is_stdout and (" ERROR " in line or " WARNING " in line or "Traceback" in line):
                with self._lock:
                    child.errors += " WARNING " not in line
                    child.warnings += " WARNING " in line
                    child.log_lines.append(line.rstrip()[-300:])

    def poll(self) -> None:
        """Log and schedule the restart of every service that died; start those whose delay has passed."""
        with self._procs:
            now = self.clock()
            for child in self.children.values():
                if self.stopping:
                    return
                if child.name in self.gave_up:
                    continue
                if child.restart_at is None and child.proc is not None and child.proc.poll() is not None:
                    self._crashed(child, now)
                elif child.restart_at is not None and now >= child.restart_at:
                    child.restarts += 1
                    self._spawn(child)

    def restart(self, name: str, extra_args: tuple[str, ...] = (), timeout: float = 10.0) -> Child:
        """Stop ``name`` (SIGTERM, SIGKILL after ``timeout``) and start it again at once, with ``extra_args``
        added to its command line from now on: a planned restart, not counted as a crash."""
        with self._procs:
            child = self.children[name]
            child.argv += [a for a in extra_args if a not in child.argv]
            if self.stopping:
                raise RuntimeError(f"{name}: not restarted, the launcher is stopping")
            if child.proc is not None and child.proc.poll() is None:
                child.proc.terminate()
                try:
                    child.proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    child.proc.kill()
                    child.proc.wait()
            log.info("restarting %s on request (exit code %s)", name, child.proc.returncode if child.proc else None)
            child.planned_restarts += 1
            child.url = ""
            self._spawn(child)
            return child

    def _crashed(self, child: Child, now: float) -> None:
        code, uptime = child.proc.returncode, now - child.started_at
        child.exits.append({"t": time.time(), "code": code, "uptime_s": round(uptime, 2)})
        child.in_a_row = 1 if uptime >= self.backoff.reset_after_s else child.in_a_row + 1
        why = f"killed by {signal.Signals(-code).name}" if code < 0 and -code in signal.valid_signals() else ""
        if child.in_a_row > self.max_crashes:
            log.error("service %s exited with code %s%s after %.1f s: %d crashes in a row, giving up", child.name,
                      code, f" ({why})" if why else "", uptime, child.in_a_row)
            self.gave_up.append(child.name)
            return
        delay = self.backoff.delay(child.in_a_row)
        child.restart_at = now + delay
        log.error("service %s exited with code %s%s after %.1f s: restarting in %.1f s (crash %d in a row)",
                  child.name, code, f" ({why})" if why else "", uptime, delay, child.in_a_row)

    def summary(self) -> dict[str, dict]:
        """Per service: restarts (after crashes, planned), exits, warnings / errors counted and the last such
        lines, whether it runs now, whether it was given up."""
        with self._lock:
            return {n: {"restarts": c.restarts, "planned_restarts": c.planned_restarts, "exits": list(c.exits),
                        "warnings": c.warnings, "errors": c.errors, "last_lines": list(c.log_lines),
                        "running": c.proc is not None and c.proc.poll() is None,
                        "gave_up": n in self.gave_up} for n, c in self.children.items()}

    def stop(self, timeout: float = 5.0) -> dict[str, int | None]:
        """SIGTERM every service (SIGKILL after ``timeout``), no restart from here on; their exit codes."""
        with self._procs:
            self.stopping = True
        procs = {n: c.proc for n, c in self.children.items() if c.proc is not None}
        for proc in procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in procs.values():
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        return {n: p.returncode for n, p in procs.items()}

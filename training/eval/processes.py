"""OS processes of the service stack for the services evaluator: start ``python -m module`` with its own env, wait
for the line it prints when ready (with a deadline, never a fixed sleep), stop it with SIGTERM then SIGKILL."""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


class Service:
    """One child process; a reader thread keeps its stdout lines so ``wait_line`` can give up at a deadline."""

    def __init__(self, name: str, module: str, *args: str, env: dict[str, str] | None = None):
        self.name = name
        self.proc = subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=None, text=True, env={**os.environ, **(env or {})})
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, name=f"{name}-stdout", daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._q.put(line)
        self._q.put(None)

    def wait_line(self, marker: str, timeout: float) -> str:
        """The first stdout line containing ``marker``; RuntimeError when the process exits or ``timeout`` passes."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise RuntimeError(f"{self.name}: {marker!r} not printed within {timeout:.0f} s "
                                   f"(last lines {self.lines[-5:]!r})")
            try:
                line = self._q.get(timeout=remaining)
            except queue.Empty:
                continue
            if line is None:
                self._q.put(None)
                raise RuntimeError(f"{self.name} exited (rc={self.proc.wait()}) before printing {marker!r} "
                                   f"(last lines {self.lines[-5:]!r})")
            self.lines.append(line)
            if marker in line:
                return line

    def check_running(self) -> None:
        if self.proc.poll() is not None:
            raise RuntimeError(f"{self.name} exited with code {self.proc.returncode}")

    def stop(self, timeout: float = 10.0) -> int:
        """SIGTERM, then SIGKILL after ``timeout`` s; the exit code."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def wait_for(predicate, timeout: float, what: str, interval: float = 0.1, alive: list[Service] = ()):
    """Poll ``predicate`` until truthy (returned); RuntimeError after ``timeout`` s or when a service died."""
    deadline = time.monotonic() + timeout
    while True:
        for s in alive:
            s.check_running()
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise RuntimeError(f"{what}: not within {timeout:.0f} s")
        time.sleep(interval)

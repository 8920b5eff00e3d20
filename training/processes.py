"""Child processes for the tools that run the service stack (the services evaluator, the DAgger process loop):
``python -m module ...`` from the repository root, stdout read on a thread so ``wait_line`` can give up at a
deadline (never a fixed sleep), stderr to a log file or inherited, SIGTERM then SIGKILL on ``stop``."""

from __future__ import annotations

import os
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


class WaitTimeout(RuntimeError, TimeoutError):
    """A readiness wait ran past its deadline."""


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bus_env(port: int) -> dict[str, str]:
    """A client of the router on 127.0.0.1:``port`` (multicast off)."""
    return {"EW2D_ZENOH_MODE": "client", "EW2D_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}",
            "EW2D_ZENOH_MULTICAST": "false"}


class Service:
    """One child process (``name`` in messages, default the module); ``log_dir``: its stderr into a file there."""

    def __init__(self, module: str, *args: str, name: str | None = None, env: dict[str, str] | None = None,
                 log_dir: Path | None = None):
        self.module, self.name = module, name or module
        self.log_path = None if log_dir is None else Path(log_dir) / f"{module.replace('.', '_')}-{time.time_ns()}.log"
        err = open(self.log_path, "w") if self.log_path else None
        self.proc = subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=err, text=True, env={**os.environ, **(env or {})})
        if err is not None:
            err.close()
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, name=f"{self.name}-stdout", daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._q.put(line)
        self._q.put(None)

    def _where(self) -> str:
        return f"log: {self.log_path}" if self.log_path else f"last lines {self.lines[-5:]!r}"

    def wait_line(self, marker: str, timeout: float = 120.0) -> str:
        """The first stdout line containing ``marker``; RuntimeError when the process exits or ``timeout`` passes."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise WaitTimeout(f"{self.name}: {marker!r} not printed within {timeout:.0f} s ({self._where()})")
            try:
                line = self._q.get(timeout=remaining)
            except queue.Empty:
                continue
            if line is None:
                self._q.put(None)
                raise RuntimeError(f"{self.name} exited (rc={self.proc.wait()}) before printing {marker!r} "
                                   f"({self._where()})")
            self.lines.append(line)
            if marker in line:
                return line.strip()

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

    def __enter__(self) -> "Service":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def wait_for(predicate, timeout: float, what: str, interval: float = 0.05, alive: list[Service] = ()):
    """Poll ``predicate`` until truthy (returned); ``WaitTimeout`` after ``timeout`` s, RuntimeError when one of
    ``alive`` died."""
    deadline = time.monotonic() + timeout
    while True:
        for s in alive:
            s.check_running()
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise WaitTimeout(f"{what}: not within {timeout:.0f} s (last: {value!r})")
        time.sleep(interval)

"""Child processes of the DAgger process loop: ``python -m module ...`` from the repository root, stdout read on a
thread (``wait_line`` with a deadline), stderr into a log file, SIGTERM then SIGKILL on ``stop``."""

from __future__ import annotations

import json
import os
import queue
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bus_env(port: int) -> dict[str, str]:
    """A client of the router on 127.0.0.1:``port`` (multicast off)."""
    return {"EW2D_ZENOH_MODE": "client", "EW2D_ZENOH_CONNECT": f"tcp/127.0.0.1:{port}",
            "EW2D_ZENOH_MULTICAST": "false"}


class Service:
    def __init__(self, module: str, *args: str, env: dict | None = None, log_dir: Path | None = None):
        self.module = module
        self.log_path = None if log_dir is None else Path(log_dir) / f"{module.replace('.', '_')}-{time.time_ns()}.log"
        err = open(self.log_path, "w") if self.log_path else subprocess.DEVNULL
        self.proc = subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=err, text=True, env={**os.environ, **(env or {})})
        if self.log_path:
            err.close()
        self._lines: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self._lines.put(line)
        self._lines.put(None)

    def wait_line(self, marker: str, timeout: float = 120.0) -> str:
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._lines.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                raise RuntimeError(f"{self.module} exited (rc {self.proc.wait()}) before printing {marker!r}; "
                                   f"log: {self.log_path}")
            if marker in line:
                return line.strip()
        raise RuntimeError(f"{self.module}: {marker!r} not printed within {timeout} s; log: {self.log_path}")

    def stop(self, timeout: float = 10.0) -> int:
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


def http(url: str, method: str = "GET", timeout: float = 5.0) -> tuple[int, dict]:
    req = urllib.request.Request(url, method=method, data=b"" if method == "POST" else None)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read() or b"{}")


def wait_for(predicate, timeout: float, what: str, interval: float = 0.05):
    """``predicate()``'s first truthy value within ``timeout`` s, else TimeoutError naming ``what``."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what}: not within {timeout} s (last: {value!r})")
        time.sleep(interval)

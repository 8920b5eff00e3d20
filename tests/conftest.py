"""Shared fixtures: free loopback ports, subprocess helpers with deadlines, ``eventually`` for condition waits,
zenoh settings on 127.0.0.1 with multicast off."""

from __future__ import annotations

import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable, TypeVar

import pytest

from shared.bus import BusSettings, EmbeddedRouter, open_session
from training.processes import bus_env, free_port  # noqa: F401 (free_port is part of this module's helpers)

REPO = Path(__file__).resolve().parents[1]
T = TypeVar("T")


router_env = bus_env  # bus settings of a client of the router on 127.0.0.1:port (each process test has its own)


def eventually(predicate: Callable[[], T], timeout: float, what: str, interval: float = 0.05) -> T:
    """Poll ``predicate`` until it returns a truthy value (returned) or ``timeout`` s pass (AssertionError naming
    ``what`` and the last value or exception)."""
    deadline = time.monotonic() + timeout
    last: object = None
    while True:
        try:
            value = predicate()
            if value:
                return value
            last = value
        except AssertionError as e:  # a predicate may assert; the last failure is reported
            last = e
        if time.monotonic() >= deadline:
            raise AssertionError(f"{what}: not within {timeout} s (last: {last!r})")
        time.sleep(interval)


class _Lines:
    """A reader thread per process so ``wait_line`` can give up at a deadline instead of blocking in readline."""

    def __init__(self, proc: subprocess.Popen):
        self.q: queue.Queue[str | None] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, args=(proc.stdout,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self.q.put(line)
        self.q.put(None)


_readers: dict[int, _Lines] = {}


def spawn(module: str, *args: str, env: dict | None = None) -> subprocess.Popen:
    """Start ``python -m module args`` from the repo root; stdout is a pipe (text), read by ``wait_line``."""
    proc = subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=None, text=True, env={**os.environ, **(env or {})})
    _readers[proc.pid] = _Lines(proc)
    return proc


def wait_line(proc: subprocess.Popen, marker: str, timeout: float = 60.0) -> str:
    """The first stdout line containing ``marker``; RuntimeError when the process exits or ``timeout`` s pass."""
    lines = _readers.get(proc.pid)
    if lines is None:  # a process not started by spawn(): one reader thread, made once
        lines = _readers[proc.pid] = _Lines(proc)
    deadline = time.monotonic() + timeout
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise RuntimeError(f"{marker!r} not printed within {timeout} s (rc={proc.poll()}; "
                               f"last lines {lines.seen[-5:]!r})")
        try:
            line = lines.q.get(timeout=remaining)
        except queue.Empty:
            continue
        if line is None:
            lines.q.put(None)  # stay at end of stream for later calls
            raise RuntimeError(f"process exited before printing {marker!r} (rc={proc.wait()}; "
                               f"last lines {lines.seen[-5:]!r})")
        lines.seen.append(line)
        if marker in line:
            return line


def start_router(port: int, timeout: float = 30.0) -> subprocess.Popen:
    """``python -m shared.bus`` listening on 127.0.0.1:``port``, returned once it printed READY."""
    proc = spawn("shared.bus", "--listen", f"tcp/127.0.0.1:{port}")
    try:
        wait_line(proc, "READY", timeout)
    except Exception:
        stop(proc)
        raise
    return proc


def stop(proc: subprocess.Popen, timeout: float = 5.0) -> int:
    """SIGTERM, then SIGKILL after ``timeout`` s; returns the exit code."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    _readers.pop(proc.pid, None)
    return proc.returncode


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def two_sessions():
    """Two client sessions on an embedded router of their own (in this process, on a free port)."""
    port = free_port()
    with EmbeddedRouter([f"tcp/127.0.0.1:{port}"]):
        s = BusSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"], multicast=False)
        with open_session(s) as a, open_session(s) as b:
            yield a, b


def imported_top_level(package: str, modules: list[str], names: tuple[str, ...]) -> list[str]:
    """Which of ``names`` (top-level packages) a fresh interpreter has loaded after importing every module of
    ``package``."""
    code = (f"import sys, {package}\n" + "".join(f"import {package}.{m}\n" for m in modules)
            + f"print(','.join(sorted({{m.split('.')[0] for m in sys.modules}} & set({names!r}))))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    return [n for n in out.stdout.strip().split(",") if n]

"""Shared fixtures: free loopback ports, subprocess helpers, zenoh settings on 127.0.0.1 with multicast off."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spawn(module: str, *args: str, env: dict | None = None) -> subprocess.Popen:
    """Start ``python -m module args`` from the repo root; stdout is a pipe (text)."""
    return subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=None, text=True, env={**os.environ, **(env or {})})


def wait_line(proc: subprocess.Popen, marker: str, limit: int = 200) -> str:
    for _ in range(limit):
        line = proc.stdout.readline()
        if not line:
            raise RuntimeError(f"process exited before printing {marker!r} (rc={proc.poll()})")
        if marker in line:
            return line
    raise RuntimeError(f"{marker!r} not printed")


def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture
def port() -> int:
    return free_port()

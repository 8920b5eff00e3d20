"""Helpers shared by the benchmark scripts (not a benchmark itself)."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def scene(seed: int | np.random.Generator) -> np.ndarray:
    """A 240x320 RGB frame with smooth regions, edges and texture (JPEG-compresses like a camera image)."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    yy, xx = np.mgrid[0:240, 0:320].astype(np.float32)
    img = np.stack([xx / 320 * 200, yy / 240 * 180, (xx + yy) / 560 * 150], -1)
    for _ in range(12):
        x, y, w, h = rng.integers(0, 280), rng.integers(0, 200), rng.integers(10, 80), rng.integers(10, 60)
        img[y:y + h, x:x + w] = rng.uniform(0, 255, 3)
    img += rng.normal(0, 6, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(xs, q) -> float:
    """The q-th percentile of durations in seconds, in milliseconds."""
    return float(np.percentile(np.asarray(xs) * 1e3, q))


def start_router() -> tuple[subprocess.Popen, str]:
    """The embedded zenoh router as a process (``python -m shared.bus``) on a free loopback port, once it says
    READY; returns (process, endpoint). Terminate it when done."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "shared.bus", "--listen", endpoint], stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True, cwd=REPO)
    if "READY" not in proc.stdout.readline():
        proc.kill()
        raise SystemExit("the zenoh router did not start")
    return proc, endpoint

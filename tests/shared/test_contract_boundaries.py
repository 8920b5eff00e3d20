"""The contract stays light (no torch / mujoco / fastapi), and the local launcher brings the bus up."""

from __future__ import annotations

import os
import subprocess
import sys

from tests.conftest import REPO, free_port

HEAVY = ("torch", "mujoco", "fastapi", "pinocchio", "kornia", "uvicorn")


def test_importing_all_of_shared_pulls_in_no_heavy_framework():
    code = (
        "import sys, shared, shared.codec, shared.messages, shared.keys, shared.bus, shared.hal, shared.episodes, "
        "shared.action_layout, shared.images, shared.kit\n"
        f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"shared/ imported {out.stdout.strip()}"


def test_launcher_starts_the_router_passes_its_bus_self_check_and_stops():
    port = free_port()
    out = subprocess.run([sys.executable, "-m", "services.launcher", "--only", "none", "--duration", "1",
                          "--listen", f"tcp/127.0.0.1:{port}"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "bus self-check: message through the router" in out.stderr
    assert "loop stopped" in out.stderr


def test_the_main_job_runs_the_loop_robot_executes_chunks_from_the_policy_server():
    port = free_port()
    env = {**os.environ, "EW2D_INFER_PORT": "0", "EW2D_ALIGN_PORT": "0", "EW2D_ROBOT_PORT": "0",
           "EW2D_TELEOP_PORT": "0", "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}  # any free HTTP ports
    # ends as soon as the robot has accepted 3 chunks (exit 0); 90 s is only the deadline
    out = subprocess.run([sys.executable, "-m", "services.launcher", "--only", "robot_sim,inference", "--duration",
                          "90", "--until-chunks", "3", "--listen", f"tcp/127.0.0.1:{port}"], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = [line for line in out.stderr.splitlines() if "robot robot0: mode=policy" in line]
    assert lines, out.stderr[-3000:]
    accepted = int(lines[-1].split("chunks_accepted=")[1].split(",")[0])
    assert accepted >= 3

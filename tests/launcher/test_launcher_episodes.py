"""The main job with ``--episodes``: the launcher starts robot_sim (at the served checkpoint's resolution) and
inference on its router, runs seeded episodes once the policy drives, prints each one's score and success, stops."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys

from tests.conftest import REPO, free_port
from training.policy import PolicyModel, get_config, save_checkpoint


def test_episodes_with_a_checkpoint_report_score_and_success(tmp_path):
    cfg = dataclasses.replace(get_config("test-tiny"), camera_hw=(48, 64))
    ckpt = save_checkpoint(tmp_path / "p.safetensors", PolicyModel(cfg), extra={"trained": False})
    env = {k: v for k, v in os.environ.items() if not k.startswith("EW2D_")}
    env |= {"EW2D_INFER_CHECKPOINT": str(ckpt), "EW2D_INFER_PORT": "0", "EW2D_ROBOT_PORT": "0",
            "EW2D_ROBOT_TASK": "pick_place", "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    out = subprocess.run([sys.executable, "-m", "services.launcher", "--only", "robot_sim,inference",
                          "--episodes", "2", "--max-steps", "30", "--duration", "150",
                          "--listen", f"tcp/127.0.0.1:{free_port()}"],
                         cwd=REPO, capture_output=True, text=True, timeout=200, env=env)
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-3000:]
    assert "robot_sim renders 48x64" in log
    rows = re.findall(r"episode (\d)/2 \(pick_place, seed (\d+)\): score (\d+)/10, success (yes|no)", log)
    assert [(r[0], r[1]) for r in rows] == [("1", "100000"), ("2", "100001")], log[-3000:]
    assert "episodes: " in log and "loop stopped" in log

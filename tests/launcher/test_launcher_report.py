"""The main job's run report and live view: with --episodes, --report and --rerun the launcher runs the episodes,
performs one scripted takeover with the synthetic operator, aligns an ego frame through the alignment service,
and writes report.md (episodes, latency p50/p95 from stamps, frames, ego + alignment, takeover, restarts) with its
PNGs and report.json; the .rrd recording reads back with cameras, commands, chunks and takeover events."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys

from services.live_view import entity_rows
from tests.conftest import REPO, free_port
from tests.teleop.loop_rig import make_expert_store
from training.policy import PolicyModel, get_config, save_checkpoint

PNG = b"\x89PNG\r\n\x1a\n"


def test_the_report_and_the_live_view_of_a_run_with_episodes_and_a_takeover(tmp_path):
    cfg = dataclasses.replace(get_config("test-tiny"), camera_hw=(48, 64))
    ckpt = save_checkpoint(tmp_path / "p.safetensors", PolicyModel(cfg), extra={"trained": False})
    store = make_expert_store(tmp_path / "expert")
    env = {k: v for k, v in os.environ.items() if not k.startswith("EW2D_")}
    env |= {"EW2D_INFER_CHECKPOINT": str(ckpt), "EW2D_ROBOT_TASK": "pick_place", "MUJOCO_GL": "egl",
            "PYOPENGL_PLATFORM": "egl"} | {f"EW2D_{s}_PORT": "0" for s in ("INFER", "ROBOT", "ALIGN", "TELEOP")}
    out = subprocess.run([sys.executable, "-m", "services.launcher", "--episodes", "1", "--max-steps", "30",
                          "--duration", "200", "--listen", f"tcp/127.0.0.1:{free_port()}", "--expert-store", store,
                          "--takeover-hold", "1", "--report", str(tmp_path / "report"),
                          "--rerun", str(tmp_path / "live.rrd")],
                         cwd=REPO, capture_output=True, text=True, timeout=240, env=env)
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-3000:]
    folder = tmp_path / "report"
    for png in ("episodes.png", "latency.png", "frames.png", "ego_alignment.png"):
        assert (folder / png).read_bytes().startswith(PNG), png
    report = json.loads((folder / "report.json").read_text())
    assert report["stopped_by"] == "all episodes done" and [e["seed"] for e in report["episodes"]] == [100000]
    lat = report["latency"]
    assert lat["applied"] > 0 and lat["total_ms"]["p50"] >= lat["inference_ms"]["p50"] > 0, lat
    assert lat["total_ms"]["p95"] >= lat["total_ms"]["p50"]
    assert report["takeover"]["outcome"] == "engaged and released", (report["takeover"], log[-3000:])
    kinds = [(e["kind"], e["source"].split("/")[0]) for e in report["takeover_events"]]
    assert ("engaged", "robot_sim") in kinds and ("released", "teleop") in kinds
    assert "teleop" in [m["mode"] for m in report["modes"]]
    assert "Aligned by the alignment service" in report["ego"]["note"], (report["ego"], log[-3000:])
    assert report["services"]["teleop"]["planned_restarts"] == 1
    assert all(s["restarts"] == 0 for s in report["services"].values())
    md = (folder / "report.md").read_text()
    for part in ("## Episodes", "| 100000 |", "obs → command (total) |", "![frames](frames.png)",
                 "![ego and alignment](ego_alignment.png)", "**engaged and released**", "| teleop | 0 (+1 planned) |"):
        assert part in md, part
    rows = entity_rows(tmp_path / "live.rrd")
    for entity in ("camera/top", "q", "last_command", "chunk/actions", "chunk/inference_ms", "mode", "takeover"):
        assert rows.get(f"/robot0/{entity}", 0) > 0, (entity, rows)
    assert rows["/robot0/takeover"] >= 3  # request, engaged, released at least

"""The main job supervises its services: inference killed while the launcher runs is logged with its exit code,
restarted, and comes back (READY, its liveliness token up again); SIGTERM then stops everything with no restart,
and the run report counts the restart."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import threading

from tests.conftest import REPO, eventually, free_port
from training.policy import PolicyModel, get_config, save_checkpoint


class Log:
    """The launcher's merged output, read by a thread; ``find(pattern, after)`` the first matching line's index."""

    def __init__(self, proc: subprocess.Popen):
        self.lines: list[str] = []
        threading.Thread(target=lambda: [self.lines.append(line) for line in proc.stdout], daemon=True).start()

    def find(self, pattern: str, after: int = -1) -> int | None:
        return next((i for i, line in enumerate(list(self.lines)) if i > after and re.search(pattern, line)), None)

    def wait(self, pattern: str, after: int = -1, timeout: float = 60.0) -> int:
        return eventually(lambda: self.find(pattern, after), timeout, f"a log line {pattern!r}") or 0


def test_a_killed_service_is_reported_and_restarted_and_sigterm_stops_everything(tmp_path):
    cfg = dataclasses.replace(get_config("test-tiny"), camera_hw=(48, 64))
    ckpt = save_checkpoint(tmp_path / "p.safetensors", PolicyModel(cfg), extra={"trained": False})
    env = {k: v for k, v in os.environ.items() if not k.startswith("EW2D_")}
    env |= {"EW2D_INFER_CHECKPOINT": str(ckpt), "EW2D_INFER_PORT": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "services.launcher", "--only", "inference", "--duration", "150",
                             "--listen", f"tcp/127.0.0.1:{free_port()}", "--report", str(tmp_path / "report")],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    log = Log(proc)
    try:
        started = log.wait(r"started inference \(pid \d+\)")
        pid = int(re.search(r"pid (\d+)", log.lines[started]).group(1))
        log.wait("inference is ready at http://127.0.0.1:", timeout=90)
        log.wait(r"launcher INFO inference/\S+ up")  # its liveliness token
        os.kill(pid, signal.SIGKILL)
        crashed = log.wait(r"service inference exited with code -9 \(killed by SIGKILL\) after .* restarting in "
                           r"0\.5 s \(crash 1 in a row\)")
        again = log.wait(r"started inference \(pid \d+\) \(restart 1\)", crashed)
        assert f"pid {pid})" not in log.lines[again]
        log.wait("inference is ready at http://127.0.0.1:", again, timeout=90)
        log.wait(r"launcher INFO inference/\S+ up", crashed)  # the new process's token
        proc.send_signal(signal.SIGTERM)
        stopped = log.wait("loop stopped")
        assert proc.wait(30) == 0
        assert log.find("started inference", again) is None  # nothing restarted during the shutdown
        assert stopped > again
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    report = json.loads((tmp_path / "report" / "report.json").read_text())
    inference = report["services"]["inference"]
    assert inference["restarts"] == 1 and [e["code"] for e in inference["exits"]] == [-9]
    assert report["exit_codes"] == {"inference": 0} and report["stopped_by"] == "signal SIGTERM"
    md = (tmp_path / "report" / "report.md").read_text()
    assert "| inference | 1 | -9 after" in md and "No episodes were asked for" in md

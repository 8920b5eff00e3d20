"""The Rerun live view on a real bus: what is published (observations with camera frames, chunks, status, takeover
events) is in the .rrd file read back, camera frames at most camera_hz; without rerun-sdk --rerun is refused with
the install line."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from services.live_view import RERUN_PIN, LiveView, entity_rows
from shared.bus import Publisher
from shared.keys import Keys
from shared.messages import ActionChunk, Observation, RobotStatus, TakeoverEvent
from tests.conftest import REPO, eventually

KEYS = Keys("lvtest")
Z = np.zeros(24, np.float32)
MS = 1_000_000


def test_the_live_view_records_cameras_commands_chunks_and_takeover_events(two_sessions, tmp_path):
    rx, tx = two_sessions
    view = LiveView(rx, KEYS, tmp_path / "v.rrd", camera_hz=10.0)
    img = np.full((16, 24, 3), 128, np.uint8)
    with Publisher(tx, KEYS.robot_obs("warmup"), Observation) as warmup, \
            Publisher(tx, KEYS.robot_obs("r0"), Observation) as obs, \
            Publisher(tx, KEYS.robot_chunk("r0"), ActionChunk) as chunks, \
            Publisher(tx, KEYS.robot_status("r0"), RobotStatus) as status, \
            Publisher(tx, KEYS.robot_takeover("r0"), TakeoverEvent) as takeover:
        eventually(lambda: (warmup.put(Observation.create(robot_id="warmup", q=Z, dq=Z, last_command=Z)),
                            view.logged)[1], 10.0, "the subscription")
        t0 = 1_000_000 * MS
        for k in range(1, 7):  # 6 ticks 33 ms apart, with a camera frame each
            obs.put(Observation.create(seq=k, stamp_ns=t0 + k * 33 * MS, robot_id="r0", q=Z + k, dq=Z,
                                       last_command=Z, images={"top": img}))
        chunks.put(ActionChunk.create(robot_id="r0", obs_seq=3, obs_stamp_ns=t0,
                                      actions=np.zeros((5, 24), np.float32)))
        status.put(RobotStatus.create(robot_id="r0", mode="policy", tick=4))
        takeover.put(TakeoverEvent.create(robot_id="r0", kind="engaged", operator_id="op"))
        want = {("r0", "obs"): 6, ("r0", "chunk"): 1, ("r0", "mode"): 1, ("r0", "takeover"): 1}
        eventually(lambda: all(view.logged[k] == n for k, n in want.items()), 10.0, "every message logged")
    view.close()
    rows = entity_rows(tmp_path / "v.rrd")
    assert rows["/r0/q"] == 6 and rows["/r0/last_command"] == 6
    assert rows["/r0/camera/top"] == 2  # ticks 1 (t0 + 33 ms) and 5 (t0 + 165 ms): at most one per 100 ms
    assert rows["/r0/chunk/actions"] == rows["/r0/chunk/inference_ms"] == 1
    assert rows["/r0/mode"] == 1 and rows["/r0/takeover"] == 1


def test_without_rerun_sdk_the_launcher_refuses_rerun_with_the_install_line(tmp_path):
    code = ("import sys; sys.modules['rerun'] = None\n"  # as if rerun-sdk were not installed
            "from services import launcher\n"
            f"launcher.main(['--only', 'none', '--rerun', {str(tmp_path / 'x.rrd')!r}])")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stderr[-2000:]
    assert "--rerun needs the rerun-sdk package" in out.stderr and RERUN_PIN in out.stderr
    assert not (tmp_path / "x.rrd").exists()

"""R, the robot source: a job is the scripted expert on the physical robot, recorded with the robot's three cameras
and its commanded actions, tagged with its job so sharded and resumed runs find it."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402

from shared import action_layout as al  # noqa: E402
from shared.episodes import EpisodeStore  # noqa: E402
from training.data.generate.shards import done_jobs  # noqa: E402
from training.data.generate.sources import GenConfig, job_seed, run_job  # noqa: E402


def test_a_robot_job_records_the_expert_with_the_robot_cameras(tmp_path):
    store = EpisodeStore(tmp_path)
    [path] = run_job(store, "R", "pick_place", 2, GenConfig(hw=(24, 32)))
    ep = store.load(int(path.name.split("_")[-1]))
    assert ep.source == "R" and ep.meta["task"] == "pick_place" and ep.meta["success"]
    assert ep.meta["job"] == {"source": "R", "task": "pick_place", "index": 2, "seed": job_seed("R", 2)}
    assert ep.cameras == ("top", "wrist_left", "wrist_right") and ep.frame("top", 0).shape == (24, 32, 3)
    assert np.all(np.isfinite(ep.action)) and ep.dq is not None
    assert al.within_limits(ep.action, tol=1e-6)  # stored float32: a command at a limit rounds by half an ulp
    assert done_jobs(store) == {("R", "pick_place", 2): ({0}, 1)}

"""HB, broad ego: seeds draw different layouts, objects, colours, primitives, instructions and standing places; each
primitive's hand really moves its object (the kinematic grasp); the command line names a bad argument."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from training.data.generate.__main__ import parse  # noqa: E402
from training.data.generate.hb import PRIMITIVES, make_broad_recording  # noqa: E402
from training.data.generate.sources import check_job, job_seed  # noqa: E402


@pytest.fixture(scope="module")
def recordings():
    return [make_broad_recording(seed, render=False) for seed in range(6)]


def test_seeds_draw_varied_scenes_and_instructions(recordings):
    assert len({r.instruction for r in recordings}) == len(recordings)
    assert len({r.meta["primitive"] for r in recordings}) >= 3
    layouts = [tuple(sorted((o["shape"], o["colour"]) for o in r.meta["objects"])) for r in recordings]
    assert len(set(layouts)) == len(recordings)
    heads = np.array([r.head_pos[0] for r in recordings])
    assert np.ptp(heads, axis=0).max() > 0.02  # people stand at different places
    for r in recordings:
        assert r.source == "HB" and r.task.startswith("broad_") and r.meta["object_categories"]


@pytest.mark.parametrize("primitive", sorted(PRIMITIVES))
def test_every_primitive_grasps_what_it_names(primitive):
    seed = 1 if primitive == "open" else 0  # seed 1's layout has the lidded box
    rec = make_broad_recording(seed, render=False, primitives=(primitive,))
    assert rec.meta["primitive"] == primitive and rec.meta["grasps"] >= 1, rec.meta
    assert rec.duration_s > 4.0 and len(rec.pose_t) > 60 * 4


def test_the_command_line_names_a_bad_argument(capsys):
    for argv, word in ((["--source", "HB", "--task", "open_box"], "task"), (["--source", "X"], "source"),
                       (["--source", "HT", "--shard", "2/2"], "shard"), (["--source", "HB", "--primitives", "fly"],
                                                                        "primitives")):
        with pytest.raises(SystemExit):
            parse([*argv, "--out", "/nonexistent"])
        assert word in capsys.readouterr().err
    with pytest.raises(ValueError, match="task"):
        check_job("R", "broad")
    assert job_seed("HT", 3) != job_seed("G", 3)  # each source its own scenes

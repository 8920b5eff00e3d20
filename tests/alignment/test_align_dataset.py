"""Dataset alignment (python -m training.geoformer.align_dataset): every ego frame of a store aligned into a new
store with the same episodes; frames equal an independent Aligner; bad arguments name the field."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from shared.action_layout import ACTION_DIM
from shared.episodes import EpisodeStore
from tests.alignment.helpers import make_checkpoint, scene
from tests.conftest import REPO
from training.geoformer.align_dataset import main
from training.geoformer.aligner import Aligner


def make_store(root, episodes=3, steps=5, image_format="png", seed=0):
    """Ego episodes (ego + top cameras; q, dq, stamps, instructions per step) and one robot episode with no ego."""
    store = EpisodeStore(root)
    for e in range(episodes):
        with store.begin_episode(source="HT", task="task0" if e % 2 == 0 else "task1", instruction=f"ep{e}",
                                 image_format=image_format, seed=seed + e, operator="sim") as w:
            for t in range(steps + e):
                w.add_step(q=np.full(ACTION_DIM, t, np.float32), action=np.full(ACTION_DIM, -t, np.float32),
                           dq=np.full(ACTION_DIM, 0.5, np.float32), images={"ego": scene(60, 80, 100 * e + t),
                                                                            "top": scene(48, 64, 7)},
                           intervention=t == 1, instruction=f"ep{e} step{t}", stamp_ns=1000 * t + e)
    with store.begin_episode(source="R", task="task0", image_format=image_format) as w:
        for t in range(3):
            w.add_step(q=np.zeros(ACTION_DIM), action=np.zeros(ACTION_DIM), images={"top": scene(48, 64, t)})
    return store


def run_cli(*args) -> tuple[int, dict | None]:
    proc = subprocess.run([sys.executable, "-m", "training.geoformer.align_dataset", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=300)
    last = proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else ""
    return proc.returncode, (json.loads(last) if last.startswith("{") else {"stderr": proc.stderr})


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return make_checkpoint(tmp_path_factory.mktemp("models") / "geo.safetensors")


def test_aligns_every_ego_frame_and_keeps_the_rest(tmp_path, model):
    src = make_store(tmp_path / "src")
    assert main([str(src.root), str(tmp_path / "dst"), "--checkpoint", str(model), "--batch", "2"]) == 0
    dst = EpisodeStore(tmp_path / "dst", create=False)
    aligner = Aligner.from_checkpoint(model, "cpu")
    assert dst.episode_indices() == src.episode_indices()
    for a, b in zip(src, dst):
        al = b.meta.pop("alignment")
        assert al["source_episode"] == a.index and al["aligned"] == ("ego" in a.cameras)
        assert al["camera"] == al["output_camera"] == "ego" and al["model"] == "geo" and len(al["sha256"]) == 64
        for key in set(a.meta) - {"finished_ns"}:
            assert b.meta[key] == a.meta[key], key
        assert b.cameras == a.cameras
        for col in ("q", "action", "stamp_ns", "intervention", "step"):
            assert np.array_equal(getattr(a, col), getattr(b, col)), col
        assert b.instruction == a.instruction and (a.dq is None) == (b.dq is None)
        for t in range(len(a)):  # other cameras: the same file bytes
            assert b.frame_path("top", t).read_bytes() == a.frame_path("top", t).read_bytes()
        if "ego" in a.cameras:
            ref = aligner.references[a.meta["task"]]
            for t in range(len(a)):
                expect = aligner.align(a.frame("ego", t), ref)[0]  # one frame alone, batch 1
                diff = np.abs(b.frame("ego", t).astype(int) - expect.astype(int))
                assert diff.max() <= 1 and (diff > 0).mean() < 0.01  # batch 2 vs 1: float rounding only
                assert not np.array_equal(b.frame("ego", t), a.frame("ego", t))


def test_output_camera_adds_aligned_frames_beside_the_originals(tmp_path, model):
    src = make_store(tmp_path / "src", episodes=1, image_format="jpeg")
    assert main([str(src.root), str(tmp_path / "dst"), "--checkpoint", str(model),
                 "--output-camera", "ego_aligned"]) == 0
    a, b = src.load(0), EpisodeStore(tmp_path / "dst").load(0)
    assert b.cameras == ("ego", "ego_aligned", "top")
    assert b.frame_path("ego", 2).read_bytes() == a.frame_path("ego", 2).read_bytes()
    assert b.frame("ego_aligned", 2).shape == a.frame("ego", 2).shape


def test_robot_image_pairs_every_frame_with_one_view(tmp_path, model):
    src = make_store(tmp_path / "src", episodes=1)
    robot = scene(48, 64, 55)
    cv2.imwrite(str(tmp_path / "robot.png"), cv2.cvtColor(robot, cv2.COLOR_RGB2BGR))
    assert main([str(src.root), str(tmp_path / "dst"), "--checkpoint", str(model), "--batch", "1",
                 "--robot-image", str(tmp_path / "robot.png")]) == 0
    aligner = Aligner.from_checkpoint(model, "cpu")
    with torch.no_grad():
        expect = aligner.align(src.load(0).frame("ego", 0), robot)[0]
    assert np.array_equal(EpisodeStore(tmp_path / "dst").load(0).frame("ego", 0), expect)


def test_bad_arguments_name_the_field(tmp_path, model, capsys):
    src = make_store(tmp_path / "src", episodes=1)
    cases = [
        (["--checkpoint", str(model), "--batch", "0"], "--batch"),
        (["--checkpoint", str(tmp_path / "nope.safetensors")], "--checkpoint"),
        (["--checkpoint", str(model), "--robot-image", str(model)], "--robot-image"),
        (["--url", "http://127.0.0.1:9"], "url:"),
        (["--checkpoint", str(model), "--model", "geo"], "--model"),
    ]
    for extra, field in cases:
        assert main([str(src.root), str(tmp_path / "dst"), *extra]) == 2
        assert field in capsys.readouterr().err
    assert main([str(src.root), str(src.root), "--checkpoint", str(model)]) == 2
    assert "DST" in capsys.readouterr().err
    assert main([str(tmp_path / "nothing"), str(tmp_path / "dst"), "--checkpoint", str(model)]) == 2
    # a DST aligned with another model is not resumed with this one
    other = make_checkpoint(tmp_path / "other.safetensors", seed=5)
    assert main([str(src.root), str(tmp_path / "dst2"), "--checkpoint", str(other)]) == 0
    assert main([str(src.root), str(tmp_path / "dst2"), "--checkpoint", str(model)]) == 2
    assert "alignment.sha256" in capsys.readouterr().err


def test_a_second_run_skips_what_is_done(tmp_path, model):
    src = make_store(tmp_path / "src", episodes=2)
    rc, first = run_cli(src.root, tmp_path / "dst", "--checkpoint", model)
    assert rc == 0 and first["written"] == 3 and first["skipped"] == 0
    rc, again = run_cli(src.root, tmp_path / "dst", "--checkpoint", model)
    assert rc == 0 and again["written"] == 0 and again["skipped"] == 3 and again["frames"] == 0
    assert len(EpisodeStore(tmp_path / "dst")) == 3


def test_fill_many_composites_the_robot_view_where_the_warp_has_no_pixel():
    """Hand-made T: the robot view scaled down by half about the centre (normalized coordinates), so eq. (5) maps
    the ego frame onto the middle and leaves a border empty; the fill puts the robot view exactly there."""
    ego = np.full((40, 60, 3), 200, np.uint8)
    robot = np.zeros((40, 60, 3), np.uint8)
    robot[..., 1] = 90
    T = torch.tensor([[[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]]])
    aligned = Aligner.apply_many(ego[None], T)
    support = Aligner.apply_many(np.full_like(ego, 255)[None], T)[0, ..., 0]
    empty, full = support == 0, support == 255
    assert empty.mean() > 0.3 and full.mean() > 0.1  # both kinds of pixel exist
    out = Aligner.fill_many(aligned, T, robot)[0]
    assert np.array_equal(out[empty], robot[empty]) and np.array_equal(out[full], aligned[0][full])


def test_fill_reference_in_a_dataset_run(tmp_path, model):
    """--fill reference writes eq. (4)'s composite aligned + (1 - S) * robot; the store records the fill, and a run
    without it cannot resume into that store."""
    src = make_store(tmp_path / "src", episodes=1)
    robot = scene(60, 80, 55)
    cv2.imwrite(str(tmp_path / "robot.png"), cv2.cvtColor(robot, cv2.COLOR_RGB2BGR))
    args = [str(src.root), "--checkpoint", str(model), "--batch", "1", "--robot-image", str(tmp_path / "robot.png")]
    assert main([args[0], str(tmp_path / "plain"), *args[1:]]) == 0
    assert main([args[0], str(tmp_path / "filled"), *args[1:], "--fill", "reference"]) == 0
    plain, filled = EpisodeStore(tmp_path / "plain").load(0), EpisodeStore(tmp_path / "filled").load(0)
    assert filled.meta["alignment"]["fill"] == "reference" and "fill" not in plain.meta["alignment"]
    aligner = Aligner.from_checkpoint(model, "cpu")
    ego = src.load(0).frame("ego", 0)
    T = aligner.homographies([ego], [robot])
    s = Aligner.apply(np.full_like(ego, 255), T).astype(float) / 255.0
    expect = plain.frame("ego", 0).astype(float) + (1.0 - s) * robot
    assert np.abs(filled.frame("ego", 0) - np.clip(expect, 0, 255)).max() <= 1.5
    assert main([args[0], str(tmp_path / "filled"), *args[1:]]) == 2  # another fill: a new DST is needed


def test_fill_reference_over_http_needs_a_robot_image(tmp_path, model, capsys):
    src = make_store(tmp_path / "src", episodes=1)
    assert main([str(src.root), str(tmp_path / "dst"), "--url", "http://127.0.0.1:9", "--fill", "reference"]) == 2
    assert "--url" in capsys.readouterr().err


def test_no_progress_writes_plain_lines_not_a_bar(tmp_path, model, capsys):
    src = make_store(tmp_path / "src")
    assert main([str(src.root), str(tmp_path / "dst"), "--checkpoint", str(model), "--no-progress"]) == 0
    out, err = capsys.readouterr()
    assert "\r" not in err and "frame/s" not in err  # no tqdm bar
    assert err.strip().splitlines()[-1].startswith("align: ") and "frames/s" in err  # the plain last line
    assert "->" not in out and json.loads(out.strip().splitlines()[-1])["written"] == len(src.episode_indices())
    assert EpisodeStore(tmp_path / "dst", create=False).episode_indices() == src.episode_indices()

"""The human avatar: the robot is not drawn (its joint angles change nothing in the picture), two skin-coloured hands
are, in the ego view of an HT recording too; a closing hand carries a block kinematically and puts it down."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from services.robot_sim.avatar import SKIN_TONES, HumanScene  # noqa: E402
from services.robot_sim.ego_camera import EGOWILD_ROTATION_DEG_S, EgoCamera, cumulative_rotation_rate  # noqa: E402
from services.robot_sim.model import names  # noqa: E402
from services.robot_sim.rendering import Snapshot  # noqa: E402
from services.robot_sim.tasks import make_task  # noqa: E402
from services.robot_sim.tasks.pick_place import BLOCK_HALF  # noqa: E402
from services.robot_sim.tasks.script import HAND_OPEN, HAND_POWER, palm_down  # noqa: E402
from services.teleop.poses import quat_to_matrix  # noqa: E402
from training.data.generate.follow import KinematicGrasp  # noqa: E402
from training.data.generate.ht import make_task_recording  # noqa: E402

HW = (96, 128)
SKIN = SKIN_TONES[1]
PARKED = {s: (np.array([0.3, 0.0, -1.0]), np.eye(3)) for s in ("left", "right")}
OPEN = {s: HAND_OPEN for s in ("left", "right")}


def skin_pixels(img: np.ndarray, skin=SKIN, tol: float = 60.0) -> np.ndarray:
    """Pixels within ``tol`` (RGB distance, 0-255) of a shaded version of the skin tone (x0.6 .. x1.3)."""
    rgb = img.astype(float)
    s = np.asarray(skin) * 255.0
    shade = np.clip((rgb @ s) / (s @ s), 0.6, 1.3)[..., None]
    return np.linalg.norm(rgb - shade * s, axis=-1) < tol


@pytest.fixture(scope="module")
def scene():
    with HumanScene(make_task("pick_place"), hw=HW, seed=2, skin=SKIN) as s:
        yield s


def test_the_robot_is_not_drawn(scene):
    """Moving every robot joint far changes no pixel of the top or the ego view, while drawing the robot does."""
    ego = EgoCamera(seed=0).pose(0.0)
    scene.pose(PARKED, OPEN)
    cams = {"top": scene.camera_pose("top"), "ego": ego}
    before = scene.render(cams)
    d = scene.data
    qadr = scene.model.jnt_qposadr[[scene.model.joint(j).id for j in names.actuated_joints()]]
    d.qpos[qadr] += 0.6
    mujoco.mj_kinematics(scene.model, d)
    after = scene.render(cams)
    for cam in cams:
        assert np.array_equal(before[cam], after[cam]), cam
    drawn = scene.renderer.render(Snapshot.of(d), ("top",))["top"]  # the same state, robot geoms drawn
    assert (np.abs(drawn.astype(int) - before["top"].astype(int)).sum(-1) > 30).mean() > 0.02


def test_hands_are_drawn_in_skin_colours(scene):
    """Posing the two hands over the table adds skin pixels to the ego view (and nowhere but where they are)."""
    ego = EgoCamera(seed=0).pose(0.0)
    scene.pose(PARKED, OPEN)
    empty = scene.render({"ego": ego})["ego"]
    palms = {"left": (np.array([0.3, 0.15, 0.12]), palm_down(0.0, 0.6)),
             "right": (np.array([0.3, -0.15, 0.12]), palm_down(0.0, 0.6))}
    scene.pose(palms, {"left": HAND_OPEN, "right": HAND_POWER})
    hands = scene.render({"ego": ego})["ego"]
    changed = np.abs(hands.astype(int) - empty.astype(int)).sum(-1) > 30
    skin = skin_pixels(hands) & changed
    assert changed.mean() > 0.01 and skin.sum() > 0.3 * changed.sum(), (changed.mean(), skin.sum())
    left, right = skin[:, : HW[1] // 2].sum(), skin[:, HW[1] // 2:].sum()
    assert left > 20 and right > 20  # one hand on each side of the picture


def test_a_closing_hand_carries_the_block_and_puts_it_down(scene):
    scene.reset(4)
    grasp = KinematicGrasp(scene.model, scene.data)
    block = scene.data.body("block").xpos.copy()
    rot = palm_down(0.0, 0.6)
    rest = {"left": (np.array([0.15, 0.27, 0.2]), rot)}
    for z, hand in ((block[2] + 0.004, HAND_OPEN), (block[2] + 0.004, HAND_POWER), (0.15, HAND_POWER)):
        palms = {**rest, "right": (np.array([block[0], block[1], z]), rot)}
        grasp.step(palms, {"left": HAND_OPEN, "right": hand})
    lifted = scene.data.body("block").xpos.copy()
    assert lifted[2] == pytest.approx(block[2] + 0.15 - (block[2] + 0.004), abs=1e-6) and grasp.grasps == 1
    moved = {**rest, "right": (np.array([block[0] + 0.05, block[1] + 0.1, 0.15]), rot)}
    grasp.step(moved, {"left": HAND_OPEN, "right": HAND_POWER})  # carried over there
    grasp.step(moved, {"left": HAND_OPEN, "right": HAND_OPEN})  # let go: it drops onto the table
    down = scene.data.body("block").xpos
    assert down[2] == pytest.approx(BLOCK_HALF[2]) and np.allclose(down[:2], block[:2] + [0.05, 0.1], atol=1e-6)


def test_an_ht_recording_shows_both_hands_from_the_moving_head():
    rec = make_task_recording("HT", "pick_place", 5, hw=(48, 64))
    frames = rec.frames["ego"]
    assert frames.shape[1:] == (48, 64, 3) and len(frames) == len(rec.video_t)
    assert rec.hands_visible.mean() > 0.9 and rec.meta["grasps"] >= 1
    skin = np.array([skin_pixels(f, rec.meta["skin"]).sum() for f in frames[::30]])
    assert (skin > 10).all(), skin
    rots = [quat_to_matrix(q) for q in rec.head_quat]  # the head moves at EgoWild's rate (15.93 deg/s over 30 s)
    assert cumulative_rotation_rate(rots, 1 / 30) == pytest.approx(EGOWILD_ROTATION_DEG_S, rel=0.35)

"""Ground-truth pairs for the human-avatar task demonstrations (HT): the real use of GeoFormer, ego frames with
human hands aligned to the robot view.

An HT episode (``training.data.generate.ht``) is the scripted expert's plan performed by the avatar
(``services.robot_sim.avatar.HumanScene``: robot hidden, skin-coloured hands, objects following the grasping hand)
and filmed by the moving ego camera. Here the same episode is replayed state by state, exactly as the generator
builds it (the plan, the person's style draw, the skin tone, the head motion: all from the episode's seed), and at
a few frames the *same* state is rendered from the ego camera and from the robot's top camera. The top view, avatar
hands included, is the ground truth the alignment should reproduce.

Only frames where both palms are in the ego view are used (the frames the HT curation keeps). Per pair:
``ego``, ``robot`` (the top view), ``H_calib`` / ``H_pose`` (table-plane homographies from the nominal and the true
head pose, for Project+Inpaint), ``task``, ``seed`` and ``t`` (the episode time of the frame).
"""

from __future__ import annotations

import numpy as np

from services.robot_sim.avatar import SKIN_TONES, HumanScene
from services.robot_sim.ego_camera import EgoCamera, EgoConfig
from services.robot_sim.model.frames import look_at_matrix
from services.robot_sim.model.layout import EGO_FOVY_DEG, HEAD_HOME
from services.robot_sim.tasks import make_task
from services.teleop.expert_replay import ExpertTrajectory
from shared import action_layout as al
from training.data.generate.follow import KinematicGrasp
from training.data.generate.human import VIDEO_HZ, visible
from training.data.generate.ht import expert_plan
from training.data.generate.sources import job_seed
from training.data.generate.style import HumanStyle, StyleDraw, styled
from training.geoformer.data import table_homography

HT_TASKS = ("open_box", "pick_place")


def ht_motion(task: str, seed: int, style: HumanStyle = HumanStyle()) -> tuple[ExpertTrajectory, dict, tuple]:
    """(the person's hand motion, the expert plan's info, the skin tone) of the HT recording of ``seed``, drawn as
    ``training.data.generate.ht.make_task_recording`` draws them."""
    actions, plan = expert_plan(task, seed)
    traj = ExpertTrajectory.from_actions(actions)
    draw = StyleDraw.sample(style, traj.duration, seed)
    skin = SKIN_TONES[int(np.random.default_rng([seed, 5]).integers(len(SKIN_TONES)))]
    return styled(traj, draw, style), plan, skin


def hand_poses(motion: ExpertTrajectory, t: float) -> tuple[dict, dict]:
    """({side: (palm position, palm rotation)}, {side: 6 hand channels}) of the motion at time t."""
    palms, hands = {}, {}
    for side in al.SIDES:
        p, r, m6 = motion.at(side, t)
        palms[side], hands[side] = (p, r), m6
    return palms, hands


def both_hands_seen(palms: dict, head_pose: tuple, aspect: float) -> bool:
    """Both palms in the ego view (the recorder's ``hands_visible``)."""
    points = [palms[s][0] + palms[s][1] @ np.array([-0.03, 0.0, 0.0]) for s in al.SIDES]
    return visible(points, *head_pose, EGO_FOVY_DEG, aspect)


def episode_pairs(task: str, seed: int, frames: int, height: int = 240, width: int = 320) -> list[dict]:
    """``frames`` pairs of one HT episode, at evenly spaced frames among those with both hands in the ego view."""
    if frames < 1:
        raise ValueError(f"frames: expected >= 1, got {frames}")
    motion, plan, skin = ht_motion(task, seed)
    head = EgoCamera(EgoConfig(), seed=seed)
    n = int(np.floor(motion.duration * VIDEO_HZ + 1e-9)) + 1
    seen = np.flatnonzero([both_hands_seen(hand_poses(motion, k / VIDEO_HZ)[0], head.pose(k / VIDEO_HZ),
                                           width / height) for k in range(n)])
    if len(seen) == 0:
        raise ValueError(f"HT {task} seed {seed}: no frame shows both hands in the ego view")
    chosen = set(seen[np.linspace(0, len(seen) - 1, min(frames, len(seen))).round().astype(int)].tolist())
    home = (np.asarray(HEAD_HOME["eye"], float), look_at_matrix(HEAD_HOME["eye"], HEAD_HOME["target"]))
    pairs = []
    with HumanScene(make_task(task), hw=(height, width), seed=plan["scene_seed"], skin=skin) as scene:
        grasp = KinematicGrasp(scene.model, scene.data)
        top, fovy = scene.camera_pose("top"), scene.config.camera_fovy_deg
        H_calib = table_homography(home, top, EGO_FOVY_DEG, fovy, height, width)
        for k in range(max(chosen) + 1):  # every state up to the last chosen frame: objects follow the hands
            t = k / VIDEO_HZ
            palms, hands = hand_poses(motion, t)
            scene.pose(palms, hands)
            grasp.step(palms, hands)
            if k in chosen:
                views = scene.render({"ego": head.pose(t), "top": top})
                pairs.append({"task": task, "seed": int(seed), "t": float(t), "ego": views["ego"],
                              "robot": views["top"], "T_true": None, "H_calib": H_calib,
                              "H_pose": table_homography(head.pose(t), top, EGO_FOVY_DEG, fovy, height, width)})
    return pairs


def ht_pairs(n: int, height: int = 240, width: int = 320, tasks=HT_TASKS, episodes: int = 2,
             first: int = 0) -> list[dict]:
    """``n`` pairs from ``episodes`` HT episodes per task (job indices ``first``.., seeds as the generator's
    ``job_seed("HT", index)``: index 0 of open_box is the first episode of data/open_box/ht)."""
    if n < 1 or episodes < 1:
        raise ValueError(f"n and episodes: expected >= 1, got n={n}, episodes={episodes}")
    jobs = [(task, job_seed("HT", first + i)) for task in tasks for i in range(episodes)]
    per = -(-n // len(jobs))
    return [p for task, seed in jobs for p in episode_pairs(task, seed, per, height, width)][:n]

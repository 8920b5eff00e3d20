"""HB, broad ego: primitive tasks (pick, place, push, stack, open) on a randomised cluttered table (``BroadTable``),
done by the human avatar with its own hand motion (no robot plan: palm waypoints straight from the scene), seen from the
moving ego camera from a drawn standing place, hand tracking as in HT, instructions from varied templates.

Extend by adding a primitive to ``PRIMITIVES``: a function (scene layout, chosen object, rng) -> (waypoints,
instruction) where a waypoint is (duration s, palm position or None, hand channels or None) for the acting hand.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from robot_model.kinematics import ArmKinematics
from services.robot_sim.avatar import SKIN_TONES, HumanScene
from services.robot_sim.ego_camera import EgoConfig
from services.robot_sim.model.layout import HEAD_HOME
from services.robot_sim.tasks.grasp import GRASP_PITCH
from services.robot_sim.tasks.script import HAND_OPEN, HAND_POWER, HAND_THUMB_IN, palm_down, smoothstep
from services.teleop.expert_replay import ExpertTrajectory
from shared import action_layout as al
from training.data.generate.hb_scene import BroadTable
from training.data.generate.human import Rig, record
from training.data.generate.ht import tracker_for
from training.data.generate.style import HumanStyle, StyleDraw, styled
from training.data.recording import HumanRecording

ARM = {"left": al.LEFT_ARM, "right": al.RIGHT_ARM}
HOVER, CARRY = 0.10, 0.13
FIST = np.array([0.5, 0.6, 0.75, 0.75, 0.75, 0.75])
DIRECTIONS = {"left": (0.0, 1.0), "right": (0.0, -1.0), "forward": (1.0, 0.0), "back": (-1.0, 0.0)}


def _name(o: dict) -> str:
    return f"{o['colour']} {o['shape'] if o['shape'] != 'box' else 'block'}"


def _pick(o, dz=0.004):
    x, y = o["xy"]
    z = o["half_z"] + dz
    return [(1.2, (x, y, z + HOVER), HAND_THUMB_IN), (0.8, (x, y, z), None), (0.6, None, HAND_POWER),
            (0.8, (x, y, CARRY), None)]


def _put(xy, z, carry=CARRY):
    return [(1.2, (*xy, carry), None), (0.8, (*xy, z + 0.006), None), (0.5, None, HAND_THUMB_IN),
            (0.3, None, HAND_OPEN), (0.7, (*xy, carry), None)]


def pick(layout, o, others, rng):
    say = rng.choice(["pick up the {o}", "lift the {o}", "grab the {o} and lift it", "take the {o} off the table"])
    return _pick(o) + [(0.6, None, None)] + _put(o["xy"], o["half_z"]), say.format(o=_name(o))


def place(layout, o, others, rng):
    say = rng.choice(["put the {o} on the {m} mat", "place the {o} onto the {m} pad", "move the {o} to the {m} mat"])
    return _pick(o) + _put(layout.mat["xy"], o["half_z"]), say.format(o=_name(o), m=layout.mat["colour"])


def push(layout, o, others, rng):
    word = str(rng.choice(list(DIRECTIONS)))
    d = np.array(DIRECTIONS[word])
    x, y = np.array(o["xy"]) - 0.05 * d
    z = o["half_z"] + 0.01
    end = np.array([x, y]) + rng.uniform(0.08, 0.14) * d
    say = rng.choice(["push the {o} {d}", "slide the {o} to the {d}", "nudge the {o} {d}"]).replace(
        "to the forward", "forward").replace("to the back", "back")
    return [(1.2, (x, y, z + HOVER), FIST), (0.8, (x, y, z), None), (1.2, (*end, z), None), (0.4, None, HAND_OPEN),
            (0.7, (*end, CARRY), None)], say.format(o=_name(o), d=word)


def stack(layout, o, others, rng):
    if not others:
        return pick(layout, o, others, rng)
    base = others[int(rng.integers(len(others)))]
    say = rng.choice(["stack the {o} on the {b}", "put the {o} on top of the {b}", "place the {o} onto the {b}"])
    top = 2 * base["half_z"] + o["half_z"]
    return _pick(o) + _put(base["xy"], top, carry=CARRY + 0.04), say.format(o=_name(o), b=_name(base))


def open_lid(layout, o, others, rng):
    """Grip the lidded box's handle with the left hand, slide the lid open along +y (falls back to pick)."""
    if layout.chest is None:
        return pick(layout, o, others, rng)
    (x, y), z = layout.chest["xy"], layout.chest["handle_z"] + 0.004
    say = rng.choice(["open the {c} box", "slide the lid of the {c} box open", "open the lid of the {c} box"])
    return [(1.3, (x, y, z + HOVER), HAND_THUMB_IN), (0.8, (x, y, z), None), (0.6, None, HAND_POWER),
            (1.4, (x, y + 0.14, z), None), (0.5, None, HAND_OPEN), (0.7, (x, y + 0.14, CARRY), None)], \
        say.format(c=layout.chest["colour"])


PRIMITIVES = {"pick": pick, "place": place, "push": push, "stack": stack, "open": open_lid}


def _heading(side: str, xy) -> float:
    """Fingers pointing away from the person, a little towards the hand's own side (a comfortable reach)."""
    return float(np.clip(np.arctan2(xy[1] - (0.27 if side == "left" else -0.27), xy[0]), -0.6, 0.6))


def motion(layout: BroadTable, primitive: str, rng, dt: float = al.CONTROL_DT) -> tuple[ExpertTrajectory, str, str]:
    """The palm motion of one primitive on the drawn layout: (trajectory from the rest pose and back, the
    instruction, the acting side). Segments are smoothstep-interpolated; the other hand stays at rest."""
    objs = list(layout.objects)
    o = objs[int(rng.integers(len(objs)))]
    others = [b for b in objs if b is not o and b["shape"] != "sphere"]
    wps, say = PRIMITIVES[primitive](layout, o, others, rng)
    first = np.asarray(wps[0][1][:2])  # the acting hand: the one on the side of what it goes to first
    side = "left" if first[1] > 0.0 else "right"
    rest = {s: ArmKinematics(s).fk(al.REST[ARM[s]]) for s in al.SIDES}
    rot = palm_down(_heading(side, first), GRASP_PITCH)
    pos, r, hand = rest[side].translation.copy(), rest[side].rotation.copy(), np.zeros(6)
    wps = list(wps) + [(1.2, tuple(rest[side].translation), HAND_OPEN)]
    keys = [(pos, r, hand)]
    for k, (dur, p, h) in enumerate(wps):
        pos = pos if p is None else np.asarray(p, float)
        r = rest[side].rotation if k == len(wps) - 1 else rot
        hand = hand if h is None else np.asarray(h, float)
        keys.append((pos, r, hand))
    ts = np.concatenate([[0.0], np.cumsum([w[0] for w in wps])])
    tt = np.arange(int(ts[-1] / dt) + 1) * dt
    out = {"p": [], "r": [], "h": []}
    for t in tt:
        i = min(int(np.searchsorted(ts, t, side="right")) - 1, len(wps) - 1)
        s = smoothstep((t - ts[i]) / (ts[i + 1] - ts[i]))
        (p0, r0, h0), (p1, r1, h1) = keys[i], keys[i + 1]
        out["p"].append(p0 + s * (p1 - p0))
        out["r"].append(r0 @ pin.exp3(s * pin.log3(r0.T @ r1)))
        out["h"].append(h0 + s * (h1 - h0))
    other = "right" if side == "left" else "left"
    n = len(tt)
    traj = ExpertTrajectory(dt, {side: np.array(out["p"]), other: np.repeat(rest[other].translation[None], n, 0)},
                            {side: np.array(out["r"]), other: np.repeat(rest[other].rotation[None], n, 0)},
                            {side: np.array(out["h"]), other: np.zeros((n, 6))})
    return traj, say, side


def make_broad_recording(seed: int, hw=(96, 128), style: HumanStyle = HumanStyle(), render: bool = True,
                         primitives: tuple[str, ...] = tuple(PRIMITIVES)) -> HumanRecording:
    """One HB recording: a drawn layout, primitive, standing place, skin tone and person."""
    rng = np.random.default_rng([seed, 23])
    layout = BroadTable()
    skin = SKIN_TONES[int(rng.integers(len(SKIN_TONES)))]
    primitive = str(rng.choice(list(primitives)))
    eye = np.asarray(HEAD_HOME["eye"]) + rng.uniform([-0.05, -0.12, -0.06], [0.05, 0.12, 0.08])
    target = np.asarray(HEAD_HOME["target"]) + rng.uniform([-0.06, -0.1, 0.0], [0.06, 0.1, 0.0])
    rig = dataclasses.replace(Rig("ego", tracker_for("HB", seed)),
                              ego=EgoConfig(eye=tuple(eye.tolist()), target=tuple(target.tolist())))
    with HumanScene(layout, hw=hw, seed=seed, skin=skin, renderer=render) as scene:
        if primitive == "open" and layout.chest is None:
            primitive = "pick"  # no lidded box in this layout
        traj, say, side = motion(layout, primitive, rng)
        draw = StyleDraw.sample(style, traj.duration, seed)
        meta = {"task": f"broad_{primitive}", "primitive": primitive, "acting_side": side, "style": draw.as_meta(),
                "objects": layout.objects, "mat": layout.mat, "skin": list(skin),
                "object_categories": sorted({o["shape"] for o in layout.objects})}
        return record(scene, styled(traj, draw, style), rig, source="HB", instruction=say, seed=seed, render=render,
                      meta=meta)

"""Observations and scripted policies for the inference tests."""

from __future__ import annotations

import base64
import threading

import numpy as np

from shared import codec
from shared.action_layout import CONTROL_DT, HORIZON, REST
from shared.messages import ActionChunk, Observation

CAMS = ("top", "wrist_left", "wrist_right")


def make_obs(seed: int = 0, robot_id: str = "r1", step: int = 0, hw=(240, 320), cams=CAMS, seq: int = 0,
             instruction: str = "put the cup on the plate", **over) -> Observation:
    rng = np.random.default_rng(seed)
    q = (REST + rng.normal(0, 0.05, 24)).astype(np.float32)
    images = {c: rng.integers(0, 256, (*hw, 3), dtype=np.uint8) for c in cams}
    fields = dict(robot_id=robot_id, step=step, q=q, dq=np.zeros(24, np.float32), last_command=q, images=images,
                  instruction=instruction, mode="policy")
    fields.update(over)
    return Observation.create(seq=seq, source="test", **fields)


def openpi_dict(obs: Observation) -> dict:
    """The openpi-client observation dict carrying the same content as ``obs``."""
    return {"state": np.asarray(obs.q), "images": {c: np.asarray(obs.images[c]) for c in obs.images},
            "prompt": obs.instruction, "robot_id": obs.robot_id, "step": obs.step, "dq": np.asarray(obs.dq),
            "last_command": np.asarray(obs.last_command), "seq": obs.header.seq, "stamp_ns": obs.header.stamp_ns}


class ScriptedExpert:
    """A scripted 'expert' Policy: holds the measured state for the whole chunk, plus a per-step ramp."""

    metadata = {"policy_id": "scripted-hold", "trained": False}

    def __init__(self):
        self.calls = 0
        self.resets = 0

    def infer(self, obs: Observation) -> ActionChunk:
        self.calls += 1
        ramp = np.linspace(0, 0.01, HORIZON, dtype=np.float32)[:, None]
        actions = np.asarray(obs.q, np.float32)[None, :] + ramp
        return ActionChunk.create(robot_id=obs.robot_id, obs_seq=obs.header.seq, obs_stamp_ns=obs.header.stamp_ns,
                                  actions=actions, dt=CONTROL_DT, policy_id="scripted-hold")

    def reset(self) -> None:
        self.resets += 1


def plain_json(obs: Observation, image: str = "lists") -> dict:
    """The plain /v1/act JSON body of ``obs``: images as nested lists, or ``base64-jpeg`` / ``base64-png`` of
    ``shared.codec``'s encoding of them (so a full Observation sent with that image format decodes the same)."""
    d = openpi_dict(obs)
    d.update(state=obs.q.tolist(), dq=obs.dq.tolist(), last_command=obs.last_command.tolist())
    if image == "lists":
        d["images"] = {c: np.asarray(obs.images[c]).tolist() for c in obs.images}
    else:
        fmt = image.split("-")[1]
        d["images"] = {c: base64.b64encode(codec.encode_image(obs.images[c], fmt)[b"data"]).decode()
                       for c in obs.images}
    return d


class StepClock:
    """A clock for PolicyHost: every reading advances by ``step`` seconds, so every call measures ``step``."""

    def __init__(self, step: float):
        self.t, self.step = 0.0, step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


class ThreadRecorder(ScriptedExpert):
    """A ScriptedExpert that records the thread each call ran on."""

    def __init__(self):
        super().__init__()
        self.threads: list[str] = []

    def infer(self, obs: Observation) -> ActionChunk:
        self.threads.append(threading.current_thread().name)
        return super().infer(obs)

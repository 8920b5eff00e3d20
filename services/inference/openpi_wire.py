"""The openpi-client websocket protocol, as data: observation dicts in, response dicts out.

Protocol (openpi ``WebsocketPolicyServer`` / ``openpi_client.WebsocketClientPolicy``): on connect the server sends
the policy metadata (a msgpack map); then each binary frame from the client is one msgpack observation dict
(numpy arrays in openpi's ``__ndarray__`` convention) and the server answers one binary frame,
``{"actions": float32 (H, 24), "server_timing": {"infer_ms": ..}, ...}``. An error is answered as a *text* frame
(the client raises ``RuntimeError`` with it); the connection stays open for the next observation.

Observation keys (anything else is rejected, so typos surface):

    state         float[24]   required  measured joint state q, layout of paper eq. 5
                                        [left_arm 6 rad, left_hand 6 in [0,1], right_arm 6, right_hand 6]
    images        {camera: uint8 (H, W, 3) RGB}  required: top, wrist_left, wrist_right (240x320 by default)
    prompt        str         optional  the language instruction (default "")
    robot_id      str         optional  default "openpi"
    step          int         optional  the robot's control step (default 0)
    dq            float[24]   optional  default zeros
    last_command  float[24]   optional  default = state
    seq, stamp_ns int         optional  echoed back as obs_seq / obs_stamp_ns (default 0 / now)
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from pydantic import ValidationError

from shared.messages import ActionChunk, Observation
from services.inference.policy import ObservationError

KEYS = ("state", "images", "prompt", "robot_id", "step", "dq", "last_command", "seq", "stamp_ns")
_FIELD_TO_KEY = {"q": "state", "instruction": "prompt"}


def observation_from_dict(d: Any) -> Observation:
    """An openpi observation dict -> a validated Observation; ObservationError names the bad key."""
    if not isinstance(d, dict):
        raise ObservationError("observation", "must be a map", type(d).__name__)
    unknown = sorted(str(k) for k in d if k not in KEYS)
    if unknown:
        raise ObservationError(unknown[0], f"unknown observation key; valid: {', '.join(KEYS)}")
    for key in ("state", "images"):
        if key not in d:
            raise ObservationError(key, "missing (required)")
    state = d["state"]
    try:
        return Observation.create(
            seq=d.get("seq", 0), stamp_ns=d.get("stamp_ns") or time.time_ns(), source="openpi",
            robot_id=d.get("robot_id", "openpi"), step=d.get("step", 0), q=state,
            dq=d.get("dq", np.zeros(24, np.float32)), last_command=d.get("last_command", state),
            images=d["images"], instruction=d.get("prompt", ""), mode="policy",
        )
    except ValidationError as e:
        err = e.errors()[0]
        loc = [str(p) for p in err["loc"]]
        if loc and loc[0] == "header":
            loc = ["seq" if "seq" in loc else "stamp_ns"]
        if loc:
            loc[0] = _FIELD_TO_KEY.get(loc[0], loc[0])
        raise ObservationError(".".join(loc) or "observation", err["msg"], _shown(err.get("input"))) from None


def _shown(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return f"array shape={list(v.shape)} dtype={v.dtype}"
    if isinstance(v, (list, dict)) and len(v) > 8:
        return f"{type(v).__name__} of length {len(v)}"
    return v


def response_dict(chunk: ActionChunk, infer_s: float, prev_total_s: float | None) -> dict[str, Any]:
    timing = {"infer_ms": infer_s * 1e3}
    if prev_total_s is not None:
        timing["prev_total_ms"] = prev_total_s * 1e3
    return {"actions": np.asarray(chunk.actions, np.float32), "obs_seq": chunk.obs_seq,
            "obs_stamp_ns": chunk.obs_stamp_ns, "dt": chunk.dt, "policy_id": chunk.policy_id,
            "server_timing": timing}

"""Message schemas (pydantic v2): the payloads that cross the bus, HTTP and the episode store.

Every message carries a ``Header`` whose ``schema`` names the message type and its version; decoders check it.
Arrays are numpy arrays validated for shape, dtype and finiteness (see ``shared.arrays``). Images are RGB uint8.
"""

from __future__ import annotations

import time
from typing import Annotated, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_serializer, field_validator, model_validator

from shared.action_layout import ACTION_DIM, CONTROL_DT, HORIZON
from shared.arrays import Image, array_field
from shared.images import ImageSet
from shared.kit.types import Identifier

MAX_HORIZON = 1024  # hard cap on chunk length accepted by decoders
ShortText = Annotated[str, Field(max_length=256)]

Vec24 = array_field((ACTION_DIM,), np.float32)
Vec3 = array_field((3,), np.float64)
Vec4 = array_field((4,), np.float64)
FingerVec = array_field((None,), np.float32, bounds=(1, 32))
Chunk = array_field((None, ACTION_DIM), np.float32, bounds=(1, MAX_HORIZON))

Mode = Literal["idle", "policy", "teleop", "hold", "stopped"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True, populate_by_name=True)


class SchemaRef(_Model):
    model_config = ConfigDict(frozen=True)  # shared: the decoder hands every message of a type the same one

    name: Annotated[str, Field(max_length=64)]
    version: Annotated[int, Field(ge=0)]


class Header(_Model):
    schema_: SchemaRef = Field(alias="schema", serialization_alias="schema")
    seq: Annotated[int, Field(ge=0, lt=1 << 63)]
    stamp_ns: Annotated[int, Field(ge=0, lt=1 << 63)]
    source: Annotated[str, Field(max_length=128)] = ""


class Message(_Model):
    """Base of every wire message. Subclasses set SCHEMA and VERSION."""

    SCHEMA: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    IMAGE_FIELDS: ClassVar[tuple[str, ...]] = ()

    header: Header

    @model_validator(mode="after")
    def _schema_matches(self):
        s = self.header.schema_
        if s.name != self.SCHEMA:
            raise ValueError(f"header.schema.name is {s.name!r}, expected {self.SCHEMA!r}")
        if s.version != self.VERSION:
            raise ValueError(f"header.schema.version is {s.version}, expected {self.VERSION}")
        return self

    @classmethod
    def header_for(cls, seq: int = 0, source: str = "", stamp_ns: int | None = None) -> Header:
        return Header(
            schema=SchemaRef(name=cls.SCHEMA, version=cls.VERSION),
            seq=seq,
            stamp_ns=time.time_ns() if stamp_ns is None else stamp_ns,
            source=source,
        )

    @classmethod
    def create(cls, *, seq: int = 0, source: str = "", stamp_ns: int | None = None, **fields):
        """Build a message with a fresh header (stamp = now unless given)."""
        return cls(header=cls.header_for(seq, source, stamp_ns), **fields)


class Observation(Message):
    """What the robot publishes every control tick: ``header.seq`` is the global tick, ``step`` the ticks since the
    episode reset."""

    SCHEMA: ClassVar[str] = "ew2d.Observation"
    IMAGE_FIELDS: ClassVar[tuple[str, ...]] = ("images",)

    robot_id: Identifier
    step: Annotated[int, Field(ge=0)] = 0
    q: Vec24
    dq: Vec24
    last_command: Vec24
    images: dict[Identifier, Image] = Field(default_factory=dict, max_length=8)  # an ImageSet once validated
    instruction: Annotated[str, Field(max_length=1024)] = ""
    mode: Mode = "idle"

    @field_validator("images", mode="before")
    @classmethod
    def _keep_encoded(cls, v):
        if type(v) is dict:
            return v
        return dict(v._items) if isinstance(v, ImageSet) else v  # don't decode pixels just to re-validate

    @field_validator("images", mode="after")
    @classmethod
    def _as_image_set(cls, v: dict) -> ImageSet:
        return ImageSet.adopt(v, "images.")  # a late pixel-decode error names images.<camera>

    @field_serializer("images")
    def _dump_images(self, v: ImageSet, info):
        if info.mode == "json":
            return {k: np.asarray(v[k]).tolist() for k in v}
        return v


class ActionChunk(Message):
    """A chunk computed from the observation with ``header.seq == obs_seq`` (stamped ``obs_stamp_ns``):
    ``actions[i]`` is meant for control tick ``obs_seq + 1 + i``, every ``dt`` seconds."""

    SCHEMA: ClassVar[str] = "ew2d.ActionChunk"

    robot_id: Identifier
    obs_seq: Annotated[int, Field(ge=0)]
    obs_stamp_ns: Annotated[int, Field(ge=0)]
    actions: Chunk
    dt: Annotated[float, Field(gt=0.0, le=1.0)] = CONTROL_DT
    policy_id: ShortText = ""

    @property
    def horizon(self) -> int:
        return int(self.actions.shape[0])


class JointCommand(Message):
    SCHEMA: ClassVar[str] = "ew2d.JointCommand"

    robot_id: Identifier
    q_target: Vec24


class TakeoverEvent(Message):
    SCHEMA: ClassVar[str] = "ew2d.TakeoverEvent"

    robot_id: Identifier
    kind: Literal["request", "engaged", "released", "rejected"]
    reason: ShortText = ""
    operator_id: Annotated[str, Field(max_length=64)] = ""


class HandInput(_Model):
    """One side of an operator: wrist pose (metres, unit quaternion w,x,y,z), tracking flag, finger signals."""

    pos: Vec3
    quat_wxyz: Vec4
    tracked: bool = True
    fingers: FingerVec = Field(default_factory=lambda: np.zeros(6, np.float32))

    @field_validator("quat_wxyz")
    @classmethod
    def _unit(cls, q: np.ndarray) -> np.ndarray:
        n = float(np.linalg.norm(q))
        if not 0.9 < n < 1.1:
            raise ValueError(f"quaternion must be (near) unit length, norm is {n:.4g}")
        return q if abs(n - 1.0) < 1e-9 else q / n  # idempotent: a decoded unit quaternion stays bit-exact


class OperatorInput(Message):
    SCHEMA: ClassVar[str] = "ew2d.OperatorInput"

    operator_id: Identifier
    left: HandInput
    right: HandInput
    buttons: dict[Annotated[str, Field(max_length=32)], float] = Field(default_factory=dict, max_length=32)

    @field_validator("buttons")
    @classmethod
    def _finite(cls, b: dict[str, float]) -> dict[str, float]:
        for k, v in b.items():
            if not np.isfinite(v):
                raise ValueError(f"button {k!r} is not finite")
        return b


class SafetyFlags(_Model):
    clipped: bool = False  # a command was clipped to joint limits this tick
    rate_limited: bool = False  # a command was rate limited this tick
    nonfinite_rejected: bool = False  # a non-finite command was rejected this tick
    watchdog_hold: bool = False  # no fresh command: holding the last safe one
    safe_stop: bool = False  # no fresh command for too long: stopped


class RobotStatus(Message):
    SCHEMA: ClassVar[str] = "ew2d.RobotStatus"

    robot_id: Identifier
    mode: Mode
    tick: Annotated[int, Field(ge=0)] = 0
    active_chunk_seq: Annotated[int, Field(ge=0)] | None = None
    safety: SafetyFlags = Field(default_factory=SafetyFlags)
    counters: dict[Annotated[str, Field(max_length=64)], Annotated[int, Field(ge=0)]] = Field(
        default_factory=dict, max_length=64
    )


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.SCHEMA: cls for cls in (Observation, ActionChunk, JointCommand, TakeoverEvent, OperatorInput, RobotStatus)
}

__all__ = [
    "HORIZON",
    "MAX_HORIZON",
    "MESSAGE_TYPES",
    "ActionChunk",
    "HandInput",
    "Header",
    "JointCommand",
    "Message",
    "Observation",
    "OperatorInput",
    "RobotStatus",
    "SafetyFlags",
    "SchemaRef",
    "TakeoverEvent",
]

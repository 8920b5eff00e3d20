"""Zenoh key expressions, built here and nowhere else.

    {prefix}/robot/{robot_id}/obs            Observation, 30 Hz
    {prefix}/robot/{robot_id}/chunk          ActionChunk
    {prefix}/robot/{robot_id}/cmd/teleop     JointCommand
    {prefix}/robot/{robot_id}/takeover       TakeoverEvent
    {prefix}/robot/{robot_id}/status         RobotStatus
    {prefix}/robot/{robot_id}/episode        queryable: reset(task, seed) / score
    {prefix}/teleop/{operator_id}/input      OperatorInput
    {prefix}/alive/{service}/{instance}      liveliness token

``"*"`` in place of an id gives the wildcard over all robots / operators.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

from shared.kit.types import ID_RE as _ID

DEFAULT_PREFIX = "ew2d"
_PREFIX = re.compile(r"^[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)*$")


def _id(kind: str, value: str, wildcard_ok: bool = True) -> str:
    if wildcard_ok and value == "*":
        return value
    if not isinstance(value, str) or not _ID.match(value):
        raise ValueError(f"{kind} must match [A-Za-z0-9_.-]{{1,64}}, got {value!r}")
    return value


@dataclass(frozen=True)
class Keys:
    prefix: str = DEFAULT_PREFIX

    def __post_init__(self):
        if not _PREFIX.match(self.prefix):
            raise ValueError(f"key prefix must be '/'-separated [A-Za-z0-9_.-] chunks, got {self.prefix!r}")

    @classmethod
    def from_env(cls) -> "Keys":
        """Prefix from ``EW2D_KEY_PREFIX`` (default ``ew2d``)."""
        return cls(os.environ.get("EW2D_KEY_PREFIX", DEFAULT_PREFIX))

    def _robot(self, robot_id: str, *rest: str) -> str:
        return "/".join((self.prefix, "robot", _id("robot_id", robot_id), *rest))

    def robot_obs(self, robot_id: str) -> str:
        return self._robot(robot_id, "obs")

    def robot_chunk(self, robot_id: str) -> str:
        return self._robot(robot_id, "chunk")

    def robot_teleop_cmd(self, robot_id: str) -> str:
        return self._robot(robot_id, "cmd", "teleop")

    def robot_takeover(self, robot_id: str) -> str:
        return self._robot(robot_id, "takeover")

    def robot_status(self, robot_id: str) -> str:
        return self._robot(robot_id, "status")

    def robot_episode(self, robot_id: str) -> str:
        return self._robot(robot_id, "episode")

    def teleop_input(self, operator_id: str) -> str:
        return "/".join((self.prefix, "teleop", _id("operator_id", operator_id), "input"))

    def alive(self, service: str = "*", instance: str = "*") -> str:
        return "/".join((self.prefix, "alive", _id("service", service), _id("instance", instance)))

    def all_alive(self) -> str:
        return f"{self.prefix}/alive/**"

    def robot_id_of(self, key: str) -> str:
        """The robot id in a concrete ``{prefix}/robot/{id}/...`` key."""
        head = f"{self.prefix}/robot/"
        if not key.startswith(head):
            raise ValueError(f"not a robot key under {self.prefix!r}: {key!r}")
        rid = key[len(head):].split("/", 1)[0]
        return _id("robot_id", rid, wildcard_ok=False)

    def alive_parts(self, key: str) -> tuple[str, str]:
        """(service, instance) of a liveliness key."""
        head = f"{self.prefix}/alive/"
        if not key.startswith(head) or key[len(head):].count("/") != 1:
            raise ValueError(f"not a liveliness key under {self.prefix!r}: {key!r}")
        service, instance = key[len(head):].split("/")
        return service, instance

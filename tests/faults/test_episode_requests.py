"""Found by the malformed-payload flood: an episode query with fields the protocol does not have was answered as
a status request (a map without "op"), and a reset with a misspelt field ran with the default. Unknown fields
are now an error naming the field, through the runtime too (no reset happens)."""

from __future__ import annotations

import pytest

from robot_runtime import parse_request
from tests.fakes import FakeEpisodicRobot
from tests.robot_runtime.helpers import make_runtime, run_ticks


@pytest.mark.parametrize("req, field", [
    ({"op": "reset", "sed": 3}, "sed"),
    ({"header": {}, "robot_id": "r1", "q_target": [0.0] * 24}, "header"),  # a JointCommand sent as a query
])
def test_unknown_fields_are_an_error_naming_the_field(req, field):
    with pytest.raises(ValueError, match=f"^{field}: unknown field; valid: op, task, seed$"):
        parse_request(req)
    rt, robot, _sink, clock = make_runtime(FakeEpisodicRobot("r1", alpha=1.0))
    fut = rt.submit_episode(req)
    run_ticks(rt, clock, 1)
    with pytest.raises(ValueError, match=f"^{field}: unknown field"):
        fut.result(timeout=0)
    assert robot.resets == 0


def test_the_protocol_fields_still_parse():
    assert parse_request({}).op == "status"
    assert parse_request({"op": "reset", "task": "pick_place", "seed": 4}).seed == 4

"""The fault tools themselves: the relay delivers every byte in order through jitter and stalls, a cut closes
both sides, bad settings name the flag; every malformed payload is rejected by the decoder with a field named."""

from __future__ import annotations

import asyncio
import subprocess
import sys

import numpy as np
import pytest

from shared import codec
from shared.errors import DecodeError
from shared.messages import ActionChunk, JointCommand, Observation, TakeoverEvent
from tests.conftest import REPO
from tools.bad_payloads import bad_payloads, flood_payloads
from tools.relay import LinkModel, Relay

Z = np.zeros(24)


async def _through_relay(model: LinkModel, blocks: list[bytes]) -> tuple[bytes, Relay]:
    async def echo(reader, writer):
        while data := await reader.read(65536):
            writer.write(data)
            await writer.drain()
        writer.close()

    server = await asyncio.start_server(echo, "127.0.0.1", 0)
    relay = Relay(server.sockets[0].getsockname()[:2], model, seed=3)
    front = await asyncio.start_server(relay._serve, "127.0.0.1", 0)
    reader, writer = await asyncio.open_connection(*front.sockets[0].getsockname()[:2])
    for b in blocks:  # one read each at the relay (a pause between writes)
        writer.write(b)
        await writer.drain()
        await asyncio.sleep(0.002)
    got = await reader.readexactly(sum(map(len, blocks)))
    assert relay.cut() == 1
    assert await reader.read() == b""  # the cut closed the client's side too
    await asyncio.sleep(0.05)  # the pumps see the cut and end
    writer.close()
    front.close()
    server.close()
    return got, relay


def test_relay_keeps_every_byte_in_order_through_jitter_and_stalls():
    blocks = [bytes([i]) * (100 + i) for i in range(60)]
    got, relay = asyncio.run(_through_relay(LinkModel(delay_ms=1, jitter_ms=5, stall_prob=0.3, stall_ms=20), blocks))
    assert got == b"".join(blocks)
    assert relay.stats.stalls > 0 and relay.stats.connections == 1 and relay.stats.cuts == 1


@pytest.mark.parametrize("args, message", [
    (["--stall-prob", "2"], "--stall-prob: must be in [0, 1]"),
    (["--delay-ms", "-1"], "--delay-ms: must be >= 0"),
    (["--target", "nowhere"], "--target: expected HOST:PORT"),
])
def test_relay_bad_settings_name_the_flag(args, message):
    argv = ["--listen", "127.0.0.1:0", "--target", "127.0.0.1:1", *args]
    r = subprocess.run([sys.executable, "-m", "tools.relay", *argv], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 2 and message in r.stderr


@pytest.mark.parametrize("example", [
    Observation.create(robot_id="r", q=Z, dq=Z, last_command=Z),
    ActionChunk.create(robot_id="r", obs_seq=1, obs_stamp_ns=1, actions=np.zeros((50, 24))),
    JointCommand.create(robot_id="r", q_target=Z),
    TakeoverEvent.create(robot_id="r", kind="request"),
], ids=lambda m: type(m).__name__)
def test_every_bad_payload_is_rejected_naming_a_field(example):
    cases = bad_payloads(example)
    assert len(flood_payloads(example, 3 * len(cases))) == 3 * len(cases)
    for case, data in cases:
        with pytest.raises(DecodeError) as e:
            codec.decode(data, type(example))
        assert e.value.field, case

"""The two websocket servers ``bench/inference.py`` compares, each run as its own process with a zero-model policy
(a fixed 50x24 chunk, no torch work), so the difference between them is pure server overhead:

    ours   ``services.inference.__main__.serve`` over a ``PolicyHost(ZeroPolicy())`` -- exactly what
           ``python -m services.inference`` runs: the openpi websocket server on its own port
           (``services.inference.ws_server``) and uvicorn with the app's ``/`` and ``/ws`` routes on the HTTP port
    bare   a reference written for the bench in the shape of openpi's ``WebsocketPolicyServer``: the
           ``websockets`` library, openpi_client's ``msgpack_numpy``; per frame only unpack -> infer -> pack
           (no validation, no metrics, infer on the event loop)

    .venv/bin/python bench/openpi_servers.py ours|bare [--port 0]
prints ``READY ws://127.0.0.1:PORT`` once it accepts connections (ours: ``READY http://127.0.0.1:PORT
ws://127.0.0.1:WS_PORT``, the service's own line); SIGTERM stops it.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
import time
import traceback
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import websockets  # noqa: E402
from openpi_client import msgpack_numpy  # noqa: E402
from websockets.asyncio.server import serve  # noqa: E402

from services.inference.__main__ import serve as serve_inference  # noqa: E402
from services.inference.host import PolicyHost  # noqa: E402
from services.inference.settings import InferenceSettings  # noqa: E402
from shared.action_layout import CONTROL_DT, HORIZON, REST  # noqa: E402
from shared.messages import ActionChunk, Observation  # noqa: E402

ZERO_CHUNK = np.tile(REST.astype(np.float32), (HORIZON, 1))  # (50, 24) float32, inside the joint limits
METADATA = {"policy_id": "zero", "trained": False, "horizon": HORIZON, "action_dim": 24}


class ZeroPolicy:
    """A Policy (``services.inference.policy.Policy``) with no model: the same fixed chunk for every observation.
    It never touches the images, so compressed ones stay undecoded."""

    metadata = METADATA

    def infer(self, obs: Observation) -> ActionChunk:
        return ActionChunk.create(robot_id=obs.robot_id, obs_seq=obs.header.seq, obs_stamp_ns=obs.header.stamp_ns,
                                  actions=ZERO_CHUNK, dt=CONTROL_DT, policy_id="zero")

    def reset(self) -> None:
        """Stateless."""


def zero_infer(obs: dict) -> dict:
    """The bare server's policy, openpi style: dict in, dict out."""
    return {"actions": ZERO_CHUNK}


async def bare_handler(ws) -> None:
    """openpi ``WebsocketPolicyServer._handler``, minus its policy: metadata, then unpack -> infer -> pack."""
    packer = msgpack_numpy.Packer()
    await ws.send(packer.pack(METADATA))
    prev_total = None
    while True:
        try:
            t0 = time.monotonic()
            obs = msgpack_numpy.unpackb(await ws.recv())
            t_infer = time.monotonic()
            action = zero_infer(obs)
            t_infer = time.monotonic() - t_infer
            action["server_timing"] = {"infer_ms": t_infer * 1000}
            if prev_total is not None:
                action["server_timing"]["prev_total_ms"] = prev_total * 1000
            await ws.send(packer.pack(action))
            prev_total = time.monotonic() - t0
        except websockets.ConnectionClosed:
            return
        except Exception:
            await ws.send(traceback.format_exc())
            await ws.close(code=1011, reason="internal server error")
            raise


async def serve_bare(port: int) -> None:
    stop = asyncio.get_running_loop().create_future()
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, stop.set_result, None)
    async with serve(bare_handler, "127.0.0.1", port, compression=None, max_size=None) as server:
        print(f"READY ws://127.0.0.1:{server.sockets[0].getsockname()[1]}", flush=True)
        await stop


def serve_ours(port: int) -> int:
    settings = InferenceSettings(host="127.0.0.1", port=port, ws_port=0, zenoh=False, instance="bench-zero")
    return serve_inference(PolicyHost(ZeroPolicy(), instance="bench-zero"), settings)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("server", choices=("ours", "bare"))
    ap.add_argument("--port", type=int, default=0)
    args = ap.parse_args()
    if args.server == "bare":
        asyncio.run(serve_bare(args.port))
        return 0
    return serve_ours(args.port)


if __name__ == "__main__":
    sys.exit(main())

"""The websocket comparison of ``bench/inference.py``: two servers, each run as its own process with a zero-model
policy (a fixed 50x24 chunk, no torch work), so the difference between them is pure server overhead:

    ours   ``services.inference.__main__.serve`` over a ``PolicyHost(ZeroPolicy())`` -- exactly what
           ``python -m services.inference`` runs: the openpi websocket server on its own port
           (``services.inference.ws_server``) and uvicorn with the app's ``/`` and ``/ws`` routes on the HTTP port
    bare   a reference written for the bench in the shape of openpi's ``WebsocketPolicyServer``: the
           ``websockets`` library, openpi_client's ``msgpack_numpy``; per frame only unpack -> infer -> pack
           (no validation, no metrics, infer on the event loop)

    .venv/bin/python bench/openpi_servers.py ours|bare [--port 0]
prints ``READY ws://127.0.0.1:PORT`` once it accepts connections (ours: ``READY http://127.0.0.1:PORT
ws://127.0.0.1:WS_PORT``, the service's own line); SIGTERM stops it.

``ws_overhead`` drives them: the unmodified ``openpi_client`` ``WebsocketClientPolicy`` sends the same observation
(state + three 240x320 cameras, raw arrays or ``shared.codec`` JPEG image maps) to our dedicated port, our uvicorn
``/ws`` route (the previous way), the bare server and a second bare server (the noise floor) -- each its own
process --, one call each in turn, the order reversed every other round; all raw rounds, then all JPEG rounds (a
robot streams one format). Overhead per call = round trip - the model time the server reports
(``server_timing.infer_ms``); p50 per run, median and range over the runs.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import websockets  # noqa: E402
from _common import pct  # noqa: E402
from openpi_client import msgpack_numpy  # noqa: E402
from openpi_client.websocket_client_policy import WebsocketClientPolicy  # noqa: E402
from websockets.asyncio.server import serve  # noqa: E402

from services.inference.__main__ import serve as serve_inference  # noqa: E402
from services.inference.host import PolicyHost  # noqa: E402
from services.inference.settings import InferenceSettings  # noqa: E402
from shared import codec  # noqa: E402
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


# ------------------------------------------------------------------------------------------------ the driver
def start(args: list[str], env: dict | None = None) -> subprocess.Popen:
    """``python ARGS`` from the repo root (stdout read by ``ready``)."""
    return subprocess.Popen([sys.executable, *args], cwd=REPO, env=env, stdout=subprocess.PIPE, text=True)


def ready(proc: subprocess.Popen) -> list[str]:
    """The URLs of ``proc``'s READY line, once it printed it."""
    for _ in range(50):
        line = proc.stdout.readline()
        if "READY" in line:
            return line.split()[1:]
        if not line:
            break
    proc.kill()
    raise RuntimeError(f"{' '.join(proc.args)} did not start")


WS_CLIENTS = ("ours", "ours_http_route", "bare", "bare2")


def ws_servers() -> tuple[dict[str, subprocess.Popen], dict[str, WebsocketClientPolicy]]:
    """One server process per client (so no client's cleanup lands on another's call), all started together."""
    script = str(REPO / "bench" / "openpi_servers.py")
    procs = {k: start([script, "ours" if k.startswith("ours") else "bare"]) for k in WS_CLIENTS}
    try:
        urls = {k: ready(p) for k, p in procs.items()}
    except Exception:
        stop_all(procs)
        raise
    urls["ours_http_route"] = [urls["ours_http_route"][0].replace("http", "ws", 1) + "/ws"]  # uvicorn's route
    return procs, {k: WebsocketClientPolicy(u[-1]) for k, u in urls.items()}  # ours: the dedicated port


def stop_all(procs: dict[str, subprocess.Popen]) -> None:
    for p in procs.values():
        p.terminate()
    for p in procs.values():
        p.wait(10)


def ws_run(clients: dict, images: dict, q: np.ndarray, n: int, warmup: int) -> dict[str, float]:
    """One run: ``n`` rounds of one call per client (order reversed every other round); p50 overhead (ms) each."""
    over: dict[str, list[float]] = {k: [] for k in clients}
    names = list(clients)
    for i in range(warmup + n):
        for k in names if i % 2 == 0 else reversed(names):
            obs = {"state": q, "images": images, "prompt": "put the cup on the plate", "robot_id": "bench",
                   "step": i, "seq": i}
            t0 = time.perf_counter()
            out = clients[k].infer(obs)
            dt = time.perf_counter() - t0
            if i >= warmup:
                over[k].append(dt - out["server_timing"]["infer_ms"] / 1e3)
    return {k: pct(xs, 50) for k, xs in over.items()}


def ws_overhead(frames: dict, q: np.ndarray, n: int, runs: int, warmup: int = 20) -> dict:
    """Per-call websocket overhead (round trip - server-reported model time) of our server vs the bare one: p50 of
    each run (raw images, then JPEG), then the median and range over ``runs`` runs."""
    jpeg = {c: codec.encode_image(f, "jpeg") for c, f in frames.items()}  # shared.codec's image map
    procs, clients = ws_servers()
    try:
        per_run = [{(k, fmt): v for fmt, images in (("raw", frames), ("jpeg", jpeg))
                    for k, v in ws_run(clients, images, q, n, warmup).items()} for _ in range(runs)]
    finally:
        stop_all(procs)
    out: dict = {"ws_runs": runs, "ws_calls_per_run": n}

    def put(key: str, xs: list[float]) -> tuple[float, float, float]:
        med, lo, hi = float(np.median(xs)), min(xs), max(xs)
        out[key], out[key + "_range"] = round(med, 3), [round(lo, 3), round(hi, 3)]
        return med, lo, hi

    for fmt in ("raw", "jpeg"):
        for k in WS_CLIENTS:
            put(f"{k}_overhead_ms_{fmt}", [r[(k, fmt)] for r in per_run])
        ratio = put(f"ratio_{fmt}", [r[("ours", fmt)] / r[("bare", fmt)] for r in per_run])
        route = put(f"ratio_http_route_{fmt}", [r[("ours_http_route", fmt)] / r[("bare", fmt)] for r in per_run])
        noise = put(f"noise_ratio_bare2_{fmt}", [r[("bare2", fmt)] / r[("bare", fmt)] for r in per_run])
        ms = {k: out[f"{k}_overhead_ms_{fmt}"] for k in WS_CLIENTS}
        print(f"websocket {fmt:<4} overhead p50 (median of {runs} runs): ours {ms['ours']:.3f} ms, bare "
              f"{ms['bare']:.3f} ms -> {ratio[0]:.2f}x ({ratio[1]:.2f}-{ratio[2]:.2f})"
              f"{'' if ratio[0] <= 1.0 else '  [misses <= 1.0x]'}; uvicorn route {ms['ours_http_route']:.3f} ms "
              f"{route[0]:.2f}x ({route[1]:.2f}-{route[2]:.2f}); bare vs bare {noise[0]:.2f}x "
              f"({noise[1]:.2f}-{noise[2]:.2f})")
    out["ws_overhead_ok"] = out["ratio_raw"] <= 1.0 and out["ratio_jpeg"] <= 1.0
    out["ws_overhead_ok_every_run"] = out["ratio_raw_range"][1] <= 1.0 and out["ratio_jpeg_range"][1] <= 1.0
    return out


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

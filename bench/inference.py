"""Inference benchmark: chunk latency of the default policy on this CPU, and the server's overhead against calling
the model directly, measured in the same run.

A real server process (``python -m services.inference``, fresh ``cpu-small`` model, seed 0, 1 torch thread) runs
behind a ``python -m shared.bus`` router on free loopback ports. This process holds the same model (same seed,
1 thread) and, in rounds that alternate so machine noise hits all alike, measures per observation (three 240x320
camera frames, state, instruction; a new step each call):
  - direct:       LocalModelPolicy.infer(obs) in this process, images already decoded (the baseline)
  - http_raw:     POST /v1/act, msgpack with raw images -> msgpack ActionChunk (round trip seen by the client)
  - http_jpeg:    the same with JPEG images
  - zenoh_jpeg:   publish on ew2d/robot/{id}/obs with JPEG images (the robot's default) -> chunk received
  - zenoh_raw:    the same with raw images
(Payloads are encoded before the clock starts: the sender's encode cost is not the server's overhead.)
Overhead = p50(transport) / p50(direct) - 1 (target <= 10 %); chunk latency target: p95(direct) <= 50 ms.
For HTTP also a paired figure, free of model-time noise: per call, round trip minus the model time the server
reports for that same call (header x-infer-ms), as a fraction of p50(direct).

Websocket overhead (openpi protocol), free of model time, our server vs a bare openpi-style one:
``bench/openpi_servers.py`` (``ws_overhead``). Target: ours <= 1.0x bare, raw and JPEG.

    .venv/bin/python bench/inference.py [--n 100] [--ws-n 150] [--ws-runs 5] [--ws-only]
Last line: one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import httpx  # noqa: E402
from _common import free_port, pct, scene  # noqa: E402
import torch  # noqa: E402
from openpi_servers import ready, start, ws_overhead  # noqa: E402

from services.inference.policy import LocalModelPolicy  # noqa: E402
from shared import codec  # noqa: E402
from shared.action_layout import REST  # noqa: E402
from shared.bus import BusSettings, Subscriber, open_session  # noqa: E402
from shared.keys import Keys  # noqa: E402
from shared.messages import ActionChunk, Observation  # noqa: E402


class ZenohClient:
    """Publishes pre-encoded observations (the robot's encode cost is not the server's) and waits for the chunk."""

    def __init__(self, session, robot_id: str, image_format: str):
        keys = Keys()
        self.image_format = image_format
        self._got: dict[int, float] = {}
        self._cv = threading.Condition()
        self.sub = Subscriber(session, keys.robot_chunk(robot_id), ActionChunk, self._on)
        self.pub = session.declare_publisher(keys.robot_obs(robot_id), express=True)

    def _on(self, msg: ActionChunk, key: str) -> None:
        with self._cv:
            self._got[msg.obs_seq] = time.perf_counter()
            self._cv.notify_all()

    def round_trip(self, obs: Observation, timeout: float = 5.0) -> float:
        payload = codec.encode(obs, image_format=self.image_format)
        t0 = time.perf_counter()
        self.pub.put(payload)
        with self._cv:
            if not self._cv.wait_for(lambda: obs.header.seq in self._got, timeout):
                raise TimeoutError(f"no chunk for seq {obs.header.seq}")
            return self._got.pop(obs.header.seq) - t0

    def close(self) -> None:
        self.sub.close()
        self.pub.undeclare()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100, help="measured rounds (one call of each kind per round)")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--ws-n", type=int, default=150, help="websocket rounds per run and format (one call per client)")
    ap.add_argument("--ws-runs", type=int, default=5, help="websocket runs (the same server processes)")
    ap.add_argument("--ws-only", action="store_true", help="only the websocket comparison")
    args = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    frames = {c: scene(rng) for c in ("top", "wrist_left", "wrist_right")}
    q = (REST + rng.normal(0, 0.05, 24)).astype(np.float32)
    ws = ws_overhead(frames, q, args.ws_n, args.ws_runs)
    if args.ws_only:
        print(json.dumps(ws))
        return
    zport, hport = free_port(), free_port()
    env = dict(os.environ, EW2D_ZENOH_MODE="client", EW2D_ZENOH_CONNECT=f"tcp/127.0.0.1:{zport}",
               EW2D_ZENOH_MULTICAST="false", EW2D_KEY_PREFIX="ew2d", EW2D_INFER_TORCH_THREADS="1")
    os.environ.update({k: env[k] for k in ("EW2D_ZENOH_MODE", "EW2D_ZENOH_CONNECT", "EW2D_ZENOH_MULTICAST")})
    router = start(["-m", "shared.bus", "--listen", f"tcp/127.0.0.1:{zport}"], env)
    ready(router)
    server = None
    try:
        server = start(["-m", "services.inference", "--port", str(hport), "--ws-port", "0", "--seed", "0",
                        "--instance", "bench", "--checkpoint", "none"], env)
        ready(server)
        policy = LocalModelPolicy.fresh("cpu-small", seed=0, device="cpu")
        seq = [0]

        def obs(robot: str) -> Observation:
            seq[0] += 1
            return Observation.create(seq=seq[0], source="bench", robot_id=robot, step=seq[0], q=q, dq=np.zeros(24),
                                      last_command=q, images=frames, instruction="put the cup on the plate",
                                      mode="policy")

        times: dict[str, list[float]] = {k: [] for k in ("direct", "http_raw", "http_jpeg", "zenoh_jpeg", "zenoh_raw")}
        with open_session(BusSettings()) as session, httpx.Client(base_url=f"http://127.0.0.1:{hport}") as http:
            zj, zr = ZenohClient(session, "bench_jpeg", "jpeg"), ZenohClient(session, "bench_raw", "raw")
            for _ in range(30):  # wait for the subscriptions to propagate through the router
                try:
                    zj.round_trip(obs("bench_jpeg"), timeout=0.5)
                    zr.round_trip(obs("bench_raw"), timeout=0.5)
                    break
                except TimeoutError:
                    pass
            mp = {"content-type": "application/msgpack"}

            def direct() -> float:
                o = obs("direct")
                t0 = time.perf_counter()
                policy.infer(o)
                return time.perf_counter() - t0

            def http_post(fmt: str) -> float:
                body = codec.encode(obs("bench_http"), image_format=fmt)
                t0 = time.perf_counter()
                r = http.post("/v1/act", content=body, headers=mp)
                codec.decode(r.content, ActionChunk)
                dt = time.perf_counter() - t0
                server_model[fmt].append(float(r.headers["x-infer-ms"]) / 1e3)
                paired[fmt].append(dt - server_model[fmt][-1])  # same call: round trip - server model time
                return dt

            paired: dict[str, list[float]] = {"raw": [], "jpeg": []}
            server_model: dict[str, list[float]] = {"raw": [], "jpeg": []}
            kinds = {"direct": direct, "http_raw": lambda: http_post("raw"), "http_jpeg": lambda: http_post("jpeg"),
                     "zenoh_jpeg": lambda: zj.round_trip(obs("bench_jpeg")),
                     "zenoh_raw": lambda: zr.round_trip(obs("bench_raw"))}
            for i in range(args.warmup + args.n):
                order = list(kinds) if i % 2 == 0 else list(reversed(kinds))
                for k in order:
                    dt = kinds[k]()
                    if i >= args.warmup:
                        times[k].append(dt)
                    elif k.startswith("http"):
                        paired[k[5:]].pop()
                        server_model[k[5:]].pop()
            server_metrics = http.get("/metrics").text
            zj.close()
            zr.close()
    finally:
        for p in (server, router):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(10)

    base = pct(times["direct"], 50)
    out = {"n": args.n, "model": "cpu-small", "num_steps": 10, "torch_threads": 1,
           "parameters": policy.model.num_parameters()}
    print(f"{'path':<12} {'p50 ms':>8} {'p95 ms':>8} {'overhead p50':>13}")
    for k, xs in times.items():
        p50, p95 = pct(xs, 50), pct(xs, 95)
        ov = p50 / base - 1.0
        print(f"{k:<12} {p50:8.2f} {p95:8.2f} {ov * 100:12.1f}%")
        out[f"{k}_p50_ms"], out[f"{k}_p95_ms"] = round(p50, 3), round(p95, 3)
        if k != "direct":
            out[f"{k}_overhead_ratio"] = round(ov, 4)
    for fmt, xs in paired.items():
        p50 = pct(xs, 50)
        print(f"http_{fmt} paired overhead (round trip - server model time, same call): p50 {p50:.2f} ms "
              f"= {p50 / base * 100:.1f}% of direct p50")
        out[f"http_{fmt}_paired_overhead_p50_ms"] = round(p50, 3)
        out[f"http_{fmt}_paired_overhead_ratio"] = round(p50 / base, 4)
        sm = pct(server_model[fmt], 50)
        print(f"http_{fmt}: model time inside the server process p50 {sm:.2f} ms (direct here: {base:.2f} ms)")
        out[f"http_{fmt}_server_model_p50_ms"] = round(sm, 3)
    # the server's own view (means): model time vs payload-in -> chunk-out inside the server process
    sums = {}
    for line in server_metrics.splitlines():
        for name in ("infer", "request"):
            for tr in ("http", "zenoh"):
                for stat in ("sum", "count"):
                    if line.startswith(f'ew2d_inference_{name}_seconds_{stat}{{transport="{tr}"}}'):
                        sums[(name, tr, stat)] = float(line.split()[-1])
    for tr in ("http", "zenoh"):
        try:
            inf = sums[("infer", tr, "sum")] / sums[("infer", tr, "count")] * 1e3
            req = sums[("request", tr, "sum")] / sums[("request", tr, "count")] * 1e3
        except KeyError:
            continue
        print(f"server-side {tr}: mean model {inf:.2f} ms, mean payload-in -> chunk-out {req:.2f} ms")
        out[f"server_{tr}_infer_mean_ms"], out[f"server_{tr}_request_mean_ms"] = round(inf, 3), round(req, 3)
    out["target_p95_ms"], out["target_overhead_ratio"] = 50.0, 0.10
    out["chunk_p95_ok"] = out["direct_p95_ms"] <= 50.0
    out["http_overhead_ok"] = out["http_raw_overhead_ratio"] <= 0.10
    out["zenoh_overhead_ok"] = out["zenoh_jpeg_overhead_ratio"] <= 0.10
    out.update(ws)
    print(json.dumps(out))


if __name__ == "__main__":
    main()

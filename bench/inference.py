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

Websocket overhead (openpi protocol), free of model time: ``bench/openpi_servers.py`` runs our server (what
``python -m services.inference`` serves: the openpi websocket on its own port, and uvicorn with the ``/ws`` route)
and a bare reference server (``websockets`` + openpi_client's ``msgpack_numpy``: unpack -> infer -> pack), each in
its own process with a zero-model policy (a fixed 50x24 chunk). The unmodified ``openpi_client``
``WebsocketClientPolicy`` sends the same observation (state + three 240x320 cameras, raw arrays or ``shared.codec``
JPEG image maps) to each: our dedicated port, our uvicorn route (the previous way, its own process), the bare
server and a second bare server (the noise floor), one call each in turn, the order reversed every other round;
all raw rounds, then all JPEG rounds (a robot streams one format). Overhead per call = round trip - the model time
the server reports (``server_timing.infer_ms``); p50 per run, median and range over the runs. Target: ours <= 1.0x
bare, raw and JPEG.

    .venv/bin/python bench/inference.py [--n 100] [--ws-n 150] [--ws-runs 5] [--ws-only]
Last line: one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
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
from openpi_client.websocket_client_policy import WebsocketClientPolicy  # noqa: E402

from services.inference.policy import LocalModelPolicy  # noqa: E402
from shared import codec  # noqa: E402
from shared.action_layout import REST  # noqa: E402
from shared.bus import BusSettings, Subscriber, open_session  # noqa: E402
from shared.keys import Keys  # noqa: E402
from shared.messages import ActionChunk, Observation  # noqa: E402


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
    each run, then the median and range over ``runs`` runs; a run is raw images, then JPEG (a robot streams one
    format), each server called in turn."""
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
                        "--instance", "bench"], env)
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

"""Transport benchmark: Observation round trip through the project's codec + bus vs raw zenoh, same run.

An Observation with three 240x320 JPEG images plus state goes A -> B -> A between two OS processes over zenoh,
peer to peer on 127.0.0.1 (multicast off; the headline figures), and again with both as clients of the embedded
router process (the deployment default):
  - typed: A publishes with shared.bus.Publisher; B decodes and validates it (shared.bus.Subscriber) and
    re-publishes it; A decodes and validates the echo.
  - raw:   the same encoded bytes, zenoh put/subscribe only, no decoding.
Batches of the two alternate so machine noise hits both alike. The ratio typed / raw is the headline (goal
<= 1.6); the difference of the medians, the absolute overhead of two validated decodes and two encodes, is also
reported, as it moves less with the machine's load than the raw round trip does (mostly wake-up latency). So is
that codec work measured in a tight loop in this process (``codec_hot_ms_per_rt``: what the overhead would be if
the round trip found caches warm; between samples they are not, and the overhead is several times this), and the
overhead the goal allows at the measured raw round trip (0.6 x raw). Also reported: JPEG encode/decode of the three
frames (the cost a producer / a pixel consumer pays once, outside the transport).

    .venv/bin/python bench/transport.py [--n 400]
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

from _common import free_port, pct, scene, start_router
from shared import codec
from shared.bus import BusSettings, Publisher, Subscriber, open_session
from shared.images import decode_pixels, encode_pixels
from shared.keys import Keys
from shared.messages import Observation

HERE = Path(__file__).resolve().parent


def measure(payload: bytes, obs0: Observation, topology: str, n: int, batch: int) -> tuple[list, list]:
    """(raw round trips, typed round trips) in seconds, batches alternating, between this process and an echo."""
    port = free_port()
    router = None
    if topology == "router":  # the deployment default: both ends are clients of the embedded router process
        router, endpoint = start_router()
        settings = BusSettings(mode="client", connect=[endpoint], multicast=False)
        echo_args = ["client", endpoint]
    else:
        settings = BusSettings(mode="peer", listen=[f"tcp/127.0.0.1:{port}"], connect=[], multicast=False)
        echo_args = ["peer", f"tcp/127.0.0.1:{port}"]
    try:
        with open_session(settings) as session:
            return _measure(session, echo_args, payload, obs0, n, batch)
    finally:
        if router is not None:
            router.terminate()
            router.wait(5)


def _measure(session, echo_args, payload, obs0, n, batch):
    echo = subprocess.Popen([sys.executable, str(HERE / "transport_echo.py"), *echo_args],
                            stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        assert "READY" in echo.stdout.readline()
        got, ev = {}, threading.Event()

        def on_raw(sample):
            got["raw"] = time.perf_counter()
            ev.set()

        def on_typed(msg, key):
            got["typed"] = msg.header.seq
            ev.set()

        raw_sub = session.declare_subscriber("ew2dbench/raw/pong", on_raw)
        typed_sub = Subscriber(session, "ew2dbench/typed/pong", Observation, on_typed)
        raw_pub = session.declare_publisher("ew2dbench/raw/ping")
        typed_pub = Publisher(session, Keys().robot_obs("bench"), Observation, drop_when_congested=False)
        time.sleep(0.5)

        def raw_rt() -> float:
            ev.clear()
            t = time.perf_counter()
            raw_pub.put(payload)
            if not ev.wait(2.0):
                raise RuntimeError("raw echo lost")
            return time.perf_counter() - t

        seq = [0]

        def typed_rt() -> float:
            seq[0] += 1
            obs = obs0.model_copy(update={"header": obs0.header.model_copy(update={"seq": seq[0]})})
            ev.clear()
            t = time.perf_counter()
            typed_pub.put(obs)
            while got.get("typed") != seq[0]:
                if not ev.wait(2.0):
                    raise RuntimeError("typed echo lost")
                ev.clear()
            return time.perf_counter() - t

        for _ in range(30):
            raw_rt(), typed_rt()
        raw, typed = [], []
        while len(raw) < n:
            raw += [raw_rt() for _ in range(batch)]
            typed += [typed_rt() for _ in range(batch)]
        raw_sub.undeclare()
        typed_sub.close()
        return raw, typed
    finally:
        echo.terminate()
        echo.wait(5)


def hot_codec_ms(obs: Observation, payload: bytes, rounds: int = 15, per: int = 40) -> float:
    """What a typed round trip does beyond the raw one, in a tight loop: two validated decodes, two encodes and the
    initiator's copy of the payload out of zenoh's (the echo copies it in both paths). Milliseconds, median."""
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(per):
            codec.decode(payload, Observation)
            codec.encode(obs)
            codec.decode(payload, Observation)
            codec.encode(obs)
            bytearray(payload)  # as large a copy as to_bytes()
        times.append((time.perf_counter() - t) / per)
    return float(np.median(times)) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=1000, help="round trips per path and topology")
    ap.add_argument("--batch", type=int, default=25)
    args = ap.parse_args()

    frames = {c: scene(i) for i, c in enumerate(("top", "wrist_left", "wrist_right"))}
    z = np.zeros(24)
    # JPEG cost outside the transport
    t0 = time.perf_counter()
    for _ in range(20):
        enc = {c: encode_pixels(f, "jpeg", 90) for c, f in frames.items()}
    jpeg_enc = (time.perf_counter() - t0) / 20
    t0 = time.perf_counter()
    for _ in range(20):
        for c, b in enc.items():
            decode_pixels(b, c, (240, 320, 3))
    jpeg_dec = (time.perf_counter() - t0) / 20

    # the observation as a robot publishes it: frames compressed once, state vectors fresh
    obs0 = codec.decode(codec.encode(Observation.create(robot_id="bench", q=z, dq=z, last_command=z, images=frames,
                                                        instruction="open the box", mode="policy")), Observation)
    payload = codec.encode(obs0)

    results = {topo: measure(payload, obs0, topo, args.n, args.batch) for topo in ("p2p", "router")}
    hot = hot_codec_ms(obs0, payload)
    raw, typed = results["p2p"]
    r_raw, r_typed = results["router"]

    fig = {
        "payload_kb": round(len(payload) / 1024, 1),
        "bus_rt_ms_p50": round(pct(typed, 50), 3), "bus_rt_ms_p99": round(pct(typed, 99), 3),
        "raw_rt_ms_p50": round(pct(raw, 50), 3), "raw_rt_ms_p99": round(pct(raw, 99), 3),
        "ratio_p50": round(pct(typed, 50) / pct(raw, 50), 3), "ratio_p99": round(pct(typed, 99) / pct(raw, 99), 3),
        "jpeg_encode_3_ms": round(jpeg_enc * 1e3, 3), "jpeg_decode_3_ms": round(jpeg_dec * 1e3, 3),
        "router_bus_rt_ms_p50": round(pct(r_typed, 50), 3), "router_raw_rt_ms_p50": round(pct(r_raw, 50), 3),
        "router_ratio_p50": round(pct(r_typed, 50) / pct(r_raw, 50), 3),
        "router_ratio_p99": round(pct(r_typed, 99) / pct(r_raw, 99), 3),
        "bus_overhead_ms_p50": round(pct(typed, 50) - pct(raw, 50), 3),
        "router_bus_overhead_ms_p50": round(pct(r_typed, 50) - pct(r_raw, 50), 3),
        "codec_hot_ms_per_rt": round(hot, 3),
        "goal_overhead_ms_p50": round(0.6 * pct(raw, 50), 3),
        "router_goal_overhead_ms_p50": round(0.6 * pct(r_raw, 50), 3),
        "n": len(raw),
    }
    print(f"Observation with 3x240x320 JPEG + state: {fig['payload_kb']} KiB, {fig['n']} round trips per path")
    print(f"  codec+bus  p50 {fig['bus_rt_ms_p50']:.3f} ms   p99 {fig['bus_rt_ms_p99']:.3f} ms")
    print(f"  raw zenoh  p50 {fig['raw_rt_ms_p50']:.3f} ms   p99 {fig['raw_rt_ms_p99']:.3f} ms")
    print(f"  ratio      p50 {fig['ratio_p50']:.2f}        p99 {fig['ratio_p99']:.2f}   (goal p50 <= 1.6: "
          f"{'met' if fig['ratio_p50'] <= 1.6 else 'MISSED'}); overhead p50 {fig['bus_overhead_ms_p50']:.3f} ms")
    print(f"  via the embedded router (the default topology): codec+bus p50 {fig['router_bus_rt_ms_p50']:.3f} ms, "
          f"raw {fig['router_raw_rt_ms_p50']:.3f} ms, ratio p50 {fig['router_ratio_p50']:.2f} "
          f"p99 {fig['router_ratio_p99']:.2f}, overhead p50 {fig['router_bus_overhead_ms_p50']:.3f} ms")
    print(f"  the goal allows an overhead of {fig['goal_overhead_ms_p50']:.3f} ms p2p, "
          f"{fig['router_goal_overhead_ms_p50']:.3f} ms via the router (0.6 x raw); the codec work of a round trip "
          f"takes {fig['codec_hot_ms_per_rt']:.3f} ms in a tight loop (warm caches)")
    print(f"  outside the transport: JPEG encode of the 3 frames {fig['jpeg_encode_3_ms']:.2f} ms, "
          f"decode {fig['jpeg_decode_3_ms']:.2f} ms")
    print(json.dumps(fig))


if __name__ == "__main__":
    main()

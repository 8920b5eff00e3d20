"""Codec benchmark: validated decode / encode vs bare msgpack unpack / pack of the same bytes, same run.

Two messages: an Observation with three 240x320 JPEG cameras plus state (as a robot publishes it), and an
ActionChunk of 50x24. For each:
  - decode:  ``codec.decode(data, Type)`` -- every check (size, framing, schema, ndarray dtype/shape/bytes, image
             headers, then the pydantic schema), against ``msgpack.unpackb(data)`` of the same bytes;
  - encode:  ``codec.encode(msg)`` of a received (decoded) message -- forwarding, so images pass through as their
             original JPEG bytes -- against ``msgpack.packb`` of the same wire structure;
  - slow:    ``codec.validate(codec.unpack(data))``, the path taken when the fast one does not vouch (reference).
Batches of every case are interleaved round-robin so machine noise hits all alike; figures are medians of the
per-call time of each batch.

    .venv/bin/python bench/codec.py [--seconds 12]
Last line: one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import time

import msgpack
import numpy as np

from _common import scene
from shared import codec
from shared.messages import ActionChunk, Observation


def cases() -> tuple[dict, dict]:
    frames = {c: scene(i) for i, c in enumerate(("top", "wrist_left", "wrist_right"))}
    rng = np.random.default_rng(0)
    v = lambda: rng.uniform(-1, 1, 24)  # noqa: E731
    sent = Observation.create(seq=7, source="bench", robot_id="bench", step=3, q=v(), dq=v(), last_command=v(),
                              images=frames, instruction="open the box", mode="policy")
    obs_data = codec.encode(sent)
    obs = codec.decode(obs_data, Observation)  # as received: images still JPEG
    chunk = codec.decode(codec.encode(ActionChunk.create(seq=8, source="bench", robot_id="bench", obs_seq=7,
                                                         obs_stamp_ns=123, actions=rng.normal(size=(50, 24)),
                                                         policy_id="bench")), ActionChunk)
    chunk_data = codec.encode(chunk)
    fns, sizes = {}, {}
    for name, cls, msg, data in (("obs", Observation, obs, obs_data), ("chunk", ActionChunk, chunk, chunk_data)):
        plain = msgpack.unpackb(data)
        assert msgpack.packb(plain) == data == codec.encode(msg), "bare pack must see the same bytes"
        fns[f"{name}_decode"] = lambda d=data, c=cls: codec.decode(d, c)
        fns[f"{name}_unpack"] = lambda d=data: msgpack.unpackb(d)
        fns[f"{name}_encode"] = lambda m=msg: codec.encode(m)
        fns[f"{name}_pack"] = lambda p=plain: msgpack.packb(p)
        fns[f"{name}_slow_decode"] = lambda d=data, c=cls: codec.validate(codec.unpack(d), c)
        sizes[f"{name}_payload_bytes"] = len(data)
    return fns, sizes


def run(fns: dict, seconds: float, per_batch: int = 20) -> dict[str, list[float]]:
    """Per-call seconds of each batch, cases interleaved round-robin until ``seconds`` have passed."""
    for f in fns.values():  # warm up
        for _ in range(200):
            f()
    times: dict[str, list[float]] = {k: [] for k in fns}
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        for name, f in fns.items():
            t = time.perf_counter()
            for _ in range(per_batch):
                f()
            times[name].append((time.perf_counter() - t) / per_batch)
    return times


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=12.0, help="measuring time, all cases together")
    args = ap.parse_args()
    fns, sizes = cases()
    times = run(fns, args.seconds)
    us = {k: float(np.median(v)) * 1e6 for k, v in times.items()}
    fig: dict[str, float | int] = dict(sizes)
    for name in ("obs", "chunk"):
        for op, bare, goal in (("decode", "unpack", 3.0), ("encode", "pack", 2.0)):
            fig[f"{name}_{op}_us_p50"] = round(us[f"{name}_{op}"], 2)
            fig[f"{name}_{bare}_us_p50"] = round(us[f"{name}_{bare}"], 2)
            fig[f"{name}_{op}_ratio"] = round(us[f"{name}_{op}"] / us[f"{name}_{bare}"], 2)
        fig[f"{name}_slow_decode_us_p50"] = round(us[f"{name}_slow_decode"], 2)
    fig["batches"] = len(times["obs_decode"])
    print(f"Observation (3x240x320 JPEG + state, {sizes['obs_payload_bytes']} B) and ActionChunk (50x24, "
          f"{sizes['chunk_payload_bytes']} B); medians of {fig['batches']} interleaved batches per case")
    for name, label in (("obs", "Observation"), ("chunk", "ActionChunk")):
        for op, bare, goal in (("decode", "unpack", 3.0), ("encode", "pack", 2.0)):
            r = fig[f"{name}_{op}_ratio"]
            print(f"  {label:12s} {op} {fig[f'{name}_{op}_us_p50']:7.2f} us   bare {bare} "
                  f"{fig[f'{name}_{bare}_us_p50']:6.2f} us   ratio {r:4.2f} (goal <= {goal:.0f}: "
                  f"{'met' if r <= goal else 'MISSED'})")
        print(f"  {label:12s} slow-path decode (validate(unpack)) {fig[f'{name}_slow_decode_us_p50']:.2f} us")
    print(json.dumps(fig))


if __name__ == "__main__":
    main()

"""Prometheus metrics of the inference service (one registry per service instance, so tests can run several)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

BUCKETS = (0.002, 0.005, 0.01, 0.015, 0.02, 0.03, 0.04, 0.05, 0.075, 0.1, 0.15, 0.25, 0.5, 1.0, 2.5)


class Metrics:
    def __init__(self) -> None:
        self.registry = r = CollectorRegistry()
        self.infer = Histogram("ew2d_inference_infer_seconds", "model time per chunk (policy.infer)",
                               ["transport"], buckets=BUCKETS, registry=r)
        self.request = Histogram("ew2d_inference_request_seconds",
                                 "server-side end-to-end: payload received -> chunk encoded and sent",
                                 ["transport"], buckets=BUCKETS, registry=r)
        self.obs_to_chunk = Histogram("ew2d_inference_obs_to_chunk_seconds",
                                      "observation header stamp (sender clock) -> chunk sent",
                                      ["transport"], buckets=BUCKETS, registry=r)
        self.requests = Counter("ew2d_inference_requests", "requests by outcome (ok, bad_input, error)",
                                ["transport", "outcome"], registry=r)
        self.skipped = Counter("ew2d_inference_zenoh_skipped", "zenoh observations skipped (cadence, mode, age)",
                               ["reason"], registry=r)
        self.swaps = Counter("ew2d_inference_checkpoint_swaps", "checkpoint swaps without restart", registry=r)
        self.robots = Gauge("ew2d_inference_zenoh_robots", "robots seen on the bus", registry=r)

    def render(self) -> bytes:
        return generate_latest(self.registry)

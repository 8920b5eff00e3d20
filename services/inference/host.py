"""PolicyHost: the one object every transport calls. It holds the current Policy (swappable at run time without
a restart), times each inference and records the Prometheus metrics. It imports no transport.

It also says whether the current policy is *quick* (its latest calls all took under ``QUICK_S``): an async
transport calls a quick policy on its event loop, since a hop to a worker thread and back (0.1-0.3 ms, more on a
busy machine) would cost more than the call; a model (milliseconds) runs on a worker thread so the loop stays free.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Callable

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, generate_latest

from shared.messages import ActionChunk, Observation
from services.inference.policy import ObservationError, Policy

log = logging.getLogger("ew2d.inference")
QUICK_S = 0.5e-3  # a policy whose last QUICK_CALLS calls each took less is called on the caller's event loop
QUICK_CALLS = 16
INLINE_MAX_BYTES = 2 << 20  # larger payloads are decoded on a worker thread whatever the policy
BUCKETS = (0.002, 0.005, 0.01, 0.015, 0.02, 0.03, 0.04, 0.05, 0.075, 0.1, 0.15, 0.25, 0.5, 1.0, 2.5)


class Metrics:
    """Prometheus metrics of one service instance (its own registry, so tests can run several)."""

    def __init__(self) -> None:
        self.registry = r = CollectorRegistry()
        self._children: dict[tuple, Any] = {}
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
        self.zenoh_rejected = Gauge("ew2d_inference_zenoh_rejected", "zenoh payloads dropped by the decoder "
                                    "(malformed, wrong schema, NaN, wrong shapes)", registry=r)

    def render(self) -> bytes:
        return generate_latest(self.registry)

    def child(self, metric, *labels: str):
        """``metric.labels(*labels)``, looked up once (a series appears on first use, as with ``labels``)."""
        key = (metric, labels)
        c = self._children.get(key)
        if c is None:
            c = self._children[key] = metric.labels(*labels)
        return c


class PolicyHost:
    def __init__(self, policy: Policy, *, loader: Callable[[str], Policy] | None = None,
                 metrics: Metrics | None = None, instance: str = "inference",
                 clock: Callable[[], float] = time.perf_counter):
        self._policy = policy
        self._clock = clock
        self._loader = loader
        self._swap_lock = threading.Lock()
        self.metrics = metrics or Metrics()
        self.instance = instance
        self.swaps = 0
        self._streak = 0  # the current policy's latest consecutive calls under QUICK_S

    @property
    def policy(self) -> Policy:
        return self._policy

    @property
    def quick(self) -> bool:
        """True once the current policy's last QUICK_CALLS calls each took under QUICK_S (a slow call, or a swap,
        makes it False again until QUICK_CALLS quick calls have been seen)."""
        return self._streak >= QUICK_CALLS

    @property
    def metadata(self) -> dict[str, Any]:
        return {**self._policy.metadata, "server": {"instance": self.instance, "swaps": self.swaps}}

    def act(self, obs: Observation, transport: str, *, record: bool = True) -> tuple[ActionChunk, float]:
        """Run the current policy on one observation; returns (chunk, model seconds). Records the outcome, or with
        ``record=False`` only a failure: a transport that answers first passes the model seconds to ``finished``."""
        policy = self._policy  # one reference: a concurrent swap does not change the policy mid-call
        t0 = self._clock()
        try:
            chunk = policy.infer(obs)
        except ObservationError:
            self.metrics.child(self.metrics.requests, transport, "bad_input").inc()
            raise
        except Exception:
            self.metrics.child(self.metrics.requests, transport, "error").inc()
            raise
        dt = self._clock() - t0
        if policy is self._policy:
            self._streak = self._streak + 1 if dt < QUICK_S else 0
        if record:
            self._ok(transport, dt)
        return chunk, dt

    def _ok(self, transport: str, infer_s: float) -> None:
        m = self.metrics
        m.child(m.infer, transport).observe(infer_s)
        m.child(m.requests, transport, "ok").inc()

    def bad_input(self, transport: str) -> None:
        """Count a payload rejected before it reached the policy (decode / schema errors)."""
        self.metrics.child(self.metrics.requests, transport, "bad_input").inc()

    def finished(self, transport: str, elapsed_s: float, obs_stamp_ns: int | None,
                 infer_s: float | None = None) -> None:
        """Record end-to-end times once the chunk has been sent (``elapsed_s``: since the payload arrived), and the
        outcome of an ``act(record=False)`` that took ``infer_s``."""
        if infer_s is not None:
            self._ok(transport, infer_s)
        self.metrics.child(self.metrics.request, transport).observe(elapsed_s)
        if obs_stamp_ns:
            age = (time.time_ns() - obs_stamp_ns) / 1e9
            if 0 <= age < 3600:  # a sender with a wildly different clock would only pollute the histogram
                self.metrics.child(self.metrics.obs_to_chunk, transport).observe(age)

    def swap(self, policy: Policy) -> dict[str, Any]:
        """Replace the served policy; in-flight calls finish on the old one."""
        with self._swap_lock:
            old = self._policy
            self._policy = policy
            self._streak = 0
            self.swaps += 1
            self.metrics.swaps.inc()
        log.info("policy swapped: %s -> %s", old.metadata.get("policy_id"), policy.metadata.get("policy_id"))
        return self.metadata

    def load(self, path: str) -> dict[str, Any]:
        """Load a checkpoint with the configured loader (outside any lock) and swap it in."""
        if self._loader is None:
            raise RuntimeError("this server has no checkpoint loader")
        return self.swap(self._loader(path))

    def reset(self) -> None:
        self._policy.reset()

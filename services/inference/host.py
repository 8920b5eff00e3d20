"""PolicyHost: the one object every transport calls. It holds the current Policy (swappable at run time without
a restart), times each inference and records the metrics. It imports no transport."""

from __future__ import annotations

import logging
import threading
import time
from typing import Any, Callable

from shared.messages import ActionChunk, Observation
from services.inference.metrics import Metrics
from services.inference.policy import ObservationError, Policy

log = logging.getLogger("ew2d.inference")


class PolicyHost:
    def __init__(self, policy: Policy, *, loader: Callable[[str], Policy] | None = None,
                 metrics: Metrics | None = None, instance: str = "inference"):
        self._policy = policy
        self._loader = loader
        self._swap_lock = threading.Lock()
        self.metrics = metrics or Metrics()
        self.instance = instance
        self.swaps = 0

    @property
    def policy(self) -> Policy:
        return self._policy

    @property
    def metadata(self) -> dict[str, Any]:
        return {**self._policy.metadata, "server": {"instance": self.instance, "swaps": self.swaps}}

    def act(self, obs: Observation, transport: str) -> tuple[ActionChunk, float]:
        """Run the current policy on one observation; returns (chunk, model seconds). Records outcome metrics."""
        policy = self._policy  # one reference: a concurrent swap does not change the policy mid-call
        t0 = time.perf_counter()
        try:
            chunk = policy.infer(obs)
        except ObservationError:
            self.metrics.requests.labels(transport, "bad_input").inc()
            raise
        except Exception:
            self.metrics.requests.labels(transport, "error").inc()
            raise
        dt = time.perf_counter() - t0
        self.metrics.infer.labels(transport).observe(dt)
        self.metrics.requests.labels(transport, "ok").inc()
        return chunk, dt

    def bad_input(self, transport: str) -> None:
        """Count a payload rejected before it reached the policy (decode / schema errors)."""
        self.metrics.requests.labels(transport, "bad_input").inc()

    def finished(self, transport: str, elapsed_s: float, obs_stamp_ns: int | None) -> None:
        """Record end-to-end times once the chunk has been sent (``elapsed_s``: since the payload arrived)."""
        self.metrics.request.labels(transport).observe(elapsed_s)
        if obs_stamp_ns:
            age = (time.time_ns() - obs_stamp_ns) / 1e9
            if 0 <= age < 3600:  # a sender with a wildly different clock would only pollute the histogram
                self.metrics.obs_to_chunk.labels(transport).observe(age)

    def swap(self, policy: Policy) -> dict[str, Any]:
        """Replace the served policy; in-flight calls finish on the old one."""
        with self._swap_lock:
            old = self._policy
            self._policy = policy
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
